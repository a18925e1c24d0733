"""The CTSMBAADC law, defined once, continuous and discrete time.

Written against the back-end interface of :mod:`designer.backend`, so the same definition
builds a casadi graph (numerical evaluation and C code generation) and sympy expressions (the
stability analysis).  Equation numbers refer to Mechali et al.; see ``docs/derivation.md`` for
the reading of each equation and the typos corrected.

Per axis i (roll, pitch, yaw), with e = wrap(eta - eta_d), r = eta' - eta_d' (eq. 6):

* model (eqs. 2-4): eta'' = f(eta') + g u + d,  f_i = a_i * (product of the other two rates),
  a = ((Jyy-Jzz)/Jxx, (Jzz-Jxx)/Jyy, (Jxx-Jyy)/Jzz), g_i = 1/J_i, d an acceleration;
* FTDO (eq. 5): gamma0 -> eta', gamma1 -> d, gamma2 -> d', with lam = (rho1 L^(1/3),
  rho2 L^(1/2), rho3 L);
* manifold (eq. 8): s = r' + k1 sig^a1(e) + k2 sig^a2(r), estimated without the unmeasured
  acceleration as s_hat = u_n + (Lambda0 - gamma1);
* control (eqs. 9, 11): u = J (-f - k1 sig^a1(e) - k2 sig^a2(r) - gamma1 + eta_d'' + u_n);
* reaching law (eq. 12): u_n' = -mu u_n - (nu + mu |u_n|) sign(s);
* optional D term (``controller.rate_d``, not in the paper): u gets -J k_d r'_f, r'_f the
  low-passed derivative of r, phase lead against the motor lag like PX4's rate D.

Discrete step at sample interval h (one call per gyro sample):

1. e, r, f from the measurement; Lambda0, Lambda1, Lambda2 from the observer state;
2. s_hat, u, u_sat = clamp(u, -torque_max, torque_max);
3. u_n update, explicit Euler or implicit (Acary-Brogliato: sign(s) replaced by the
   multiplier that makes s_hat(k+1) = 0 when that needs less than the full gain), not moved in
   the direction that deepens saturation, then clamped to +-un_max;
4. the applied torque u_f: u_sat, or its first-order low-pass when ``controller.torque_cutoff``
   asks for one (not in the paper: PX4's MC_YAW_TQ_CUTOFF does the same on yaw), whose state is
   clamped to +-torque_max before it is read, so that the low-pass output, a convex combination
   of two torques within the limit, never exceeds the current limit (a torque_max lowered at
   run time by set_params included);
5. observer explicit-Euler update fed the *applied* torque u_f (or, with
   ``observer.torque_input = "motors"``, u_f through a first-order model of the motors);
6. the sensor-consistency gap z (body axes): z+ = max(1 - h / T, 0) z + clamp(W(eta)^-1
   (wrap(eta - eta_prev) - h eta'), -R h, R h), the attitude's change against the integrated
   gyro over a window of about T = ATT_GAP_WINDOW (the first sample after an initialisation
   contributes nothing); |z_i| > ATT_GAP_BOUND makes P_step re-initialise and step again
   (status EINCONSISTENT, see ``docs/c_api.md``);
7. initialisation (first call, reset, and every call while landed): gamma0 = eta',
   gamma1 = gamma2 = u_n = u_f = u_m = 0, r_f = eta', reference filter at the measured attitude
   at rest, eta_prev = eta, z = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import casadi as ca

from designer.backend import CasadiOps, clamp, wrap
from designer.design import Design
from designer.geometry import torque_authority
from designer.parameters import CTSMBAADC_PARAMS

# Observer exponents fixed by eq. 5 (a second-order Levant differentiator).
OBS_EXP = (Fraction(2, 3), Fraction(1, 2))


@dataclass(frozen=True)
class Layout:
    """Ordered named blocks of a flat vector (state, parameters, inputs, outputs)."""

    blocks: tuple[tuple[str, int, str], ...]  # (name, size, doc)

    @property
    def size(self) -> int:
        return sum(n for _, n, _ in self.blocks)

    def offset(self, name: str) -> int:
        off = 0
        for b, n, _ in self.blocks:
            if b == name:
                return off
            off += n
        raise KeyError(name)

    def split(self, v: Any) -> dict[str, Any]:
        out, off = {}, 0
        for b, n, _ in self.blocks:
            out[b] = [v[off + i] for i in range(n)]
            off += n
        return out


# Core state: observer and reaching law.
CORE_STATE = Layout(
    (
        ("gamma0", 3, "observer estimate of eta' (rad/s)"),
        ("gamma1", 3, "observer estimate of d (rad/s^2)"),
        ("gamma2", 3, "observer estimate of d' (rad/s^3)"),
        ("un", 3, "reaching-law state u_n (rad/s^2)"),
    )
)
# Reference filter state.
FILTER_STATE = Layout(
    (
        ("ref", 3, "filtered attitude reference eta_d (rad)"),
        ("ref_rate", 3, "filtered reference rate eta_d' (rad/s)"),
    )
)
# Output low-pass state (controller.torque_cutoff; the applied torque when it is off), the
# observer's motor model, and the D term's low-pass (controller.rate_d).
OUTPUT_STATE = Layout((("torque_f", 3, "low-passed applied torque (N m)"),
                       ("torque_m", 3, "motor-model torque the observer is fed (N m)"),
                       ("rate_f", 3, "low-passed rate error of the D term (rad/s)")))
# The sensor-consistency check: the previous attitude, the gap z between the attitude's change
# and the integrated gyro, and whether a previous sample is stored.
SENSOR_STATE = Layout((("att_prev", 3, "ZYX Euler angles of the previous sample (rad)"),
                       ("att_gap", 3, "attitude change minus integrated gyro, body axes, "
                                      "leaky sum over ~ATT_GAP_WINDOW (rad)"),
                       ("att_primed", 1, "1 once a previous sample is stored, 0 after init")))
STATE = Layout(CORE_STATE.blocks + FILTER_STATE.blocks + OUTPUT_STATE.blocks
               + SENSOR_STATE.blocks)

# Run-time parameters, as the user sets them (PX4 parameters map onto these): the blocks of
# the one parameter table (designer.parameters), in its order.
PARAMS = Layout(tuple((p.name, p.size, p.doc) for p in CTSMBAADC_PARAMS))
# Quantities derived once from PARAMS, so a step computes no power of a parameter.
DERIVED = Layout(
    (
        ("k1", 3, ""),
        ("k2", 3, ""),
        ("nu", 1, ""),
        ("mu", 1, ""),
        ("lam", 9, "rho1 L^(1/3), rho2 L^(1/2), rho3 L per axis (roll's three first)"),
        ("a", 3, "gyroscopic coefficients of f (eq. 4)"),
        ("J", 3, ""),
        ("Jinv", 3, "g (eq. 4)"),
        ("torque_max", 3, ""),
        ("torque_authority", 3, ""),
        ("gyro_max", 1, ""),
        ("x_bound", 9, "bounds on |gamma0|, |gamma1|, |gamma2| per axis (ESTATE)"),
        ("un_max", 1, ""),
        ("sp_w2", 1, "omega^2"),
        ("sp_2zw", 1, "2 zeta omega"),
        ("dt_min", 1, ""),
        ("dt_max", 1, ""),
        ("att_gap_bound", 1, "ATT_GAP_BOUND: |att_gap_i| beyond it is EINCONSISTENT (rad)"),
        ("torque_authority_inv", 3, "1 / torque_authority: torque_norm by a product (no "
                                    "divide per step)"),
    )
)


def params_vector(design: Design) -> list[float]:
    """PARAMS of a design, in layout order (each block's design value from the parameter
    table; the torque authority from the rotor geometry)."""
    out: list[float] = []
    for p in CTSMBAADC_PARAMS:
        vals = p.value(design) if p.value is not None else torque_authority(design.vehicle)
        out += [float(x) for x in vals]
    return out


# ----------------------------------------------------------------------------- pieces


def derive(B: Any, p: dict[str, list[Any]]) -> dict[str, list[Any]]:
    """DERIVED from PARAMS."""
    J = p["J"]
    L = p["L"]
    rho = p["rho"]
    (w,) = p["sp_omega"]
    (z,) = p["sp_zeta"]
    return {
        "k1": p["k1"],
        "k2": p["k2"],
        "nu": p["nu"],
        "mu": p["mu"],
        "lam": [x for Li in L for x in (rho[0] * Li ** (1.0 / 3.0), rho[1] * B.sqrt(Li),
                                         rho[2] * Li)],
        "a": gyroscopic_coefficients(J),
        "J": J,
        "Jinv": [1 / J[0], 1 / J[1], 1 / J[2]],
        "torque_max": p["torque_max"],
        "torque_authority": p["torque_authority"],
        "gyro_max": p["gyro_max"],
        "x_bound": state_bounds(B, p),
        "un_max": p["un_max"],
        "sp_w2": [w * w],
        "sp_2zw": [2 * z * w],
        "dt_min": p["dt_min"],
        "dt_max": p["dt_max"],
        "att_gap_bound": [B.const(ATT_GAP_BOUND)],
        "torque_authority_inv": [1 / x for x in p["torque_authority"]],
    }


# Bounds on the observer state beyond which it is reset (status ESTATE): a rate estimate
# GAMMA0_BOUND times the largest Euler rate a plausible gyro reading can give; a disturbance
# estimate GAMMA1_BOUND times the acceleration the torque saturation can oppose (no such
# disturbance can be rejected: the estimate is wrong, e.g. learnt from a bad reading); its
# rate, that times the reference filter's bandwidth.
GAMMA0_BOUND = 2.0
GAMMA1_BOUND = 4.0

# The sensor-consistency check (docs/derivation.md, "Sensor consistency"): the gap z between the
# attitude's change and the integrated gyro is a leaky sum with memory ATT_GAP_WINDOW, each
# sample's share clamped to ATT_GAP_RATE h (a single jump of the attitude estimate, e.g. an
# estimator's yaw reset, counts as at most that), and |z_i| > ATT_GAP_BOUND is a gyro (or an
# attitude) that contradicts the other: a gyro error above ATT_GAP_BOUND / ATT_GAP_WINDOW
# (0.6 rad/s) sustained for a fraction of the window.  Flight logs of PX4 (SIH and real) stay
# below 0.025 rad.
ATT_GAP_WINDOW = 0.25  # s
ATT_GAP_RATE = 2.0  # rad/s
ATT_GAP_BOUND = 0.15  # rad


def state_bounds(B: Any, p: dict[str, list[Any]]) -> list[Any]:
    """|gamma0|, |gamma1|, |gamma2| bounds per axis (DERIVED x_bound), from PARAMS."""
    (gmax,) = p["gyro_max"]
    (w,) = p["sp_omega"]
    g0 = [GAMMA0_BOUND * gmax / COS_PITCH_MIN] * 3
    g1 = [GAMMA1_BOUND * p["torque_max"][i] / p["J"][i] for i in range(3)]
    return g0 + g1 + [g * w for g in g1]


def gyroscopic_coefficients(J: list[Any]) -> list[Any]:
    """a of eq. 4, ((Jyy - Jzz) / Jxx, (Jzz - Jxx) / Jyy, (Jxx - Jyy) / Jzz)."""
    return [(J[1] - J[2]) / J[0], (J[2] - J[0]) / J[1], (J[0] - J[1]) / J[2]]


def gyroscopic(a: list[Any], rates: list[Any]) -> list[Any]:
    """f of eq. 4: f_i = a_i * (product of the two other Euler rates)."""
    return [a[0] * rates[1] * rates[2], a[1] * rates[0] * rates[2], a[2] * rates[0] * rates[1]]


def observer_innovations(B: Any, g0: Any, y: Any, lam: list[Any]) -> tuple[Any, Any, Any]:
    """gamma1 - Lambda0, gamma2 - Lambda1 and sign(gamma2 - Lambda1) of eq. 5, one axis.

    Eq. 5 differences nearly equal numbers (gamma1 - Lambda0 with Lambda0 = gamma1 - ...);
    algebraically gamma1 - Lambda0 = lam0 sig^(2/3)(gamma0 - eta') and gamma2 - Lambda1 =
    lam1 sig^(1/2)(gamma1 - Lambda0), whose sign is that of gamma0 - eta'.  Computing them so
    keeps every bit in float32 (the signs would otherwise be lost to cancellation).
    """
    e0 = g0 - y
    c0 = lam[0] * B.sig(e0, OBS_EXP[0])
    c1 = lam[1] * B.sig(c0, OBS_EXP[1])
    return c0, c1, B.sign(e0)


def observer_terms(B: Any, g0: Any, g1: Any, g2: Any, y: Any, lam: list[Any]) -> tuple:
    """Lambda0, Lambda1 and gamma2' of eq. 5 for one axis; y is the measured eta'."""
    c0, c1, sgn = observer_innovations(B, g0, y, lam)
    return g1 - c0, g2 - c1, -lam[2] * sgn


def alpha_filter(y: Any, u: Any, h: Any, tau: float) -> Any:
    """One sample of a first-order low-pass of time constant tau > 0 (PX4's AlphaFilter):
    y + h / (h + tau) (u - y)."""
    return y + h / (h + tau) * (u - y)


def rate_derivative(r: Any, r_f: Any, h: Any, tau_d: float) -> Any:
    """r'_f of the D term: the derivative of alpha_filter(r_f, r, h, tau_d), (r - r_f) / (h +
    tau_d) (a first-order low-passed derivative, PX4's D term with IMU_DGYRO_CUTOFF)."""
    return (r - r_f) / (h + tau_d)


def sig_zone(B: Any, x: Any, a: Any, eps: float = 0.0) -> Any:
    """sig^a(x) with a linear zone |x| < eps: eps^(a-1) x there, |x|^a sign(x) outside
    (continuous, slope bounded by eps^(a-1) instead of unbounded at 0); eps = 0 is sig^a.

    Written sign(x) max(|x|, eps)^a min(|x| / eps, 1): no branch, no power of a quantity that
    can be 0 (the base is >= eps > 0)."""
    if not eps > 0.0:
        return B.sig(x, a)
    ax = B.fabs(x)
    return B.sign(x) * B.fmax(ax, eps) ** a * B.fmin(ax * (1.0 / eps), 1.0)


def manifold(B: Any, e_ddot: Any, e: Any, r: Any, k1: Any, k2: Any, a1: Any, a2: Any,
             zone: tuple[float, float] = (0.0, 0.0)) -> Any:
    """s of eq. 8 (with the acceleration error e'' = eta'' - eta_d''); ``zone`` the linear
    zones (eps_e, eps_r) of the noise-robust variant."""
    return e_ddot + k1 * sig_zone(B, e, a1, zone[0]) + k2 * sig_zone(B, r, a2, zone[1])


def control_acceleration(
    B: Any,
    f: Any,
    e: Any,
    r: Any,
    k1: Any,
    k2: Any,
    a1: Any,
    a2: Any,
    d_hat: Any,
    acc_d: Any,
    un: Any,
    zone: tuple[float, float] = (0.0, 0.0),
) -> Any:
    """g u of eqs. 9 and 11 (eta_d'' where the paper prints eta_d'); ``zone`` as manifold."""
    return (-f - k1 * sig_zone(B, e, a1, zone[0]) - k2 * sig_zone(B, r, a2, zone[1]) - d_hat
            + acc_d + un)


def reaching_rate(B: Any, un: Any, s: Any, nu: Any, mu: Any) -> Any:
    """u_n' of eq. 12."""
    return -mu * un - (nu + mu * B.fabs(un)) * B.sign(s)


def reaching_update(B: Any, un: Any, c: Any, h: Any, nu: Any, mu: Any, implicit: bool) -> Any:
    """One step of eq. 12 with s = u_n + c.

    explicit: u_n + h u_n'(u_n, s).
    implicit: (1 + h mu) u_n+ = u_n - h K sigma, K = nu + mu |u_n|, sigma in Sgn(u_n+ + c);
    its solution is sigma = clamp((u_n + (1 + h mu) c) / (h K), -1, 1), so that
    h K sigma = clamp(u_n + (1 + h mu) c, -h K, h K) (h K > 0: nu > 0), computed so: no divide.
    """
    if not implicit:
        return un + h * reaching_rate(B, un, un + c, nu, mu)
    gain = h * (nu + mu * B.fabs(un))
    return (un - clamp(B, un + (1 + h * mu) * c, -gain, gain)) / (1 + h * mu)


def quat_to_euler_trig(B: Any, q: list[Any], shared_reciprocal: bool = True
                       ) -> tuple[list[Any], tuple[Any, Any, Any, Any]]:
    """ZYX Euler angles (roll, pitch, yaw) of a unit quaternion w, x, y, z (FRD -> NED), and
    (sin roll, cos roll, sin pitch, cos pitch) from the same products, without trigonometry:
    2(wx + yz) = cos(pitch) sin(roll), 1 - 2(x^2 + y^2) = cos(pitch) cos(roll).  Without
    ``shared_reciprocal`` sin and cos of roll are divisions by cos(pitch) (the rivals' front
    end: their float cores' bound against the double oracles, tests/test_sim_cstep.py, was
    measured so; tc_explicit's switching integrator doubles it with the product by a rounded
    reciprocal)."""
    w, x, y, z = q
    a = 2 * (w * x + y * z)
    b = 1 - 2 * (x * x + y * y)
    sp = clamp(B, 2 * (w * y - z * x), -1.0, 1.0)
    eta = [B.atan2(a, b), B.asin(sp), B.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))]
    cp = B.sqrt(a * a + b * b)
    # min(., 1 / TINY) changes no value (1 / max(cp, TINY) <= 1 / TINY); it keeps the one
    # reciprocal a node of its own, which casadi would fold into two divides (a * (1 / x) is
    # a / x), and euler_rates_trig reuses it: one divide for the three
    if not shared_reciprocal:
        den = B.fmax(cp, TINY)
        return eta, (a / den, b / den, sp, cp)
    inv = B.fmin(1 / B.fmax(cp, TINY), 1 / TINY)
    return eta, (a * inv, b * inv, sp, cp)


