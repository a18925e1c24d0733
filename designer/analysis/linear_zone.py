"""Small-signal gain of the law against the actuators, and the linear zone's guarantee.

sig^alpha (alpha < 1) has an unbounded slope at 0: sensor noise of level sigma sees the rate
gain kd = k2 alpha2 sigma^(alpha2 - 1), which grows without bound as the noise falls.  With the
noise-robust variant (``controller.linear_zone = [eps_e, eps_r]``) the slope is bounded: inside
the zone the law is the linear PD e'' = -kp e - kd e' (kp = k1 eps_e^(alpha1 - 1), kd = k2
eps_r^(alpha2 - 1)), outside it is the paper's homogeneous law.  Guarantee (docs/derivation.md,
"Linear zone"): finite-time convergence to the box |e| <= eps_e, |e'| <= eps_r (the homogeneous
law outside it), then exponential convergence at the rate of the PD's slowest pole; with a
disturbance-estimate residual delta the attitude error is bounded by delta / kp instead of
converging.  Reported per axis: kp, kd (at the zone, or at the reference noise levels when there
is no zone), the PD's slowest pole, and the phase margin of the loop
L(jw) = (kp + kd jw) / (jw)^2 x motors 1/(1 + jw tau) x output low-pass 1/(1 + jw tau_f) x gyro
low-pass 1/(1 + jw tau_g) x delay exp(-jw 1.5 h) at its crossover |L| = 1 (tau the design's
motor_time_constant, tau_f = 1/(2 pi controller.torque_cutoff), tau_g = 1/(2 pi 40 Hz) PX4's
IMU_GYRO_CUTOFF default, one sample of delay plus half a sample of zero-order hold):
PM = atan2(kd w_c, kp) - atan(w_c tau) - atan(w_c tau_f) - atan(w_c tau_g) - 1.5 w_c h.
(kp = 0 gives w_c = kd and the rate loop's 90 deg - ...; a large kp raises the crossover and
takes the PD's lead away.)  WARN below PM_WARN_DEG: the actuators cannot follow that gain (the
deployed closed-loop check shows what it does in a simulation).

On an axis whose rate is the observer's estimate (``controller.rate_source = "observer"``) the
rate the law sees is not the filtered, delayed gyro but gamma0 of eq. 5, which predicts eta'
from the torque it is fed.  There the loop is computed with the observer in it
(:func:`observer_loop`): eq. 5 linearised at the reference gyro noise (the slopes of
lam0 sig^(2/3) at sigma and of lam1 sig^(1/2) at lam0 sigma^(2/3); the relay rho3 L sign(.)
left out, its describing-function gain depending on an amplitude the row does not know), the
law's -gamma1 included, gamma0 and gamma1 one sample old (the law reads the state before the
update), and the phase margin the smallest over the crossovers of |L| = 1 on a grid up to the
Nyquist frequency.
"""

from __future__ import annotations

import math

import numpy as np

from designer.analysis.observer import rate_error_peak
from designer.analysis.result import CheckResult, Verdict
from designer.design import AXES, Design
from designer.law import (
    OBS_EXP,
    observer_lambdas,
    observer_motor_lag,
    output_time_constants,
    rate_d_terms,
    rate_from_observer,
)

NAME = "Small-signal gain"
# reference noise levels when there is no zone: the default plant's (designer.sim.plants)
GYRO_NOISE_REF = 0.007  # rad/s per sample
ATT_NOISE_REF = 0.0002  # rad
PM_WARN_DEG = 30.0  # a resonant peak of at most 1 / (2 sin(PM / 2)) = 1.9 (5.7 dB)
GYRO_CUTOFF_HZ = 40.0  # PX4 IMU_GYRO_CUTOFF default: the module reads the filtered rates
# below this lead of the PD at its crossover the fix is the ratio kd / kp, not the gain level
LEAD_MIN_DEG = 45.0
POLE_WARN = 1.0  # 1/s: inside a linear zone, an error decaying slower than exp(-t) (WARN)


def _slope(k: float, a: float, eps: float, noise: float) -> float:
    """Small-signal gain of k sig^a: k eps^(a-1) in a zone, k a noise^(a-1) without."""
    return k * eps ** (a - 1.0) if eps > 0 else k * a * noise ** (a - 1.0)


