"""Limit cycle: the oscillation harmonic balance predicts per axis, or none and its margin.

The model.  One axis of the discrete law (one step per sample, at the design's loop.rate_hz:
the plant presets carry no loop rate of their own; the simulator flies that one) in loop with
one axis of the plant, linear but for the law's and the observer's fractional powers:

* plant: J_p theta'' = torque - kdw theta' (J_p the plant's inertia: the design's x
  inertia_scale, plus a point load's; kdw its angular_damping), the applied torque through a
  first-order motor lag (the mean of the plant's motor_tau_up and _down; none without
  allocation) and held over the sample (exact ZOH);
* sensors: the gyro plus white noise (gyro_noise per sample) through the plant's low-pass of
  gyro_cutoff_hz (first order, or PX4's biquad with gyro_filter_order 2: the simulator's,
  :func:`designer.sim.plants.gyro_filter`), the attitude plus att_noise att_delay samples late
  (the Euler plant: both late, no low-pass, no motors);
* law (docs/derivation.md): u = J (-k1 sig^a1(e) - k2 sig^a2(r) - gamma1 - k_dd r'_f), sig with
  controller.linear_zone, r from the gyro or the observer (rate_source), the D term's
  low-passed derivative, the output low-pass torque_cutoff;
* observer (eq. 5) fed the applied torque (or its motor model, torque_input "motors"): its
  three nonlinearities of gamma0 - eta', lam0 sig^(2/3), lam1 lam0^(1/2) sig^(1/3) (eq. 5's
  nested powers) and lam2 sign, each replaced by its describing function.
Left out: the reaching law u_n (eq. 12; inert at Table I's nu), the torque saturation (a cycle
beyond torque_max is said to be), the gyroscopic coupling and the motors' thrust limits.

Harmonic balance.  The describing function of k sig^a for a sinusoid of amplitude A is
N(A) = k c(a) A^(a-1), c(a) = (2 / sqrt(pi)) Gamma((a+2)/2) / Gamma((a+3)/2) (c(1) = 1; c(0) =
4/pi, the relay's); with the zone eps it is eps^(a-1) for A <= eps and, above, the same integral
split at asin(eps / A) (incomplete beta functions).  Unknowns: the frequency, the applied
torque's amplitude U and the amplitude A0 of the observer's input.  Given A0 and the
frequency, the observer's gains are known, the loop's signals per unit torque follow (the
loop's state-space, opened at the applied torque), U = A0 / |gamma0 - eta'| and with it the
amplitudes at the law's two powers and their gains; the balance is one complex residual, whose
zeros are found on a grid of (A0, frequency) by the winding of its phase around each cell and
polished by Newton's method.  This covers the law's cycle against the lags and the observer's
own (eq. 5's relay against the motor lag, docs/derivation.md, "The observer's motor model").
The cycle reported is the solution of largest torque; its attitude amplitude is the plant's
response.  Without one: none, and the margin, the smallest factor (>= 1, up to 1000) on k1 and
k2 together at which the law's two powers would balance the loop.

Noise.  With Gaussian noise of standard deviation s besides the sinusoid at a nonlinearity's
input (the dual-input describing function) the sinusoid's gain is N_A(A, s) = (2 / (pi A))
int_0^pi g(A sin p) sin p dp and the noise's N_R(A, s) = (1 / pi) int_0^pi g'(A sin p) dp, g =
E f(x + s n) (closed form by Kummer's function for sig^a, Gauss-Hermite with a zone).  N_A is
bounded by N_R(0, s) = k a s^(a-1) 2^((a-1)/2) Gamma(a/2) / sqrt(pi): noise lowers the gain
a small sinusoid sees, and a cycle that needs more is quenched.  The dither s is the sensor noise
as it reaches the nonlinearity with the loop opened plus the loop's own response to the noise
below half the cycle's frequency (a slowly moving offset, which lowers the gain the cycle
sees), the loop linearised at the noise's gains N_R with the cycle, a fixed point; the loop's
response near the cycle's frequency is its jitter, not dither.  Where no cycle survives, the
noise drives the loop linearised at N_R(0, s) (s of that closed loop, its discrete Lyapunov
equation, a fixed point): a noise-driven oscillation when its sensitivity 1 / (1 - G) peaks
at MS_HUMP or more within the log detector's band (1 Hz to 0.8 Nyquist), at that peak's
frequency, its amplitudes the equivalent sinusoid sqrt(2 sum P df) of the torque and attitude
PSD over the 0.5 Hz bins within two of it (``designer log``'s measure of a peak).

Verdicts.  Not reported (below the floor, the observer's discrete chattering among them):
torque amplitude under FLOOR_TORQUE_FRACTION of torque_max and attitude under
FLOOR_ATTITUDE_DEG.  FAIL: a cycle above FAIL_TORQUE_FRACTION of torque_max or
FAIL_ATTITUDE_DEG.  WARN: any other cycle or noise-driven oscillation above
WARN_TORQUE_FRACTION of torque_max or WARN_ATTITUDE_DEG (the Deployed closed loop row's levels:
the homogeneous law against a lag always holds some cycle, and ``designer tune`` counts every
WARN row); between the floor and those it is reported and PASSes.
``plant`` None: the design's motor_time_constant, the built-in plant's 40 Hz gyro low-pass and
one sample of attitude delay, no noise (the Deployed closed loop row's plant).

Measured against the simulator (the generated C on the rigid plant, noise-free, the paper's
design at 12.5 / 20 / 50 ms motors): frequencies 1.3-3.0 % below, torque amplitudes 1.06-1.11x,
attitude 1.09-1.19x (tests/test_limit_cycle.py); the simulator's four-sub-step motor update
puts its cycle 2-3 % above that of the exact lag.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
from scipy import linalg, special

from designer.analysis.result import CheckResult, Verdict
from designer.design import AXES, Design
from designer.law import (
    observer_lambdas,
    observer_motor_lag,
    output_time_constants,
    rate_d_terms,
    rate_from_observer,
)
from designer.sim.plants import PlantConfig, filter_noise_gain, gyro_filter

NAME = "Limit cycle"
FLOOR_TORQUE_FRACTION = 0.001  # of torque_max: below, with the attitude, not reported
FLOOR_ATTITUDE_DEG = 0.001
WARN_TORQUE_FRACTION = 0.05  # of torque_max: the Deployed closed loop row's levels
WARN_ATTITUDE_DEG = 0.1
FAIL_TORQUE_FRACTION = 0.25  # of torque_max: a self-sustained cycle beyond FAILs
FAIL_ATTITUDE_DEG = 0.5
WELCH_DF = 0.5  # Hz, the bins of designer.signals' 2 s windows
F_LOW = 0.05  # Hz, lowest frequency searched
N_FREQ = 500  # frequency grid (log-spaced, F_LOW to 0.995 Nyquist)
NOISE_ITER = 60  # fixed-point iterations of the noise levels
WANDER_ITER = 25
MS_HUMP = 2.0  # sensitivity peak from which the noise-driven response is a resonance (6 dB)


# ----------------------------------------------------------------------------- describing functions


def df_constant(a: float) -> float:
    """c(a) of N(A) = c(a) A^(a-1), the describing function of sig^a for a sinusoid."""
    return 2.0 / math.sqrt(math.pi) * math.exp(special.gammaln((a + 2) / 2)
                                               - special.gammaln((a + 3) / 2))


def _noise_slope(a: float) -> float:
    """E f'(n) of f = sig^a, n standard normal: a 2^((a-1)/2) Gamma(a/2) / sqrt(pi), with
    a Gamma(a/2) written 2 Gamma(a/2 + 1) (finite for the relay, a = 0)."""
    return 2.0 * 2.0 ** ((a - 1) / 2) * special.gamma(a / 2 + 1) / math.sqrt(math.pi)


_GL_X, _GL_W = np.polynomial.legendre.leggauss(24)
_GH_X, _GH_W = np.polynomial.hermite_e.hermegauss(60)
_GH_W = _GH_W / _GH_W.sum()


def _phase_nodes(rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quadrature over p in [0, pi/2] for the amplitude ratios rho = A / sigma (n_A, m): two
    Gauss-Legendre panels split where A sin p is a few sigma (the smoothed kink at 0)."""
    split = np.minimum(math.pi / 2, 6.0 / np.maximum(rho, 1e-300))[:, None]
    t, w = (_GL_X + 1) / 2, _GL_W / 2
    p = np.concatenate([split * t, split + (math.pi / 2 - split) * t], axis=1)
    wp = np.concatenate([split * w, (math.pi / 2 - split) * w], axis=1)
    return p, wp