def quat_to_euler(B: Any, q: list[Any]) -> list[Any]:
    """ZYX Euler angles (roll, pitch, yaw) of a unit quaternion w, x, y, z (FRD -> NED)."""
    return quat_to_euler_trig(B, q)[0]


COS_PITCH_MIN = 0.05  # |pitch| < ~87 deg: W(eta) is singular at +-90 deg
TINY = 1e-12


def euler_rates_trig(B: Any, trig: tuple[Any, Any, Any, Any], omega: list[Any],
                     shared_reciprocal: bool = True) -> list[Any]:
    """eta' = W(eta) omega for ZYX angles given (sin, cos) of roll and pitch;
    cos(pitch) kept >= COS_PITCH_MIN (without ``shared_reciprocal``: by a division)."""
    sr, cr, sp, cp = trig
    p, q, r = omega
    if shared_reciprocal:
        t = (sr * q + cr * r) * _inv_cos_pitch(B, cp)
    else:
        t = (sr * q + cr * r) / B.fmax(cp, COS_PITCH_MIN)
    return [p + t * sp, cr * q - sr * r, t]


def _inv_cos_pitch(B: Any, cp: Any) -> Any:
    """1 / max(cp, COS_PITCH_MIN) for cp >= 0, written min(1 / max(cp, TINY), 1 /
    COS_PITCH_MIN): the same value (1/x decreases; in float too, rounding is monotone and
    1 / float(0.05) rounds to 20), and the same reciprocal as quat_to_euler_trig's, so that
    one divide serves sin, cos of roll and this (GCC shares divides by one value under
    -freciprocal-math, as PX4 builds)."""
    return B.fmin(1 / B.fmax(cp, TINY), 1.0 / COS_PITCH_MIN)