def phase_margin(kp: float, kd: float, lags: tuple[float, ...], delay: float
                 ) -> tuple[float, float]:
    """(crossover w_c rad/s, phase margin deg) of (kp + kd s) / s^2 with first-order lags of
    time constants ``lags`` and a pure ``delay``; |L| falls monotonically, so w_c is bracketed
    and bisected (in log w)."""
    def mag(w: float) -> float:
        m = math.hypot(kp, kd * w) / (w * w)
        for t in lags:
            m /= math.hypot(1.0, w * t)
        return m

    lo, hi = 1e-6, 1e7
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if mag(mid) > 1.0 else (lo, mid)
    w = math.sqrt(lo * hi)
    phase = math.atan2(kd * w, kp) - sum(math.atan(w * t) for t in lags) - w * delay
    return w, math.degrees(phase)


def observer_gains(design: Design, axis: int = 0, noise: float = GYRO_NOISE_REF
                   ) -> tuple[float, float]:
    """Small-signal gains (l0, l1) of eq. 5's innovations on one axis at the gyro noise
    ``noise``: the slope of lam0 sig^(2/3) at noise and of lam1 sig^(1/2) at lam0
    noise^(2/3)."""
    lam0, lam1, _ = observer_lambdas(design, axis)
    a0, a1 = (float(a) for a in OBS_EXP[:2])
    return (lam0 * a0 * noise ** (a0 - 1.0),
            lam1 * a1 * (lam0 * noise ** a0) ** (a1 - 1.0))


def gyro_loop(design: Design, axis: int, kp: float, kd: float, w: np.ndarray) -> np.ndarray:
    """L(jw) of one axis whose law reads the gyro, with the D term (controller.rate_d k_dd
    through its first-order low-pass tau_d): (kp + kd s + k_dd s^2 / (1 + tau_d s)) / s^2 x
    the motors, the output low-pass, PX4's gyro low-pass and 1.5 samples of delay (the loop
    :func:`phase_margin` bisects, with the D term's second zero)."""
    tau, tau_f = design.vehicle.motor_time_constant, output_time_constants(design)[axis]
    kdd, tau_d = rate_d_terms(design)[axis]
    tau_g = 1.0 / (2.0 * math.pi * GYRO_CUTOFF_HZ)
    s = 1j * np.asarray(w, dtype=float)
    lead = kp + kd * s + kdd * s * s / (1.0 + tau_d * s)
    lags = 1.0 / ((1.0 + tau * s) * (1.0 + tau_f * s) * (1.0 + tau_g * s))
    return lead / (s * s) * lags * np.exp(-1.5 * design.dt * s)


def observer_loop(design: Design, axis: int, kp: float, kd: float,
                  w: np.ndarray) -> np.ndarray:
    """L(jw) at the torque command of one axis whose law reads the observer's rate: plant
    1/(J s^2) behind the motors and the output low-pass, attitude measured with 1.5 h of
    delay, the gyro also through PX4's low-pass; eq. 5 linearised (:func:`observer_gains`),
    fed the applied torque (through its motor model when torque_input is "motors"); the law
    u = J (-kp e - kd gamma0 - gamma1) with gamma0, gamma1 one sample old (and the D term's
    -k_dd s / (1 + tau_d s) gamma0 when controller.rate_d asks for one)."""
    v, h = design.vehicle, design.dt
    J = v.inertia[axis]
    tau, tau_f = v.motor_time_constant, output_time_constants(design)[axis]
    tau_g, tau_m = 1.0 / (2.0 * math.pi * GYRO_CUTOFF_HZ), observer_motor_lag(design)
    l0, l1 = observer_gains(design, axis)
    s = 1j * np.asarray(w, dtype=float)
    lag = lambda t: 1.0 / (1.0 + t * s)  # noqa: E731
    delay, old = np.exp(-1.5 * h * s), np.exp(-h * s)
    plant = lag(tau_f) * lag(tau) / (J * s * s)  # eta per unit torque command
    e = delay * plant  # measured attitude
    y = lag(tau_g) * delay * s * plant  # measured eta'
    u_obs = lag(tau_m) * lag(tau_f)  # the torque the observer is fed (tau_m = 0: none)
    # (s + l0) g0 - g1 = l0 y + u_obs / J;  l1 l0 g0 + s g1 = l1 l0 y
    det = (s + l0) * s + l1 * l0
    g0 = ((l0 * y + u_obs / J) * s + l1 * l0 * y) / det
    g1 = ((s + l0) * l1 * l0 * y - l1 * l0 * (l0 * y + u_obs / J)) / det
    kdd, tau_d = rate_d_terms(design)[axis]
    rate_gain = kd + kdd * s / (1.0 + tau_d * s)
    return J * (kp * e + rate_gain * old * g0 + old * g1)