@lru_cache(maxsize=16)
def _power_table(a: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rho, n_A, n_R) of sig^a under unit noise: N_A(A, s) = s^(a-1) n_A(A / s), the same for
    N_R, on a log grid of rho = A / s (closed-form Gaussian smoothing, Kummer's function)."""
    rho = np.logspace(-4, 4, 321)
    p, wp = _phase_nodes(rho)
    x = rho[:, None] * np.sin(p)
    big = x > 8.0  # E f(x + n) = f + f'' / 2 + ... there (Kummer's series is slow)
    xs = np.where(big, 1.0, x)
    k = 2.0 ** (a / 2) * math.exp(special.gammaln((a + 2) / 2)) / math.sqrt(math.pi) * \
        math.sqrt(2.0)
    g = k * xs * special.hyp1f1((1 - a) / 2, 1.5, -xs * xs / 2)
    gp = _noise_slope(a) * special.hyp1f1((1 - a) / 2, 0.5, -xs * xs / 2)
    xb = np.where(big, x, 1.0)
    g = np.where(big, xb ** a * (1 + a * (a - 1) / (2 * xb * xb)), g)
    gp = np.where(big, a * xb ** (a - 1) * (1 + (a - 1) * (a - 2) / (2 * xb * xb)), gp)
    n_a = 4.0 / (math.pi * rho) * np.sum(wp * g * np.sin(p), axis=1)
    n_r = 2.0 / math.pi * np.sum(wp * gp, axis=1)
    return rho, n_a, n_r


@dataclass(frozen=True)
class Odd:
    """k sig^a with a linear zone |x| < eps (eps 0: none; a 0: the relay k sign)."""

    k: float
    a: float
    eps: float = 0.0

    def f(self, x: np.ndarray) -> np.ndarray:
        ax = np.abs(x)
        if self.eps > 0:
            return self.k * np.sign(x) * np.maximum(ax, self.eps) ** self.a * np.minimum(
                ax / self.eps, 1.0)
        return self.k * np.sign(x) * ax ** self.a

    def gains(self, amp: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
        """(N_A, N_R) at sinusoid amplitudes ``amp`` with Gaussian noise ``sigma``."""
        amp = np.maximum(np.asarray(amp, dtype=float), 1e-300)
        a, k, eps = self.a, self.k, self.eps
        if eps <= 0 and sigma <= 0:
            nr = 2.0 * special.gamma(a / 2 + 1) / (math.sqrt(math.pi)
                                                    * special.gamma((a + 1) / 2))
            return k * df_constant(a) * amp ** (a - 1), k * nr * amp ** (a - 1)
        if eps <= 0:
            rho, n_a, n_r = _power_table(a)
            r = amp / sigma
            lr = np.log(np.clip(r, rho[0], rho[-1]))
            na = np.exp(np.interp(lr, np.log(rho), np.log(n_a)))
            nr = np.exp(np.interp(lr, np.log(rho), np.log(n_r)))
            far = r > rho[-1]  # the noise-free gains there
            na0, nr0 = Odd(1.0, a).gains(amp, 0.0)
            s = sigma ** (a - 1)
            return k * np.where(far, na0, s * na), k * np.where(far, nr0, s * nr)
        if sigma <= 0:
            return self._zone_exact(amp)
        return self._zone_noisy(amp, sigma)

    def _zone_exact(self, amp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a, k, eps = self.a, self.k, self.eps
        lin = eps ** (a - 1)
        A = np.maximum(amp, eps)
        p0 = np.arcsin(eps / A)
        t0 = np.sin(p0) ** 2

        def tail(n: float) -> np.ndarray:  # int_{p0}^{pi/2} sin^n
            b = (n + 1) / 2
            return 0.5 * special.beta(b, 0.5) * special.betaincc(b, 0.5, t0)

        na = 4.0 / (math.pi * A) * (lin * A * (p0 / 2 - np.sin(2 * p0) / 4) + A ** a * tail(a + 1))
        nr = 2.0 / math.pi * (p0 * lin + a * A ** (a - 1) * tail(a - 1))
        inside = amp <= eps
        return k * np.where(inside, lin, na), k * np.where(inside, lin, nr)

    def _zone_noisy(self, amp: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
        p, wp = _phase_nodes(amp / sigma)
        x = amp[:, None, None] * np.sin(p)[..., None] + sigma * _GH_X
        fx = self.f(x)
        g = fx @ _GH_W
        gp = (fx * _GH_X) @ _GH_W / sigma  # Stein: E f'(x + s n) = E[f(x + s n) n] / s
        na = 4.0 / (math.pi * amp) * np.sum(wp * g * np.sin(p), axis=1)
        nr = 2.0 / math.pi * np.sum(wp * gp, axis=1)
        return na, nr

    def sinus_gain(self, sigma: float) -> Callable[[np.ndarray], np.ndarray]:
        """amp -> N_A(amp, sigma), vectorised (a log-log table with a zone and noise)."""
        if self.eps <= 0 or sigma <= 0:
            return lambda amp: self.gains(amp, sigma)[0]
        grid = np.logspace(math.log10(sigma) - 3.0, math.log10(sigma) + 5.0, 120)
        lg, ln = np.log(grid), np.log(self.gains(grid, sigma)[0])
        a = self.a

        def table(amp: np.ndarray) -> np.ndarray:
            x = np.log(np.maximum(np.asarray(amp, dtype=float), 1e-300))
            out = np.exp(np.interp(x, lg, ln))
            return np.where(x > lg[-1], np.exp(ln[-1] + (a - 1) * (x - lg[-1])), out)
        return table


# ----------------------------------------------------------------------------- the loop


@dataclass(frozen=True)
class Axis:
    """One axis of the loop: the law's, the observer's and the plant's numbers."""

    h: float
    J: float  # the law's inertia
    Jp: float  # the plant's
    tau: float  # motor lag (0: none)
    alpha_g: float  # first-order gyro low-pass gain per sample (1: none)
    delay: int
    euler: bool  # the Euler plant: the rate delayed too, no low-pass
    law_e: Odd
    law_r: Odd
    kdd: float
    tau_d: float
    tau_f: float
    tau_m: float
    rate_obs: bool
    obs: tuple[Odd, Odd, Odd]
    sigma_g: float  # gyro noise per sample (rad/s)
    sigma_a: float  # attitude noise (rad)
    torque_max: float
    kdw: float = 0.0  # the plant's angular damping (N m s)
    # the gyro's biquad (b0, b1, b2, a1, a2), Direct Form II (gyro_filter_order 2; then
    # alpha_g is 1), None: first order
    biquad: tuple[float, float, float, float, float] | None = None


def _mean(x: object) -> float:
    return float(np.mean(np.asarray(x, dtype=float)))


def _per_axis(x: object) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 2:
        a = a.mean(axis=0)
    return np.broadcast_to(a, (3,)).astype(float)


def default_plant(design: Design) -> PlantConfig:
    """The plant of ``plant=None``: the design's motors, 40 Hz gyro low-pass, one sample of
    delay, no noise."""
    tau = design.vehicle.motor_time_constant
    return PlantConfig(motor_tau_up=tau, motor_tau_down=tau, gyro_noise=0.0, att_noise=0.0,
                       att_delay=1)


def axes_of(design: Design, plant: PlantConfig | None = None) -> list[Axis]:
    """The three :class:`Axis` of ``design`` flown on ``plant``."""
    cfg = default_plant(design) if plant is None else plant
    c, v, h = design.controller, design.vehicle, design.dt
    euler = cfg.kind == "euler"
    tau = 0.0 if euler or not cfg.allocation else 0.5 * (_mean(cfg.motor_tau_up)
                                                          + _mean(cfg.motor_tau_down))
    ag = 1.0 if euler or cfg.gyro_cutoff_hz <= 0 else 1.0 - math.exp(
        -2.0 * math.pi * cfg.gyro_cutoff_hz * h)
    bq = None
    if not euler and cfg.gyro_filter_order == 2:
        ag, bq = 1.0, gyro_filter(cfg, h)
        if bq == (1.0, 0.0, 0.0, 0.0, 0.0):  # disabled, as PX4's
            bq = None
    kdw = np.zeros(3) if euler else _per_axis(cfg.angular_damping)
    scale = _per_axis(cfg.inertia_scale)
    pos = _per_axis(cfg.load_position)
    m = _mean(cfg.load_mass)
    load = m * (np.sum(pos * pos) - pos * pos)
    noise_g, noise_a = _per_axis(cfg.gyro_noise), _mean(cfg.att_noise)
    eps_e, eps_r = c.linear_zone
    tau_f, tau_m = output_time_constants(design), observer_motor_lag(design)
    rd, ro = rate_d_terms(design), rate_from_observer(design)
    out = []
    for i in range(3):
        lam = observer_lambdas(design, i)
        obs = (Odd(lam[0], 2.0 / 3.0), Odd(lam[1] * math.sqrt(lam[0]), 1.0 / 3.0),
               Odd(lam[2], 0.0))
        out.append(Axis(h, v.inertia[i], v.inertia[i] * scale[i] + load[i], tau, ag,
                        max(int(cfg.att_delay), 0), euler, Odd(c.k1[i], c.alpha1, eps_e),
                        Odd(c.k2[i], c.alpha2, eps_r), rd[i][0], rd[i][1], tau_f[i], tau_m,
                        ro[i], obs, float(noise_g[i]), noise_a, v.torque_max[i],
                        float(kdw[i]), bq))
    return out


# signals the state-space models return, in this order
_SIG = ("e", "r", "e0", "u", "theta", "g1", "dr")


def state_space(ax: Axis, gains: tuple[float, ...] | None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) of one axis, x+ = A x + B w, signals (:data:`_SIG`) = C x + D w.

    ``gains`` = (N_e, N_r, l0, l1, l2): the linearised gains of k1 sig^a1, k2 sig^a2 and the
    observer's three nonlinearities.  N_e None opens the loop at the applied torque, w = (u,
    gyro noise, attitude noise); else w = (gyro noise, attitude noise).
    """
    n_e, n_r, l0, l1, l2 = gains
    closed = n_e is not None
    names = ["th", "om"] + (["tm"] if ax.tau > 0 else [])
    names += [f"b{j}" for j in range(1, ax.delay + 1)]
    if ax.euler:
        names += [f"v{j}" for j in range(1, ax.delay + 1)]
    elif ax.biquad is not None:
        names += ["gw1", "gw2"]
    elif ax.alpha_g < 1.0:
        names.append("gp")
    if ax.kdd > 0:
        names.append("rf")
    if closed and ax.tau_f > 0:
        names.append("uf")
    if ax.tau_m > 0:
        names.append("um")
    names += ["g0", "g1", "g2"]
    ix = {s: k for k, s in enumerate(names)}
    inputs = (["ng", "na"] if closed else ["U", "ng", "na"])
    n, m = len(names), len(inputs)

    def vec(**terms: float) -> np.ndarray:
        v = np.zeros(n + m)
        for key, val in terms.items():
            v[ix[key] if key in ix else n + inputs.index(key)] += val
        return v

    att_now = vec(th=1.0, na=1.0)
    e = vec(**{f"b{ax.delay}": 1.0}) if ax.delay else att_now
    rate_now = vec(om=1.0, ng=1.0)
    if ax.euler:
        y = vec(**{f"v{ax.delay}": 1.0}) if ax.delay else rate_now
    elif ax.biquad is not None:
        b0, b1, b2, a1, a2 = ax.biquad
        w0 = rate_now - vec(gw1=a1, gw2=a2)
        y = b0 * w0 + vec(gw1=b1, gw2=b2)
    elif "gp" in ix:
        y = vec(gp=1.0 - ax.alpha_g) + ax.alpha_g * rate_now
    else:
        y = rate_now
    e0 = vec(g0=1.0) - y
    r = vec(g0=1.0) if ax.rate_obs else y
    dr = (r - vec(rf=1.0)) / (ax.h + ax.tau_d) if ax.kdd > 0 else np.zeros(n + m)
    if closed:
        cmd = ax.J * (-n_e * e - n_r * r - vec(g1=1.0) - ax.kdd * dr)
        if ax.tau_f > 0:
            a = ax.h / (ax.h + ax.tau_f)
            u = (1 - a) * vec(uf=1.0) + a * cmd
        else:
            u = cmd
    else:
        u = vec(U=1.0)
    u_obs = u
    nxt: dict[str, np.ndarray] = {}
    if ax.tau_m > 0:
        am = ax.h / (ax.h + ax.tau_m)
        u_obs = (1 - am) * vec(um=1.0) + am * u
        nxt["um"] = u_obs
    # the plant over one sample, the applied torque held (exact)
    k = 3 if ax.tau > 0 else 2
    E = _plant_step(ax.Jp, ax.tau, ax.h, ax.kdw)
    pl = names[:k]
    for row, s in enumerate(pl):
        nxt[s] = sum(E[row, j] * vec(**{pl[j]: 1.0}) for j in range(k)) + E[row, k] * u
    for j in range(1, ax.delay + 1):
        nxt[f"b{j}"] = att_now if j == 1 else vec(**{f"b{j - 1}": 1.0})
        if ax.euler:
            nxt[f"v{j}"] = rate_now if j == 1 else vec(**{f"v{j - 1}": 1.0})
    if "gp" in ix:
        nxt["gp"] = y
    if "gw1" in ix:
        nxt["gw1"], nxt["gw2"] = w0, vec(gw1=1.0)
    if "rf" in ix:
        b = ax.h / (ax.h + ax.tau_d)
        nxt["rf"] = vec(rf=1.0) + b * (r - vec(rf=1.0))
    if "uf" in ix:
        nxt["uf"] = u
    h = ax.h
    nxt["g0"] = vec(g0=1.0) + h * (vec(g1=1.0) - l0 * e0 + u_obs / ax.J)
    nxt["g1"] = vec(g1=1.0) + h * (vec(g2=1.0) - l1 * e0)
    nxt["g2"] = vec(g2=1.0) - h * l2 * e0
    M = np.stack([nxt[s] for s in names])
    out = np.stack([e, r, e0, u, vec(th=1.0), vec(g1=1.0), dr])
    return M[:, :n], M[:, n:], out[:, :n], out[:, n:]


@lru_cache(maxsize=64)
def _plant_step(Jp: float, tau: float, h: float, kdw: float = 0.0) -> np.ndarray:
    """exp(h [[A, B], [0, 0]]) of theta' = omega, Jp omega' = torque - kdw omega (the motor's
    first-order lag of tau in between when tau > 0): the zero-order-hold step, state then
    input column."""
    k = 3 if tau > 0 else 2
    Ac = np.zeros((k + 1, k + 1))
    Ac[0, 1] = 1.0
    Ac[1, 1] = -kdw / Jp
    if tau > 0:
        Ac[1, 2], Ac[2, 2], Ac[2, 3] = 1.0 / Jp, -1.0 / tau, 1.0 / tau
    else:
        Ac[1, 2] = 1.0 / Jp
    return linalg.expm(Ac * h)


def responses(ax: Axis, gains: tuple[float, ...], f: np.ndarray, column: int = 0
              ) -> np.ndarray:
    """Signals (:data:`_SIG`, rows) per unit of input ``column`` at frequencies ``f`` Hz."""
    A, B, C, D = state_space(ax, gains)
    z = np.exp(2j * math.pi * f * ax.h)
    M = z[:, None, None] * np.eye(A.shape[0]) - A
    X = np.linalg.solve(M, np.broadcast_to(B[:, column], (f.size, A.shape[0]))[..., None])
    return (X[..., 0] @ C.T).T + D[:, column][:, None]


# ----------------------------------------------------------------------------- harmonic balance


@dataclass(frozen=True)
class Balance:
    """A harmonic-balance solution: frequency, amplitudes at the law's and observer's inputs."""

    freq: float  # Hz
    torque: float  # applied torque amplitude, N m
    attitude: float  # rad
    amp_e: float
    amp_r: float
    amp_0: float


def _grid(ax: Axis) -> np.ndarray:
    return np.logspace(math.log10(F_LOW), math.log10(0.995 / (2 * ax.h)), N_FREQ)


def _observer_gains(ax: Axis, amp0: float, sigma0: float, which: int) -> tuple[float, ...]:
    """The observer's three gains at ``amp0`` with noise ``sigma0`` (which 0: the sinusoid's
    N_A, 1: the noise's N_R)."""
    return tuple(float(o.gains(np.array([amp0]), sigma0)[which][0]) for o in ax.obs)


def _balance_rhs(ax: Axis, s: np.ndarray, f: np.ndarray) -> np.ndarray:
    """-(1/F + J gamma1 + J k_dd r'_f) per unit of applied torque, F the output low-pass: what
    the law's two power terms must give, J (N_e E + N_r R), for the loop to balance."""
    inv_f: np.ndarray | float = 1.0
    if ax.tau_f > 0:
        z = np.exp(2j * math.pi * f * ax.h)
        a = ax.h / (ax.h + ax.tau_f)
        inv_f = (z - (1 - a)) / (a * z)
    return -(inv_f + ax.J * s[5] + ax.J * ax.kdd * s[6])


@dataclass
class _Balancer:
    """Harmonic balance of one axis at given noise levels (sigma_e, sigma_r, sigma_0): the
    residual over the (A0, frequency) grid, its zeros and the margin (module docstring)."""

    ax: Axis
    sig: tuple[float, float, float]

    def __post_init__(self) -> None:
        self.f = _grid(self.ax)
        self.gain_e = self.ax.law_e.sinus_gain(self.sig[0])
        self.gain_r = self.ax.law_r.sinus_gain(self.sig[1])

    def ratio(self, amp0: float, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(w, U) at ``amp0`` over ``f``: what the law's two powers give, J (N_e E + N_r R) at
        the amplitudes U makes them see, over what the balance needs (:func:`_balance_rhs`);
        the loop balances where w = 1, and with k1, k2 times g where w = 1 / g."""
        s = responses(self.ax, (None, None, *_observer_gains(self.ax, amp0, self.sig[2], 0)), f)
        with np.errstate(all="ignore"):
            u = amp0 / np.abs(s[2])
            lhs = self.ax.J * (self.gain_e(np.abs(s[0]) * u) * s[0]
                               + self.gain_r(np.abs(s[1]) * u) * s[1])
            return lhs / _balance_rhs(self.ax, s, f), u

    def solve(self) -> tuple[Balance | None, float]:
        """(the solution of largest torque or None, the margin: inf when no factor up to 1000
        on k1 and k2 balances the loop, 1 with a solution)."""
        lo = max(self.sig[2], 1e-9) * 1e-3 if self.sig[2] > 0 else 1e-10
        a0 = np.logspace(math.log10(lo), 1.0, 34)
        w = np.array([self.ratio(float(a), self.f)[0] for a in a0])
        res = w - 1.0
        ph = np.angle(res)
        ok = np.isfinite(ph)

        def turn(x: np.ndarray, y: np.ndarray) -> np.ndarray:
            return np.angle(np.exp(1j * (y - x)))

        wind = (turn(ph[:-1, :-1], ph[:-1, 1:]) + turn(ph[:-1, 1:], ph[1:, 1:])
                + turn(ph[1:, 1:], ph[1:, :-1]) + turn(ph[1:, :-1], ph[:-1, :-1]))
        cells = ok[:-1, :-1] & ok[:-1, 1:] & ok[1:, :-1] & ok[1:, 1:] & (np.abs(wind) > math.pi)
        best = None
        for i, k in zip(*np.nonzero(cells), strict=True):
            b = self._polish(math.sqrt(a0[i] * a0[i + 1]), math.sqrt(self.f[k] * self.f[k + 1]))
            if b is not None and (best is None or b.torque > best.torque):
                best = b
        if best is not None:
            return best, 1.0
        # w real and in (0.001, 1) between neighbouring frequencies: a balance at g = 1 / w
        with np.errstate(all="ignore"):
            cross = (np.sign(w.imag[:, :-1]) != np.sign(w.imag[:, 1:])) & ok[:, :-1] & ok[:, 1:]
            t = w.imag[:, :-1] / (w.imag[:, :-1] - w.imag[:, 1:])
            real = (1 - t) * w.real[:, :-1] + t * w.real[:, 1:]
        real = real[cross & (w.real[:, :-1] > 0) & (w.real[:, 1:] > 0)]
        real = real[(real > 1e-3) & (real < 1.0)]
        return None, (1.0 / float(real.max()) if real.size else math.inf)

    def _polish(self, amp0: float, f0: float) -> Balance | None:
        """Newton's method on (log A0, log f) for w = 1 from a cell's centre; None if it leaves
        the band or does not converge."""
        x = np.array([math.log(amp0), math.log(f0)])
        fmax = 0.5 / self.ax.h
        for _ in range(30):
            pts = np.exp([x, x + [1e-6, 0.0], x + [0.0, 1e-6]])
            r = np.array([self.ratio(float(a), np.array([fq]))[0][0] - 1.0 for a, fq in pts])
            if not np.all(np.isfinite(r)):
                return None
            jac = np.array([[(r[1] - r[0]).real, (r[2] - r[0]).real],
                            [(r[1] - r[0]).imag, (r[2] - r[0]).imag]]) / 1e-6
            try:
                step = np.linalg.solve(jac, [-r[0].real, -r[0].imag])
            except np.linalg.LinAlgError:
                return None
            x = x + np.clip(step, -0.5, 0.5)
            if not F_LOW * 0.9 < math.exp(x[1]) < fmax:
                return None
            if np.max(np.abs(step)) < 1e-8 and abs(r[0]) < 1e-6:
                break
        else:
            return None
        amp0, fq = float(np.exp(x[0])), np.array([float(np.exp(x[1]))])
        w, u = self.ratio(amp0, fq)
        if not abs(w[0] - 1.0) < 1e-5:
            return None
        s = responses(self.ax, (None, None, *_observer_gains(self.ax, amp0, self.sig[2], 0)), fq)
        U = float(u[0])
        return Balance(float(fq[0]), U, abs(s[4, 0]) * U, abs(s[0, 0]) * U, abs(s[1, 0]) * U,
                       amp0)


# ----------------------------------------------------------------------------- noise


def _noise_gains(ax: Axis, amps: tuple[float, float, float], sig: tuple[float, float, float]
                 ) -> tuple[float, ...]:
    """The noise's gains N_R of the five nonlinearities with the cycle's amplitudes ``amps``
    (0: none) at their inputs."""
    ae, ar, a0 = amps
    ne = float(ax.law_e.gains(np.array([ae]), sig[0])[1][0])
    nr = float(ax.law_r.gains(np.array([ar]), sig[1])[1][0])
    return (ne, nr, *_observer_gains(ax, a0, sig[2], 1))


def closed_loop_sigmas(ax: Axis, gains: tuple[float, ...]
                       ) -> tuple[float, float, float] | None:
    """Standard deviations of the law's attitude and rate inputs and of the observer's input
    gamma0 - eta' in the closed loop linearised at ``gains``, driven by the plant's noise (the
    discrete Lyapunov equation); None when that loop is unstable."""
    A, B, C, D = state_space(ax, gains)
    if np.max(np.abs(np.linalg.eigvals(A))) >= 1.0:
        return None
    W = np.diag([ax.sigma_g ** 2, ax.sigma_a ** 2])
    with warnings.catch_warnings():  # a loop near its stability limit: judged by the result
        warnings.simplefilter("ignore", linalg.LinAlgWarning)
        P = linalg.solve_discrete_lyapunov(A, B @ W @ B.T)
    var = np.diag(C @ P @ C.T + D @ W @ D.T)[:3]
    if not (np.all(np.isfinite(var)) and np.all(var >= 0.0)):
        return None
    sd = np.sqrt(var)
    return float(sd[0]), float(sd[1]), float(sd[2])


def _noise_response(ax: Axis, gains: tuple[float, ...], f: np.ndarray) -> np.ndarray:
    """One-sided PSDs (rows: the signals of :data:`_SIG`) at ``f`` Hz of the loop linearised at
    ``gains`` (closed, or opened at the torque with N_e None), driven by the plant's noise."""
    psd = np.zeros((len(_SIG), f.size))
    first = 0 if gains[0] is not None else 1
    for col, sd in enumerate((ax.sigma_g, ax.sigma_a)):
        if sd > 0:
            psd += 2.0 * ax.h * sd * sd * np.abs(responses(ax, gains, f, first + col)) ** 2
    return psd


def gyro_noise_gain(ax: Axis) -> float:
    """The standard deviation of unit white noise through the gyro's low-pass: sqrt(a / (2 -
    a)) for the first-order one, :func:`designer.sim.plants.filter_noise_gain` of the biquad."""
    if ax.biquad is None:
        return math.sqrt(ax.alpha_g / (2.0 - ax.alpha_g))
    return filter_noise_gain(ax.biquad)


def dither(ax: Axis) -> tuple[float, float, float]:
    """The sensor noise as it reaches each nonlinearity with the loop open at the torque (the
    attitude noise at e, the low-passed gyro noise at r or the observer's rate, and at the
    observer's gamma0 - eta'): the part of the dither that does not go round the loop
    (:func:`_through_noise` adds the loop's slow wander)."""
    if ax.sigma_g <= 0 and ax.sigma_a <= 0:
        return 0.0, 0.0, 0.0
    sy = ax.sigma_g * gyro_noise_gain(ax)
    if not ax.rate_obs:
        return ax.sigma_a, sy, sy
    f = np.linspace(0.5 * WELCH_DF, 0.5 / ax.h, 2000)
    var = np.trapezoid(_noise_response(ax, (None, None, *_observer_gains(ax, 0.0, sy, 1)), f),
                       f, axis=1)
    return ax.sigma_a, float(math.sqrt(var[1])), float(math.sqrt(var[2]))


def _noise_sigmas(ax: Axis, sig: tuple[float, float, float]) -> tuple[float, float, float]:
    """Noise levels at the nonlinearities' inputs consistent with the closed loop they
    linearise, no cycle (damped iteration in log from the dither; an unstable linearisation
    raises them)."""
    sig = tuple(max(x, 1e-9) for x in sig)
    for _ in range(NOISE_ITER):
        new = closed_loop_sigmas(ax, _noise_gains(ax, (0.0, 0.0, 0.0), sig))
        if new is None:
            sig = tuple(4.0 * x for x in sig)
            continue
        new = tuple(max(x, 1e-9) for x in new)
        step = max(abs(math.log(n / o)) for n, o in zip(new, sig, strict=True))
        sig = tuple(math.sqrt(n * o) for n, o in zip(new, sig, strict=True))
        if step < 2e-3:
            break
    return sig  # type: ignore[return-value]


def sensitivity_peak(ax: Axis, gains: tuple[float, ...]) -> tuple[float, float]:
    """(max |S|, Hz) of the sensitivity 1 / (1 - G) of the loop linearised at ``gains``, G the
    torque the law returns per unit applied torque, over the log detector's band (F_MIN to
    0.8 Nyquist)."""
    f = _grid(ax)
    band = (f >= 1.0) & (f <= 0.8 * 0.5 / ax.h)
    f = f[band]
    s = responses(ax, (None, None, *gains[2:]), f)
    z = np.exp(2j * math.pi * f * ax.h)
    gain_f = 1.0
    if ax.tau_f > 0:
        a = ax.h / (ax.h + ax.tau_f)
        gain_f = a * z / (z - (1 - a))
    G = gain_f * ax.J * (-gains[0] * s[0] - gains[1] * s[1] - s[5] - ax.kdd * s[6])
    mag = 1.0 / np.abs(1.0 - G)
    k = int(np.argmax(mag))
    return float(mag[k]), float(f[k])


# ----------------------------------------------------------------------------- prediction

@dataclass(frozen=True)
class Prediction:
    """One axis: ``kind`` "cycle" (self-sustained, through the noise if any), "noise" (no
    cycle survives the noise; the loop's resonance it drives) or "none"; frequency (Hz),
    torque amplitude (N m) and attitude amplitude (deg) of the first two; ``margin`` the
    factor on k1 and k2 that would give a cycle (1 for a cycle, inf: none up to 1000x);
    ``peak`` the noise loop's sensitivity peak (0 without noise)."""

    kind: str
    freq: float = math.nan
    torque: float = math.nan
    attitude: float = math.nan
    margin: float = 1.0
    peak: float = 0.0
    below_floor: bool = False


def _hump(ax: Axis, gains: tuple[float, ...], f0: float) -> tuple[float, float]:
    """(torque N m, attitude deg) amplitudes of the noise-driven response at ``f0`` as the
    log detector measures a peak: the equivalent sinusoid sqrt(2 sum P df) of the PSD over
    the 0.5 Hz bins within two of f0's."""
    k = int(round(f0 / WELCH_DF))
    psd = _noise_response(ax, gains, WELCH_DF * np.arange(max(k - 2, 1), k + 3))
    return (math.sqrt(2.0 * psd[3].sum() * WELCH_DF),
            math.degrees(math.sqrt(2.0 * psd[4].sum() * WELCH_DF)))


def _judge_floor(ax: Axis, p: Prediction) -> Prediction:
    low = p.torque < FLOOR_TORQUE_FRACTION * ax.torque_max and p.attitude < FLOOR_ATTITUDE_DEG
    return replace(p, below_floor=low)


def wander(ax: Axis, gains: tuple[float, ...], f_hi: float) -> np.ndarray | None:
    """Variances at the nonlinearities' inputs (e, r, gamma0 - eta') of the closed loop
    linearised at ``gains``, driven by the noise, below ``f_hi`` Hz (None: that loop is
    unstable)."""
    A, _, _, _ = state_space(ax, gains)
    if np.max(np.abs(np.linalg.eigvals(A))) >= 1.0:
        return None
    f = np.logspace(-2.0, math.log10(max(f_hi, 0.02)), 160)
    return np.trapezoid(_noise_response(ax, gains, f)[:3], f, axis=1)


def _through_noise(ax: Axis, b: Balance, sig0: tuple[float, float, float]
                   ) -> tuple[Balance | None, float]:
    """The cycle ``b`` (found at the sensor noise ``sig0``) with the loop's own slow wander
    added to the dither: sigma^2 = sensor noise^2 + the loop's noise response below half the
    cycle's frequency (a slowly moving offset of the nonlinearity's input, which lowers the
    gain the cycle sees; the response near the cycle's frequency is the cycle's own jitter,
    not dither), the loop linearised at the noise's gains with the cycle; a fixed point.
    Returns (the cycle, 1), or (None, the margin at that dither) where the noise quenches it."""
    sig = sig0
    for _ in range(WANDER_ITER):
        low = wander(ax, _noise_gains(ax, (b.amp_e, b.amp_r, b.amp_0), sig), 0.5 * b.freq)
        if low is None:
            return b, 1.0
        new = tuple(math.sqrt(d * d + v) for d, v in zip(sig0, low, strict=True))
        done = max(abs(math.log(max(n, 1e-300) / max(o, 1e-300)))
                   for n, o in zip(new, sig, strict=True)) < 1e-2
        sig = new
        hb = _Balancer(ax, sig)
        nb = hb._polish(b.amp_0, b.freq)
        if nb is None:
            nb, margin = hb.solve()
            if nb is None:
                return None, margin
        b = nb
        if done:
            break
    return b, 1.0


def predict_axis(ax: Axis) -> Prediction:
    """The harmonic balance of one axis (module docstring): a cycle through the noise's
    dither, else the noise-driven resonance, else none."""
    sig = dither(ax)
    b, margin = _Balancer(ax, sig).solve()
    noisy = sig != (0.0, 0.0, 0.0)
    if b is not None and noisy:
        b, margin = _through_noise(ax, b, sig)
    if b is not None:
        return _judge_floor(ax, Prediction("cycle", b.freq, b.torque, math.degrees(b.attitude)))
    if not noisy:
        return Prediction("none", margin=margin)
    full = _noise_sigmas(ax, sig)
    gains = _noise_gains(ax, (0.0, 0.0, 0.0), full)
    ms, f0 = sensitivity_peak(ax, gains)
    if ms < MS_HUMP:
        return Prediction("none", margin=margin, peak=ms)
    torque, att = _hump(ax, gains, f0)
    return _judge_floor(ax, Prediction("noise", f0, torque, att, margin, ms))


def predict(design: Design, plant: PlantConfig | None = None) -> list[Prediction]:
    """Per axis (roll, pitch, yaw), the :class:`Prediction` of ``design`` on ``plant`` (None:
    the design's motors, the built-in plant's filters, no noise)."""
    return [predict_axis(ax) for ax in axes_of(design, plant)]


def cycle_numbers(design: Design, plant: PlantConfig | None = None
                  ) -> list[tuple[float, float, float] | None]:
    """Per axis (frequency Hz, torque amplitude N m, attitude amplitude deg) of the predicted
    cycle or noise-driven oscillation, None where there is none (or it is below the floor)."""
    return [None if p.kind == "none" or p.below_floor else (p.freq, p.torque, p.attitude)
            for p in predict(design, plant)]


# ----------------------------------------------------------------------------- the row


def _rule(design: Design, plant: PlantConfig | None) -> str:
    cfg = default_plant(design) if plant is None else plant
    ax, noise = axes_of(design, cfg)[0], _per_axis(cfg.gyro_noise)
    words = [f"{1.0 / design.dt:g} Hz", f"motors {ax.tau * 1e3:g} ms" if ax.tau > 0 else
             "no motor lag", "" if ax.euler else f"gyro low-pass {cfg.gyro_cutoff_hz:g} Hz"
             + (" (PX4's 2nd order)" if ax.biquad is not None else "")
             if ax.alpha_g < 1 or ax.biquad is not None else "no gyro low-pass",
             f"attitude {ax.delay} sample(s) late",
             f"angular damping {ax.kdw:g} N m s" if ax.kdw > 0 else "",
             "gyro noise " + "/".join(f"{x:g}" for x in noise) + " rad/s"
             if np.any(noise > 0) or _mean(cfg.att_noise) > 0 else "no noise"]
    return (f"harmonic balance of the discrete law (sig^alpha describing functions, linear "
            f"zone, D term, output low-pass, observer) on one axis of the plant ("
            f"{', '.join(w for w in words if w)}), the noise as a dual-input describing "
            f"function: FAIL on a cycle above {FAIL_TORQUE_FRACTION:.0%} of torque_max or "
            f"{FAIL_ATTITUDE_DEG:g} deg, WARN on a cycle or noise-driven resonance (|S| >= "
            f"{MS_HUMP:g}) above {WARN_TORQUE_FRACTION:.0%} or {WARN_ATTITUDE_DEG:g} deg; not "
            f"reported below {FLOOR_TORQUE_FRACTION:.1%} of torque_max and "
            f"{FLOOR_ATTITUDE_DEG:g} deg")


def _margin_words(m: float) -> str:
    return "at any gain up to 1000x" if not math.isfinite(m) else f"k1, k2 x{m:.3g} for one"


def check_limit_cycle(design: Design, plant: PlantConfig | None = None) -> CheckResult:
    """Limit cycle: the harmonic balance (describing functions) of the discrete law with the
    plant's motor lag, gyro low-pass, delay and noise at the loop rate, per axis: the cycle's
    frequency, torque and attitude amplitudes, the noise-driven resonance where no cycle
    survives the noise, or none with its margin.  FAIL on a cycle above 25 % of `torque_max`
    or 0.5 deg; WARN on a cycle or resonance above 5 % or 0.1 deg; not reported below 0.1 %
    and 0.001 deg (`plant` None: the design's `motor_time_constant`, 40 Hz gyro filter, one
    sample late, no noise; the paper design WARNs: yaw 9 Hz, 7 % of `torque_max`, at 20 ms
    motors)."""
    rule = _rule(design, plant)
    c = design.controller
    if not (all(k > 0 for k in (*c.k1, *c.k2)) and 0 < c.alpha1 < 1 and 0 < c.alpha2 < 1):
        return CheckResult(NAME, Verdict.FAIL, "not run: gains or exponents out of range", rule,
                           "make controller.k1 and k2 > 0 and controller.alpha1, alpha2 lie in "
                           "(0, 1) (the Positivity and Lemma 1 rows)")
    preds = predict(design, plant)
    tmax = design.vehicle.torque_max
    parts, fails, warns = [], [], []
    for i, p in enumerate(preds):
        name = AXES[i]
        if p.kind == "none":
            parts.append(f"{name} none ({_margin_words(p.margin)})")
            continue
        what = "cycle" if p.kind == "cycle" else "noise-driven"
        text = (f"{name} {what} {p.freq:.3g} Hz {p.torque:.2g} N m "
                f"({p.torque / tmax[i]:.1%} of torque_max) {p.attitude:.2g} deg")
        if p.kind == "noise":
            text += f", |S| {p.peak:.2g}, no cycle ({_margin_words(p.margin)})"
        if p.below_floor:
            parts.append(f"{name} none (below the floor: {text})")
            continue
        if p.torque > tmax[i]:
            text += ", beyond torque_max"
        parts.append(text)
        said = (f"{name} {what} {p.freq:.3g} Hz, {p.torque / tmax[i]:.0%} of torque_max, "
                f"{p.attitude:.2g} deg")
        if p.kind == "cycle" and (p.torque > FAIL_TORQUE_FRACTION * tmax[i]
                                  or p.attitude > FAIL_ATTITUDE_DEG):
            fails.append(said)
        elif p.torque > WARN_TORQUE_FRACTION * tmax[i] or p.attitude > WARN_ATTITUDE_DEG:
            warns.append(said)
    value = "; ".join(parts)
    fix = ("the sig^alpha feedback against the motor lag, gyro filter and delay: lower k1/k2 "
           "on that axis, set controller.linear_zone (bounded small-signal gain) or add phase "
           "lead with controller.rate_d (faster motors shrink it); a cycle of the observer "
           "(eq. 5's relay against the motor lag): observer.torque_input = \"motors\"")
    if fails:
        return CheckResult(NAME, Verdict.FAIL, value, rule,
                           "predicted limit cycle " + "; ".join(fails) + ": " + fix)
    if warns:
        return CheckResult(NAME, Verdict.WARN, value, rule,
                           "predicted " + "; ".join(warns) + ": " + fix)
    return CheckResult(NAME, Verdict.PASS, value, rule)