def euler_rates(B: Any, eta: list[Any], omega: list[Any]) -> list[Any]:
    """eta' = W(eta) omega for ZYX angles; cos(pitch) kept >= COS_PITCH_MIN."""
    trig = (B.sin(eta[0]), B.cos(eta[0]), B.sin(eta[1]), B.cos(eta[1]))
    return euler_rates_trig(B, trig, omega)


# ----------------------------------------------------------------------------- steps


def core_step(
    B: Any,
    x: dict[str, list[Any]],
    eta: list[Any],
    eta_dot: list[Any],
    eta_d: list[Any],
    eta_d_dot: list[Any],
    acc_d: list[Any],
    h: Any,
    p: dict[str, list[Any]],
    alpha: tuple[Any, Any],
    implicit: bool,
    applied: tuple[list[Any], Any] | None = None,
    zone: tuple[float, float] = (0.0, 0.0),
    tau_f: tuple[float, float, float] = (0.0, 0.0, 0.0),
    tau_m: float = 0.0,
    rate_obs: tuple[bool, bool, bool] = (False, False, False),
    rate_d: tuple[tuple[float, float], ...] = ((0.0, 0.0),) * 3,
    trig: tuple[Any, Any, Any, Any] | None = None,
) -> tuple[dict[str, list[Any]], dict[str, list[Any]]]:
    """One sample of observer + HCNTSMC + reaching law + output low-pass (+ the sensor gap when
    ``x`` has SENSOR_STATE).  Returns (next core, output-filter and sensor state, outputs).

    ``applied`` = (torque, use): when ``use`` is 1 the observer is fed ``torque`` (what the
    actuators achieved, clamped to the saturation) instead of the applied command.
    ``tau_f`` the output low-pass time constants 1/(2 pi f_c) per axis (0: none): the applied
    torque is u_f+ = u_f + a (u_sat - u_f), a = h / (h + tau_f), PX4's AlphaFilter; the
    observer is fed u_f, the torque that is applied.  ``tau_m`` > 0 (observer.torque_input
    "motors"): the observer is fed that torque through a first-order model of the motors,
    u_m+ = u_m + h / (h + tau_m) (u_in - u_m), so their lag is not learnt as a disturbance.
    ``rate_obs[i]`` (controller.rate_source "observer"): the rate error of the law is
    gamma0 - eta_d' instead of eta' - eta_d' (the observer's estimate of eta', this sample's
    prediction; the observer itself, f and the rest still use the measured eta').
    ``rate_d[i]`` = (k_d, tau_d) (controller.rate_d, 1/(2 pi rate_d_cutoff)): the law's
    acceleration gets -k_d r'_f, r'_f = (r - r_f) / (h + tau_d) the derivative of the rate error
    through the first-order low-pass r_f+ = r_f + h / (h + tau_d) (r - r_f) (k_d = 0: none,
    r_f follows r).
    The low-pass reads its state clamped to +-torque_max: its output is then within the
    current limit even right after set_params lowered it.
    ``trig`` (sin, cos of roll, sin, cos of pitch) for the sensor gap's W(eta)^-1 (None: from
    eta); see :func:`sensor_gap`.
    """
    a1, a2 = alpha
    (nu,) = p["nu"]
    (mu,) = p["mu"]
    (un_max,) = p["un_max"]
    f = gyroscopic(p["a"], eta_dot)
    nxt: dict[str, list[Any]] = {k: [] for k, _, _ in CORE_STATE.blocks + OUTPUT_STATE.blocks}
    out: dict[str, list[Any]] = {k: [] for k in ("torque", "torque_cmd", "s_hat", "d_hat", "e")}
    for i in range(3):
        g0, g1, g2, un = x["gamma0"][i], x["gamma1"][i], x["gamma2"][i], x["un"][i]
        e = wrap(B, eta[i] - eta_d[i])
        r = (g0 if rate_obs[i] else eta_dot[i]) - eta_d_dot[i]
        lam = p["lam"][3 * i:3 * i + 3]
        c0, c1, sgn = observer_innovations(B, g0, eta_dot[i], lam)
        lam0, lam1, lam2 = g1 - c0, g2 - c1, -lam[2] * sgn  # eq. 5
        c = -c0  # Lambda0 - gamma1
        acc = control_acceleration(B, f[i], e, r, p["k1"][i], p["k2"][i], a1, a2, g1, acc_d[i], un,
                                   zone)
        kdd, tau_d = rate_d[i]
        if kdd > 0.0:
            r_f = x["rate_f"][i]
            if "att_primed" in x:  # first sample after an init: r_f (about the filter's rate)
                # moves with the fed-forward rate that replaces that rate, so no D kick
                r_f = r_f - (1 - x["att_primed"][0]) * (eta_d_dot[i] - x["ref_rate"][i])
            acc = acc - kdd * rate_derivative(r, r_f, h, tau_d)
            nxt["rate_f"].append(alpha_filter(r_f, r, h, tau_d))
        else:
            nxt["rate_f"].append(r)
        u = p["J"][i] * acc
        tmax = p["torque_max"][i]
        u_sat = clamp(B, u, -tmax, tmax)
        step = reaching_update(B, un, c, h, nu, mu, implicit) - un
        deepens = B.gt((u - u_sat) * step, 0.0)
        un_next = clamp(B, un + (1 - deepens) * step, -un_max, un_max)
        u_app = (alpha_filter(clamp(B, x["torque_f"][i], -tmax, tmax), u_sat, h, tau_f[i])
                 if tau_f[i] > 0.0 else u_sat)
        u_obs = u_app
        if applied is not None:
            tau, use = applied
            u_obs = use * clamp(B, tau[i], -tmax, tmax) + (1 - use) * u_app
        if tau_m > 0.0:
            u_obs = alpha_filter(x["torque_m"][i], u_obs, h, tau_m)
        nxt["gamma0"].append(g0 + h * (lam0 + f[i] + p["Jinv"][i] * u_obs))
        nxt["gamma1"].append(g1 + h * lam1)
        nxt["gamma2"].append(g2 + h * lam2)
        nxt["un"].append(un_next)
        nxt["torque_f"].append(u_app)
        nxt["torque_m"].append(u_obs)
        out["torque"].append(u_app)
        out["torque_cmd"].append(u)
        out["s_hat"].append(un + c)
        out["d_hat"].append(g1)
        out["e"].append(e)
    if "att_gap" in x:
        if trig is None:
            trig = (B.sin(eta[0]), B.cos(eta[0]), B.sin(eta[1]), B.cos(eta[1]))
        nxt.update(sensor_gap(B, x, eta, eta_dot, h, trig))
    return nxt, out