def loop_margin(resp: np.ndarray, w: np.ndarray) -> tuple[float, float]:
    """(crossover rad/s, phase margin deg) of a loop response on a rising grid ``w``: the
    smallest margin over the crossovers of |L| = 1, the phase unwrapped from -180 deg at the
    low end (a double integrator's); (nan, 90) when |L| never crosses 1."""
    mag = np.abs(resp)
    ph = np.unwrap(np.angle(resp))
    ph -= 2.0 * math.pi * round((ph[0] + math.pi) / (2.0 * math.pi))
    k = np.flatnonzero((mag[:-1] >= 1.0) != (mag[1:] >= 1.0))
    if k.size == 0:
        return math.nan, 90.0
    # interpolate each crossover in log|L| against log w
    lw, lm = np.log(w), np.log(mag)
    t = lm[k] / (lm[k] - lm[k + 1])
    wc = np.exp(lw[k] + t * (lw[k + 1] - lw[k]))
    pm = np.degrees(ph[k] + t * (ph[k + 1] - ph[k])) + 180.0
    j = int(np.argmin(pm))
    return float(wc[j]), float(pm[j])


def small_signal(design: Design) -> list[dict[str, float]]:
    """Per axis: kp, kd, the PD's slowest pole rate (1/s), the loop's crossover (rad/s) and
    phase margin (deg)."""
    c, tau, h = design.controller, design.vehicle.motor_time_constant, design.dt
    eps_e, eps_r = c.linear_zone
    tau_g = 1.0 / (2.0 * math.pi * GYRO_CUTOFF_HZ)
    tau_f = output_time_constants(design)
    from_obs = rate_from_observer(design)
    grid = np.logspace(-2.0, math.log10(math.pi / h), 4000)
    rows = []
    for i in range(3):
        kp = _slope(c.k1[i], c.alpha1, eps_e, ATT_NOISE_REF)
        kd = _slope(c.k2[i], c.alpha2, eps_r, GYRO_NOISE_REF)
        kdd = c.rate_d[i]
        roots = np.roots([1.0 + kdd, kd, kp])
        lags = (tau, tau_f[i], tau_g)
        if from_obs[i]:
            wc, pm = loop_margin(observer_loop(design, i, kp, kd, grid), grid)
        elif kdd > 0.0:
            wc, pm = loop_margin(gyro_loop(design, i, kp, kd, grid), grid)
        else:
            wc, pm = phase_margin(kp, kd, lags, 1.5 * h)
        rows.append({"kp": kp, "kd": kd, "pole": float(-roots.real.max()), "wc": wc, "pm": pm})
    return rows