def sensor_gap(B: Any, x: dict[str, list[Any]], eta: list[Any], eta_dot: list[Any], h: Any,
               trig: tuple[Any, Any, Any, Any]) -> dict[str, list[Any]]:
    """Next SENSOR_STATE: z+ = max(1 - h / ATT_GAP_WINDOW, 0) z + primed clamp(b, -R h, R h),
    b = W(eta)^-1 (wrap(eta - eta_prev) - h eta') the body-axes rotation of the attitude's change
    less the gyro's (W^-1 bounded where W is singular: p = phi' - sin(theta) psi', q = cos(phi)
    theta' + sin(phi) cos(theta) psi', r = -sin(phi) theta' + cos(phi) cos(theta) psi'),
    R = ATT_GAP_RATE; eta_prev+ = eta, primed+ = 1.  No negative power (1 / T a constant)."""
    sr, cr, sp, cp = trig
    (primed,) = x["att_primed"]
    prev = x["att_prev"]
    d = [wrap(B, eta[0] - prev[0]) - h * eta_dot[0], eta[1] - prev[1] - h * eta_dot[1],
         wrap(B, eta[2] - prev[2]) - h * eta_dot[2]]
    body = [d[0] - sp * d[2], cr * d[1] + sr * cp * d[2], cr * cp * d[2] - sr * d[1]]
    cap = h * ATT_GAP_RATE
    keep = B.fmax(1.0 - h * (1.0 / ATT_GAP_WINDOW), 0.0)
    gap = [keep * z + primed * clamp(B, b, -cap, cap)
           for z, b in zip(x["att_gap"], body, strict=True)]
    return {"att_prev": list(eta), "att_gap": gap, "att_primed": [B.const(1.0)]}


def filter_step(
    B: Any, x: dict[str, list[Any]], target: list[Any], h: Any, p: dict[str, list[Any]]
) -> tuple[dict[str, list[Any]], tuple[list[Any], list[Any], list[Any]]]:
    """Second-order reference filter eta_d'' = w^2 wrap(target - eta_d) - 2 z w eta_d'.

    Returns the next filter state and (eta_d, eta_d', eta_d'') for this sample; semi-implicit
    Euler update.
    """
    (w2,) = p["sp_w2"]
    (zw,) = p["sp_2zw"]
    ref, rate, acc = [], [], []
    nxt: dict[str, list[Any]] = {"ref": [], "ref_rate": []}
    for i in range(3):
        r0, v0 = x["ref"][i], x["ref_rate"][i]
        a = w2 * wrap(B, target[i] - r0) - zw * v0
        v1 = v0 + h * a
        nxt["ref_rate"].append(v1)
        nxt["ref"].append(wrap(B, r0 + h * v1))
        ref.append(r0)
        rate.append(v0)
        acc.append(a)
    return nxt, (ref, rate, acc)


def feed_forward(
    nxt: dict[str, list[Any]],
    sample: tuple[list[Any], list[Any], list[Any]],
    target: list[Any],
    mask: list[Any],
    rate_ff: list[Any],
    acc_ff: list[Any],
) -> tuple[dict[str, list[Any]], tuple[list[Any], list[Any], list[Any]]]:
    """Axes with ``mask`` 1 take the set-point itself as eta_d and the given rate and
    acceleration (a trajectory's feed-forward, PX4's yaw_sp_move_rate) instead of the filter's;
    the filter state follows them (bumpless return to the filter).  ``mask`` is 0 or 1, every
    value finite: the blend m a + (1 - m) b is then exactly a or b."""
    ref, rate, acc = sample

    def pick(m: Any, a: Any, b: Any) -> Any:
        return m * a + (1 - m) * b

    out = (
        [pick(m, t, r) for m, t, r in zip(mask, target, ref, strict=True)],
        [pick(m, v, r) for m, v, r in zip(mask, rate_ff, rate, strict=True)],
        [pick(m, a, r) for m, a, r in zip(mask, acc_ff, acc, strict=True)],
    )
    nxt = {
        "ref": [pick(m, t, r) for m, t, r in zip(mask, target, nxt["ref"], strict=True)],
        "ref_rate": [pick(m, v, r) for m, v, r in zip(mask, rate_ff, nxt["ref_rate"],
                                                      strict=True)],
    }
    return nxt, out