def check_small_signal(design: Design) -> CheckResult:
    """Small-signal gain: kp, kd of the law at the noise level (or in its linear zone) and the
    phase margin of `(kp + kd s)/s^2` (plus the D term's `k_dd s^2/(1 + tau_d s)` when `rate_d`
    is set) with `motor_time_constant`, the output low-pass, PX4's 40 Hz gyro filter and 1.5
    samples of delay at its crossover: WARN below 30 deg; on an axis with `rate_source =
    "observer"` the loop with eq. 5 linearised in it, and a WARN when the observer's rate errs
    by more than the rate zone while it learns the load."""
    c = design.controller
    eps_e, eps_r = c.linear_zone
    zone = eps_e > 0 and eps_r > 0
    rule = (f"phase margin of (kp + kd s + k_dd s^2 / (1 + tau_d s))/s^2 (k_dd, tau_d the D "
            f"term of controller.rate_d, rate_d_cutoff; 0 without) with the motors (tau = "
            f"motor_time_constant), the "
            f"output low-pass (controller.torque_cutoff), PX4's {GYRO_CUTOFF_HZ:g} Hz gyro "
            f"low-pass and 1.5 samples of delay >= {PM_WARN_DEG:g} deg (WARN); kp, kd the "
            "small-signal gains "
            + ("in the linear zone" if zone else
               f"at the gyro noise {GYRO_NOISE_REF:g} rad/s (no linear zone)")
            + "; an axis whose rate is the observer's (rate_source) with eq. 5 linearised at "
            "that noise in the loop instead of the gyro, the smallest margin of its crossovers, "
            "and WARN when that rate errs by more than eps_r (10x the gyro noise without a "
            "zone) while eq. 5 learns the FTDO row's load step; with a zone, WARN when the "
            f"PD's slowest pole is below {POLE_WARN:g} 1/s")
    if not (all(k > 0 for k in (*c.k1, *c.k2)) and 0 < c.alpha1 < 1 and 0 < c.alpha2 < 1):
        return CheckResult(NAME, Verdict.FAIL, "not run: gains or exponents out of range", rule,
                           "make controller.k1 and k2 > 0 and controller.alpha1, alpha2 lie in "
                           "(0, 1) (the Positivity and Lemma 1 rows)")
    rows = small_signal(design)
    obs = rate_from_observer(design)
    parts = [f"{AXES[i]}{' (rate: observer)' if obs[i] else ''} kp {r['kp']:.3g} kd "
             f"{r['kd']:.3g}{f' D {c.rate_d[i]:.3g}' if c.rate_d[i] > 0 else ''} "
             f"PM {r['pm']:.0f} deg at {r['wc']:.3g} rad/s"
             for i, r in enumerate(rows)]
    if zone:
        value = (f"linear zone |e| < {eps_e:g} rad, |e'| < {eps_r:g} rad/s: finite time to it, "
                 "then exponential (slowest pole " + "/".join(f"{r['pole']:.3g}" for r in rows)
                 + " 1/s); " + "; ".join(parts))
    elif eps_e > 0 or eps_r > 0:
        value = f"linear zone on one exponent only ({eps_e:g}, {eps_r:g}); " + "; ".join(parts)
    else:
        value = "no linear zone (the paper's law): " + "; ".join(parts)
    fixes = []
    if any(obs):
        peak = max(rate_error_peak(design, i) for i in range(3) if obs[i])
        bound = rate_error_bound(design)
        value += (f"; the observer's rate errs by up to {peak:.3g} rad/s while eq. 5 learns "
                  "the FTDO row's load step")
        if peak > bound:
            on = ", ".join(a for a, o in zip(AXES, obs, strict=True) if o)
            fixes.append(f"the rate the law reads on {on} (rate_source \"observer\") errs by "
                         f"up to {peak:.3g} rad/s > "
                         f"{bound:.3g} while the observer learns a load step: the law loses "
                         "its rate damping until then; keep rate_source \"gyro\" there (a larger "
                         "observer.L shrinks the error only down to eq. 5's discretisation "
                         "chattering)")
    low = [i for i, r in enumerate(rows) if r["pm"] < PM_WARN_DEG]
    # the PD's own lead at the crossover: without it no lower crossover helps
    leadless = [i for i in low if math.isfinite(rows[i]["wc"]) and math.degrees(math.atan2(
        rows[i]["kd"] * rows[i]["wc"], rows[i]["kp"])) < LEAD_MIN_DEG]
    fast = [i for i in low if i not in leadless]
    if leadless:
        names = ", ".join(f"{AXES[i]} {rows[i]['pm']:.0f} deg" for i in leadless)
        how = ("narrow eps_r of controller.linear_zone or raise k2 (kd = k2 eps_r^(alpha2 - 1)), "
               "or widen eps_e or lower k1 (kp = k1 eps_e^(alpha1 - 1))" if zone else
               "raise k2 or lower k1")
        fixes.insert(0, f"the rate gain gives no phase lead at the crossover ({names}: "
                     f"atan(kd w_c / kp) < {LEAD_MIN_DEG:g} deg): {how}")
    if fast:
        names = ", ".join(f"{AXES[i]} {rows[i]['pm']:.0f} deg" for i in fast)
        how = ("widen controller.linear_zone or lower k1 and k2 (kp = k1 eps_e^(alpha1 - 1), "
               "kd = k2 eps_r^(alpha2 - 1)): a crossover below 1 / (2 tau) keeps the motor lag "
               "under 27 deg; or add phase lead with controller.rate_d" if zone else
               "set controller.linear_zone (e.g. [0.02, 0.2]) or lower k2")
        fixes.insert(0, f"the motors cannot follow the small-signal gain ({names}): {how}")
    slow = [f"{AXES[i]} {r['pole']:.3g} 1/s" for i, r in enumerate(rows)
            if zone and not r["pole"] >= POLE_WARN]
    if slow:
        fixes.append(f"inside the linear zone the PD's slowest pole is too slow to settle the "
                     f"error ({', '.join(slow)} < {POLE_WARN:g} 1/s): narrow "
                     "controller.linear_zone (kp = k1 eps_e^(alpha1 - 1), kd = k2 "
                     "eps_r^(alpha2 - 1))")
    if fixes:
        return CheckResult(NAME, Verdict.WARN, value, rule, "; ".join(fixes))
    return CheckResult(NAME, Verdict.PASS, value, rule)


def rate_error_bound(design: Design) -> float:
    """Largest error of the law's rate (rad/s) the row accepts on an observer axis: the rate
    zone eps_r (where the law is linear), or 10x the reference gyro noise without a zone."""
    eps_r = design.controller.linear_zone[1]
    return eps_r if eps_r > 0 else 10.0 * GYRO_NOISE_REF