def init_state(B: Any, eta: list[Any], eta_dot: list[Any]) -> dict[str, list[Any]]:
    """State at start, reset and while landed."""
    zero = [0.0 * e for e in eta]
    return {
        "gamma0": list(eta_dot),
        "gamma1": list(zero),
        "gamma2": list(zero),
        "un": list(zero),
        "ref": list(eta),
        "ref_rate": list(zero),
        "torque_f": list(zero),
        "torque_m": list(zero),
        "rate_f": list(eta_dot),  # the rate error at rest reference: the D term starts at 0
        "att_prev": list(eta),
        "att_gap": list(zero),
        "att_primed": [zero[0]],
    }


# ----------------------------------------------------------------------------- casadi graphs

OUTPUTS = Layout(
    (
        ("torque", 3, "applied body torque (saturated, then low-passed), N m"),
        ("torque_norm", 3, "applied torque / torque_authority (PX4 normalised torque)"),
        ("torque_cmd", 3, "unsaturated torque demand, N m"),
        ("s_hat", 3, "sliding variable estimate (rad/s^2)"),
        ("d_hat", 3, "disturbance estimate gamma1 (rad/s^2)"),
        ("e", 3, "attitude error wrap(eta - eta_d) (rad)"),
        ("eta", 3, "measured ZYX Euler angles (rad)"),
        ("eta_d", 3, "filtered reference (rad)"),
    )
)


STEP_INPUTS = ["x", "q", "omega", "q_sp", "dt", "ff_mask", "rate_ff", "acc_ff",
               "torque_applied", "use_applied", "derived"]


# the OUTPUTS blocks that are torques: zero while landed (P_step)
TORQUE_OUTPUTS = ("torque", "torque_norm", "torque_cmd")

@dataclass(frozen=True)
class Graphs:
    """casadi Functions of a design: the single numerical definition used by codegen."""

    derive: ca.Function  # (params) -> (derived)
    core: ca.Function  # (x_core, eta, eta_dot, eta_d, eta_d_dot, eta_d_ddot, h, derived)
    init: ca.Function  # (q, omega) -> (x)
    # (x, q, omega, q_sp, dt, ff_mask, rate_ff, acc_ff, torque_applied, use_applied, derived)
    # -> (x_next, outputs)
    step: ca.Function


def _vec(v: list[Any]) -> Any:
    return ca.vertcat(*v)


def _flat(layout: Layout, d: dict[str, list[Any]]) -> Any:
    return ca.vertcat(*[x for name, _, _ in layout.blocks for x in d[name]])


def output_time_constants(design: Design) -> tuple[float, float, float]:
    """tau_f = 1/(2 pi f_c) per axis of ``controller.torque_cutoff`` (0: no low-pass)."""
    return tuple(1.0 / (2.0 * math.pi * f) if f > 0.0 else 0.0
                 for f in design.controller.torque_cutoff)  # type: ignore[return-value]


def observer_motor_lag(design: Design) -> float:
    """The motor time constant the observer's torque input goes through (0: none)."""
    return (design.vehicle.motor_time_constant if design.observer.torque_input == "motors"
            else 0.0)


def observer_lambdas(design: Design, axis: int) -> tuple[float, float, float]:
    """Eq. 5's gains of one axis, (rho1 L^(1/3), rho2 L^(1/2), rho3 L) with that axis's L, as
    numbers (the graphs derive the same from PARAMS: DERIVED lam)."""
    rho, L = design.observer.rho, design.observer.L_axes[axis]
    return (rho[0] * L ** (1.0 / 3.0), rho[1] * math.sqrt(L), rho[2] * L)


def rate_d_terms(design: Design) -> tuple[tuple[float, float], ...]:
    """Per axis (k_d, tau_d) of the D term: controller.rate_d and 1/(2 pi rate_d_cutoff)."""
    c = design.controller
    tau_d = 1.0 / (2.0 * math.pi * c.rate_d_cutoff)
    return tuple((float(k), tau_d) for k in c.rate_d)


def rate_from_observer(design: Design) -> tuple[bool, bool, bool]:
    """Per axis, whether the law's rate is the observer's gamma0 (controller.rate_source)."""
    return tuple(r == "observer" for r in design.controller.rate_source)  # type: ignore[return-value]


def build_graphs(design: Design) -> Graphs:
    """casadi graphs of the discrete law for a design (exponents fixed, gains run-time)."""
    B = CasadiOps
    alpha = (design.controller.alpha1, design.controller.alpha2)
    implicit = design.controller.reaching_update == "implicit"
    zone = tuple(float(x) for x in design.controller.linear_zone)
    tau_f = output_time_constants(design)
    tau_m = observer_motor_lag(design)
    rate_obs = rate_from_observer(design)
    rate_d = rate_d_terms(design)

    pv = ca.SX.sym("params", PARAMS.size)
    der = derive(B, PARAMS.split(pv))
    f_derive = ca.Function("derive", [pv], [_flat(DERIVED, der)], ["params"], ["derived"])

    dv = ca.SX.sym("derived", DERIVED.size)
    p = DERIVED.split(dv)

    core_x = Layout(CORE_STATE.blocks + OUTPUT_STATE.blocks)
    xc = ca.SX.sym("x", core_x.size)
    eta, eta_dot, eta_d, eta_d_dot, acc_d = (
        ca.SX.sym(n, 3) for n in ("eta", "eta_dot", "eta_d", "eta_d_dot", "eta_d_ddot")
    )
    h = ca.SX.sym("h")
    sl = lambda v: [v[i] for i in range(3)]  # noqa: E731
    nxt, out = core_step(
        B,
        core_x.split(xc),
        sl(eta),
        sl(eta_dot),
        sl(eta_d),
        sl(eta_d_dot),
        sl(acc_d),
        h,
        p,
        alpha,
        implicit,
        zone=zone,
        tau_f=tau_f,
        tau_m=tau_m,
        rate_obs=rate_obs,
        rate_d=rate_d,
    )
    f_core = ca.Function(
        "core",
        [xc, eta, eta_dot, eta_d, eta_d_dot, acc_d, h, dv],
        [
            _flat(core_x, nxt),
            _vec(out["torque"]),
            _vec(out["torque_cmd"]),
            _vec(out["s_hat"]),
            _vec(out["d_hat"]),
            _vec(out["e"]),
        ],
        ["x", "eta", "eta_dot", "eta_d", "eta_d_dot", "eta_d_ddot", "h", "derived"],
        ["x_next", "torque", "torque_cmd", "s_hat", "d_hat", "e"],
    )

    q = ca.SX.sym("q", 4)
    om = ca.SX.sym("omega", 3)
    e0, trig0 = quat_to_euler_trig(B, [q[i] for i in range(4)])
    r0 = euler_rates_trig(B, trig0, sl(om))
    f_init = ca.Function(
        "init", [q, om], [_flat(STATE, init_state(B, e0, r0))], ["q", "omega"], ["x"]
    )

    x = ca.SX.sym("x", STATE.size)
    qsp = ca.SX.sym("q_sp", 4)
    dt = ca.SX.sym("dt")
    ffm, rff, aff, tap = (ca.SX.sym(n, 3) for n in ("ff_mask", "rate_ff", "acc_ff",
                                                    "torque_applied"))
    use_app = ca.SX.sym("use_applied")
    xs = STATE.split(x)
    hh = clamp(B, dt, p["dt_min"][0], p["dt_max"][0])
    e_m, trig = quat_to_euler_trig(B, [q[i] for i in range(4)])
    r_m = euler_rates_trig(B, trig, sl(om))
    target = quat_to_euler(B, [qsp[i] for i in range(4)])
    fnxt, sample = filter_step(B, xs, target, hh, p)
    fnxt, (ref, rate, acc) = feed_forward(fnxt, sample, target, sl(ffm), sl(rff), sl(aff))
    cnxt, cout = core_step(B, xs, e_m, r_m, ref, rate, acc, hh, p, alpha, implicit,
                           applied=(sl(tap), use_app), zone=zone, tau_f=tau_f, tau_m=tau_m,
                           rate_obs=rate_obs, rate_d=rate_d, trig=trig)
    outs = dict(cout)
    outs["torque_norm"] = [cout["torque"][i] * p["torque_authority_inv"][i] for i in range(3)]
    outs["eta"] = e_m
    outs["eta_d"] = ref
    f_step = ca.Function(
        "step",
        [x, q, om, qsp, dt, ffm, rff, aff, tap, use_app, dv],
        ca.cse([_flat(STATE, {**cnxt, **fnxt}), _flat(OUTPUTS, outs)]),
        STEP_INPUTS,
        ["x_next", "outputs"],
    )
    return Graphs(f_derive, f_core, f_init, f_step)
