"""Attitude controllers for the comparison: CTSMBAADC and its rivals, batch interface.

Every controller is built for N flights and exposes ``reset(meas)`` and
``step(meas, ref, h) -> torque (N, 3)`` in N m, clipped to the design's ``torque_max`` (the
same saturation for all).  ``last`` holds extra signals of the latest step (``d_hat`` for
CTSMBAADC).

Per axis, with e = wrap(eta - eta_d), r = eta' - eta_d', f the gyroscopic term of eq. 4 with
the *controller's* inertia J, the model-based laws compute an acceleration a and apply
u = J (a - f + eta_d'').

* ``ctsmbaadc`` -- the paper's law, :class:`designer.reference.Reference` (Table I gains).
* ``bssmc`` -- backstepping sliding mode (paper ref. [10]; Bouabdallah & Siegwart 2005 style):
  z1 = e, z2 = r + c1 e (the linear sliding surface s = z2),
  a = -c1 r - z1 - c2 z2 - k sat(z2 / phi), c1 = c2 = omega.  ``bssmc_sign`` uses sign(z2),
  the textbook discontinuous form.
* ``tc`` -- continuous twisting algorithm (paper ref. [14]; Torres-Gonzalez, Sanchez, Fridman,
  Moreno, "Design of continuous twisting algorithm", Automatica 2017):
  a = -k1 sig^(1/3)(e) - k2 sig^(1/2)(r) + v,  v' = -k3 sign(e) - k4 sign(r),
  k = (25 L^(2/3), 15 L^(1/2), 2.3 L, 1.1 L), L = omega^3; conditional integration of v.
  ``tc`` is the backward-Euler (implicit) step of the whole loop, :func:`tc_implicit`;
  ``tc_explicit`` the forward-Euler one (control at the measured state, v += h v').
* ``anftsmc`` -- adaptive nonsingular fast terminal SMC with tanh (paper ref. [12]):
  s = e + a1 sig^g1(e) + a2 sig^g2(r) with 1 < g2 < 2, g1 > g2 (here g1 = 2, g2 = 1.5,
  a1 = 1, a2 = omega^-1.5), a = -(1 + a1 g1 |e|^(g1-1)) sig^(2-g2)(r) / (a2 g2) - ks s
  - K tanh(s / eps), ks = omega^2, K' = beta |s|, K in [0, D].
* ``px4`` -- PX4's stock cascade (AttitudeControl + RateControl, current defaults): quaternion
  P attitude loop with the reduced/full-attitude yaw weighting, rate limits, rate PID with the
  integrator factor and limit, D on the low-passed angular acceleration; normalized output times
  what a normalised unit makes through PX4's allocator (the torque authority); plus the
  reference's body-rate feed-forward.

Gains of the rivals (not PX4, which keeps its stock defaults) follow one rule, see
:func:`designer.sim.rival_tuning.tune_rivals`, tuned on the plant and scenario they are judged on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from designer.attitude import (
    body_from_euler_rates,
    euler_from_quaternion,
    quat_mul,
    quaternion_from_euler,
    wrap_angle,
)
from designer.backend import NumpyOps
from designer.design import Design
from designer.geometry import torque_authority
from designer.laws.base import SWITCH_BANDWIDTH, Law, disturbance_bound
from designer.laws.frontend import core_param_layout
from designer.reference import Reference, sig
from designer.sim.plants import (
    Measurement,
    gyro_coefficients,
    rate_products,
)

DEG = math.pi / 180.0


@dataclass
class RefSample:
    """eta_d, eta_d', eta_d'' at one sample, each (3,) or (N, 3)."""

    eta_d: np.ndarray
    eta_d_dot: np.ndarray
    eta_d_ddot: np.ndarray


class Controller:
    """Base: model-based torque from an acceleration demand, common saturation."""

    name = "base"

    def __init__(self, design: Design, n: int) -> None:
        self.design, self.n = design, n
        v = design.vehicle
        self.J = np.array(v.inertia)
        self.gyro = gyro_coefficients(self.J)
        self.torque_max = np.array(v.torque_max)
        self.last: dict[str, np.ndarray] = {}

    def f(self, r: np.ndarray) -> np.ndarray:
        return self.gyro * rate_products(r)

    def torque(self, acc: np.ndarray, meas: Measurement, ref: RefSample) -> np.ndarray:
        u = self.J * (acc - self.f(meas.eta_dot) + ref.eta_d_ddot)
        self.last["torque_cmd"] = u
        return np.clip(u, -self.torque_max, self.torque_max)

    def reset(self, meas: Measurement) -> None:  # noqa: B027 - optional hook
        """Initialise internal state from the first measurement."""

    def step(self, meas: Measurement, ref: RefSample, h: float) -> np.ndarray:
        raise NotImplementedError


class CTSMBAADC(Controller):
    """The paper's law as deployed, computed by the independent numpy reference (the oracle
    the generated C is held to): the attitude and body rates and the set-point quaternion in,
    the module's reference filter (``ff_mask`` 0) or the scenario's reference rate and
    acceleration fed forward (``ff_mask`` 7), as ``P_step`` does.  The compiled simulation
    runs the generated C itself (:mod:`designer.sim.cstep`)."""

    name = "ctsmbaadc"
    ff_mask = 0

    def __init__(self, design: Design, n: int) -> None:
        super().__init__(design, n)
        self.ref = Reference(design)
        self.state = None

    def reset(self, meas: Measurement) -> None:
        self.state = None  # initialised by the first step, from its measurement

    def step(self, meas: Measurement, ref: RefSample, h: float) -> np.ndarray:
        q_sp = quaternion_from_euler(np.broadcast_to(ref.eta_d, meas.eta.shape))
        self.state, out = self.ref.step(
            self.state, meas.q, meas.omega, q_sp, h, ff_mask=self.ff_mask,
            rate_ff=ref.eta_d_dot, acc_ff=ref.eta_d_ddot)
        self.last = {"d_hat": out["d_hat"], "torque_cmd": out["torque_cmd"]}
        return out["torque"]


class CTSMBAADCFeedForward(CTSMBAADC):
    """CTSMBAADC with the reference's rate and acceleration fed forward on every axis."""

    name = "ctsmbaadc_ff"
    ff_mask = 7


class BSSMC(Controller):
    """Backstepping sliding mode, linear surface s = r + c1 e (paper ref. [10])."""

    name = "bssmc"

    def __init__(self, design: Design, n: int, omega: np.ndarray, k: np.ndarray,
                 phi: np.ndarray | None) -> None:
        super().__init__(design, n)
        self.c1 = self.c2 = np.asarray(omega, dtype=float)
        self.k = np.asarray(k, dtype=float)
        self.phi = None if phi is None else np.asarray(phi, dtype=float)

    def step(self, meas: Measurement, ref: RefSample, h: float) -> np.ndarray:
        e = wrap_angle(meas.eta - ref.eta_d)
        r = meas.eta_dot - ref.eta_d_dot
        z2 = r + self.c1 * e
        sw = np.sign(z2) if self.phi is None else np.clip(z2 / self.phi, -1.0, 1.0)
        acc = -self.c1 * r - e - self.c2 * z2 - self.k * sw
        return self.torque(acc, meas, ref)


@njit(cache=True, fastmath=False, error_model="numpy")
def _tc_phi_c(y: float, x1: float, h: float, k1: float, k2: float, z1_zero: bool) -> float:
    """Continuous part of Phi: y + h k1 sig^(1/3)(x1 + h y) + h k2 sig^(1/2)(y)."""
    z1 = 0.0 if z1_zero else x1 + h * y
    a1 = abs(z1) ** (1.0 / 3.0)
    a2 = math.sqrt(abs(y))
    return y + h * k1 * (a1 if z1 > 0.0 else -a1) + h * k2 * (a2 if y > 0.0 else -a2)


@njit(cache=True, fastmath=False, error_model="numpy")
def _tc_root(lo: float, hi: float, x1: float, h: float, k1: float, k2: float,
             jump: float, c: float) -> float:
    """The root of the increasing phi_c(y) + jump - c in (lo, hi) (g(lo) < 0 < g(hi)):
    Newton's step where it stays inside the bracket, bisection otherwise."""
    y = 0.5 * (lo + hi)
    for _ in range(200):
        g = _tc_phi_c(y, x1, h, k1, k2, False) + jump - c
        if g == 0.0:
            return y
        if g < 0.0:
            lo = y
        else:
            hi = y
        z1 = x1 + h * y
        dg = 1.0
        if z1 != 0.0:
            dg += h * h * k1 / (3.0 * abs(z1) ** (2.0 / 3.0))
        if y != 0.0:
            dg += h * k2 / (2.0 * math.sqrt(abs(y)))
        yn = y - g / dg
        if not (lo < yn < hi):
            yn = 0.5 * (lo + hi)
        if yn == y or hi - lo <= 4e-16 * max(abs(lo), abs(hi)) + 1e-300:
            return yn
        y = yn
    return y


@njit(cache=True, fastmath=False, error_model="numpy")
def tc_implicit(x1: float, x2: float, v: float, h: float, k1: float, k2: float, k3: float,
                k4: float) -> tuple[float, float, float, float, float, float]:
    """One backward-Euler step of the continuous twisting loop on the nominal double
    integrator x1' = x2, x2' = a (docs/simulation.md, "Implicit TC"):

        y2 = x2 + h a,  y1 = x1 + h y2,  a = -k1 sig^(1/3)(y1) - k2 sig^(1/2)(y2) + w,
        w = v - h k3 s1 - h k4 s2,  s1 in Sign(y1),  s2 in Sign(y2)

    (Sign the set-valued sign, [-1, 1] at 0).  Eliminating w and y1 leaves the scalar
    inclusion Phi(y2) + h^2 (k3 Sign(x1 + h y2) + k4 Sign(y2)) containing x2 + h v with Phi
    strictly increasing, so it has one solution: found interval by interval between the
    breakpoints y2 = 0 and y2 = -x1/h (where the solution may sit, its Sign values then
    the projection of the residual onto [-1, 1]).  Returns (a, w, y1, y2, s1, s2)."""
    c = x2 + h * v
    a3, a4 = h * h * k3, h * h * k4
    b1 = -x1 / h  # y1 = 0
    lo_b, hi_b = (b1, 0.0) if b1 < 0.0 else (0.0, b1)
    # Phi just left / right of each breakpoint (both breakpoints coincide when x1 = 0)
    def_sides = ((lo_b, -1.0), (lo_b, 1.0), (hi_b, -1.0), (hi_b, 1.0))
    lim = np.empty(4)
    for j in range(4):
        yb, side = def_sides[j]
        s1 = side if yb == b1 else (1.0 if yb > b1 else -1.0)
        s2 = side if yb == 0.0 else (1.0 if yb > 0.0 else -1.0)
        lim[j] = _tc_phi_c(yb, x1, h, k1, k2, yb == b1) + a3 * s1 + a4 * s2
    if c < lim[0]:  # left of both: s1 = s2 = -1
        jump = -a3 - a4
        g_b = lim[0] - c
        y2 = _tc_root(lo_b - g_b, lo_b, x1, h, k1, k2, jump, c)
        s1 = s2 = -1.0
    elif c > lim[3]:  # right of both
        jump = a3 + a4
        g_a = lim[3] - c
        y2 = _tc_root(hi_b, hi_b - g_a, x1, h, k1, k2, jump, c)
        s1 = s2 = 1.0
    elif lo_b < hi_b and lim[1] < c < lim[2]:  # between the breakpoints
        s1 = 1.0 if lo_b == b1 else -1.0
        s2 = 1.0 if lo_b == 0.0 else -1.0
        y2 = _tc_root(lo_b, hi_b, x1, h, k1, k2, a3 * s1 + a4 * s2, c)
    else:  # on a breakpoint: the Sign values there absorb the residual
        y2 = lo_b if c <= lim[1] else hi_b
        res = c - _tc_phi_c(y2, x1, h, k1, k2, y2 == b1)
        if y2 == b1 and y2 == 0.0:
            s1 = s2 = min(1.0, max(-1.0, res / (a3 + a4)))
        elif y2 == b1:
            s2 = 1.0 if y2 > 0.0 else -1.0
            s1 = min(1.0, max(-1.0, (res - a4 * s2) / a3))
        else:
            s1 = 1.0 if y2 > b1 else -1.0
            s2 = min(1.0, max(-1.0, (res - a3 * s1) / a4))
    y1 = 0.0 if y2 == b1 else x1 + h * y2
    w = v - h * (k3 * s1 + k4 * s2)
    r1 = abs(y1) ** (1.0 / 3.0)
    r2 = math.sqrt(abs(y2))
    a = (-k1 * (r1 if y1 > 0.0 else -r1 if y1 < 0.0 else 0.0)
         - k2 * (r2 if y2 > 0.0 else -r2 if y2 < 0.0 else 0.0) + w)
    return a, w, y1, y2, s1, s2


# TC's gains (k1..k4) = (c1 L^(2/3), c2 L^(1/2), c3 L, c4 L): the coefficients c, unverified
# against a primary source (docs/simulation.md, "TC gains"; benchmarks/sweep_tc_gains.py)
TC_COEF = (25.0, 15.0, 2.3, 1.1)


class ContinuousTwisting(Controller):
    """Continuous twisting algorithm (paper ref. [14]), one parameter L per axis.

    ``implicit`` (``tc``): the backward-Euler step of :func:`tc_implicit` (the control and
    the sign integrator at the predicted next state); otherwise (``tc_explicit``) forward
    Euler: the control at the measured state, v += -h (k3 sign(e) + k4 sign(r))."""

    name = "tc"

    def __init__(self, design: Design, n: int, omega: np.ndarray, implicit: bool = True,
                 coef: tuple[float, float, float, float] | None = None) -> None:
        super().__init__(design, n)
        c1, c2, c3, c4 = TC_COEF if coef is None else coef
        L = np.asarray(omega, dtype=float) ** 3  # time scale L^(-1/3)
        self.k1, self.k2 = c1 * L ** (2 / 3), c2 * L**0.5
        self.k3, self.k4 = c3 * L, c4 * L
        self.implicit = implicit
        if not implicit:
            self.name = "tc_explicit"
        self.v = np.zeros((n, 3))

    def reset(self, meas: Measurement) -> None:
        self.v = np.zeros((self.n, 3))

    def step(self, meas: Measurement, ref: RefSample, h: float) -> np.ndarray:
        e = wrap_angle(meas.eta - ref.eta_d)
        r = meas.eta_dot - ref.eta_d_dot
        if self.implicit:
            k = [np.broadcast_to(x, e.shape) for x in (self.k1, self.k2, self.k3, self.k4)]
            acc, w = np.empty_like(e), np.empty_like(e)
            for i in range(e.shape[0]):
                for a in range(3):
                    acc[i, a], w[i, a], *_ = tc_implicit(
                        float(e[i, a]), float(r[i, a]), float(self.v[i, a]), h,
                        float(k[0][i, a]), float(k[1][i, a]), float(k[2][i, a]),
                        float(k[3][i, a]))
            dv = w - self.v
        else:
            acc = -self.k1 * sig(e, 1 / 3) - self.k2 * sig(r, 0.5) + self.v
            dv = -h * (self.k3 * np.sign(e) + self.k4 * np.sign(r))
        u = self.torque(acc, meas, ref)
        # conditional integration: do not push the integrator further into saturation
        wind = (self.last["torque_cmd"] - u) * dv > 0.0
        self.v = self.v + np.where(wind, 0.0, dv)
        return u


class ANFTSMC(Controller):
    """Adaptive nonsingular fast terminal sliding mode with tanh (paper ref. [12])."""

    name = "anftsmc"
    g1, g2, a1 = 2.0, 1.5, 1.0

    def __init__(self, design: Design, n: int, omega: np.ndarray, k_max: np.ndarray,
                 eps: np.ndarray, beta: np.ndarray) -> None:
        super().__init__(design, n)
        w = np.asarray(omega, dtype=float)
        self.a2 = w ** (-self.g2)
        self.ks = w * w
        self.k_max, self.eps, self.beta = (np.asarray(x, dtype=float) for x in (k_max, eps, beta))
        self.K = np.zeros((n, 3))

    def reset(self, meas: Measurement) -> None:
        self.K = np.zeros((self.n, 3))

    def step(self, meas: Measurement, ref: RefSample, h: float) -> np.ndarray:
        e = wrap_angle(meas.eta - ref.eta_d)
        r = meas.eta_dot - ref.eta_d_dot
        g1, g2, a1 = self.g1, self.g2, self.a1
        s = e + a1 * sig(e, g1) + self.a2 * sig(r, g2)
        acc = (
            -(1.0 + a1 * g1 * np.abs(e) ** (g1 - 1.0)) * sig(r, 2.0 - g2) / (self.a2 * g2)
            - self.ks * s
            - self.K * np.tanh(s / self.eps)
        )
        u = self.torque(acc, meas, ref)
        self.K = np.clip(self.K + h * self.beta * np.abs(s), 0.0, self.k_max)
        self.last["s"] = s
        return u


# ----------------------------------------------------------------------------- PX4 cascade


@dataclass(frozen=True)
class PX4Params:
    """PX4 multicopter defaults, as in PX4-Autopilot's mc_att_control_params.yaml,
    mc_rate_control_params.yaml and imu_gyro_parameters.yaml (read from the source)."""

    att_p: tuple[float, float, float] = (4.0, 4.0, 2.8)  # MC_ROLL_P, MC_PITCH_P, MC_YAW_P
    yaw_weight: float = 0.4  # MC_YAW_WEIGHT
    rate_max: tuple[float, float, float] = (220.0, 220.0, 200.0)  # MC_*RATE_MAX, deg/s
    rate_p: tuple[float, float, float] = (0.15, 0.15, 0.2)  # MC_*RATE_P
    rate_i: tuple[float, float, float] = (0.2, 0.2, 0.1)  # MC_*RATE_I
    rate_d: tuple[float, float, float] = (0.003, 0.003, 0.0)  # MC_*RATE_D
    rate_k: tuple[float, float, float] = (1.0, 1.0, 1.0)  # MC_*RATE_K
    int_lim: tuple[float, float, float] = (0.3, 0.3, 0.3)  # MC_RR/PR/YR_INT_LIM
    dgyro_cutoff_hz: float = 20.0  # IMU_DGYRO_CUTOFF, D-term low-pass
    yaw_tq_cutoff_hz: float = 2.0  # MC_YAW_TQ_CUTOFF, low-pass on the yaw torque (0: none)


def _dcm_z(q: np.ndarray) -> np.ndarray:
    """Third column of R(q): body z axis in world coordinates."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([2 * (w * y + x * z), 2 * (y * z - w * x), w * w - x * x - y * y + z * z], -1)


def _quat_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Shortest rotation taking unit vector a to b (PX4 Quatf(src, dst))."""
    cr = np.cross(a, b)
    dt = np.sum(a * b, axis=-1, keepdims=True)
    q = np.concatenate([1.0 + dt, cr], axis=-1)
    # antiparallel: rotate pi about an axis orthogonal to a (x or y)
    anti = dt[..., 0] < -1.0 + 1e-6
    if np.any(anti):
        alt = np.where(np.abs(a[..., :1]) < 0.9, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
        ax = np.cross(a, alt)
        q = np.where(anti[..., None], np.concatenate([np.zeros_like(dt), ax], -1), q)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


class PX4Cascade(Controller):
    """PX4's stock attitude P + rate PID; torque in N m via the allocation geometry.

    Addition over stock: the reference's Euler rates eta_d' are added to the rate set-point as
    body rates at the measured attitude, W(eta)^-1 eta_d' (eta: q's ZYX angles), on all axes
    (stock PX4 feeds forward the yaw speed alone, as the world z axis in the body frame times
    it: the yaw column of W(eta)^-1), so that tracking is not handicapped relative to the
    model-based laws, which all use eta_d' and eta_d''.
    """

    name = "px4"

    def __init__(self, design: Design, n: int, params: PX4Params | None = None) -> None:
        super().__init__(design, n)
        p = params or PX4Params()
        self.p = p
        self.yaw_w = min(max(p.yaw_weight, 0.0), 1.0)
        kp = np.array(p.att_p, dtype=float)
        if self.yaw_w > 1e-4:
            kp[2] /= self.yaw_w  # as AttitudeControl::setProportionalGain
        self.kp = kp
        self.rate_max = np.array(p.rate_max) * DEG
        k = np.array(p.rate_k)
        self.P = k * np.array(p.rate_p)
        self.I = k * np.array(p.rate_i)
        self.D = k * np.array(p.rate_d)
        self.int_lim = np.array(p.int_lim)
        self.scale = torque_authority(design.vehicle)  # N m per unit, PX4's allocator
        self.integ = np.zeros((n, 3))
        self.prev_omega: np.ndarray | None = None
        self.acc_f = np.zeros((n, 3))
        self.sat_pos = np.zeros((n, 3), dtype=bool)
        self.sat_neg = np.zeros((n, 3), dtype=bool)
        self.yaw_f = np.zeros(n)  # MC_YAW_TQ_CUTOFF's AlphaFilter state (normalised)

    def reset(self, meas: Measurement) -> None:
        self.integ = np.zeros((self.n, 3))
        self.prev_omega = meas.omega.copy()
        self.acc_f = np.zeros((self.n, 3))
        self.yaw_f = np.zeros(self.n)

    def attitude(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """AttitudeControl::update without the yaw-speed feed-forward: rate set-point."""
        e_z, e_z_d = _dcm_z(q), _dcm_z(qd)
        qb = _quat_between(e_z, e_z_d)
        # AttitudeControl: a tilt error near 180 deg (|x| or |y| of qb near 1) takes qd itself
        flip = (np.abs(qb[..., 1]) > 1.0 - 1e-5) | (np.abs(qb[..., 2]) > 1.0 - 1e-5)
        qd_red = np.where(flip[..., None], qd, quat_mul(qb, q))
        conj = np.array([1.0, -1.0, -1.0, -1.0])
        q_mix = quat_mul(qd_red * conj, qd)
        q_mix = q_mix * np.where(q_mix[..., :1] < 0.0, -1.0, 1.0)
        w0 = np.clip(q_mix[..., 0], -1.0, 1.0)
        w3 = np.clip(q_mix[..., 3], -1.0, 1.0)
        z = np.zeros_like(w0)
        yawq = np.stack([np.cos(self.yaw_w * np.arccos(w0)), z, z,
                         np.sin(self.yaw_w * np.arcsin(w3))], -1)
        qd_f = quat_mul(qd_red, yawq)
        qe = quat_mul(q * conj, qd_f)
        qe = qe * np.where(qe[..., :1] < 0.0, -1.0, 1.0)
        return 2.0 * qe[..., 1:] * self.kp

    def step(self, meas: Measurement, ref: RefSample, h: float) -> np.ndarray:
        if self.prev_omega is None:
            self.reset(meas)
        qd = quaternion_from_euler(np.broadcast_to(ref.eta_d, meas.eta.shape))
        # at q's own ZYX angles (|pitch| <= 90 deg), as the core sees the attitude
        ff = body_from_euler_rates(euler_from_quaternion(meas.q),
                                   np.broadcast_to(ref.eta_d_dot, meas.eta.shape))
        rate_sp = np.clip(self.attitude(meas.q, qd) + ff, -self.rate_max, self.rate_max)
        omega = meas.omega
        # D term on the low-passed angular acceleration (PX4 vehicle_angular_velocity)
        raw_acc = (omega - self.prev_omega) / h
        # AlphaFilter::setCutoffFreq: h / (h + 1 / (2 pi IMU_DGYRO_CUTOFF))
        a = h / (h + 1.0 / (2.0 * math.pi * self.p.dgyro_cutoff_hz))
        self.acc_f = self.acc_f + a * (raw_acc - self.acc_f)
        self.prev_omega = omega.copy()
        err = rate_sp - omega
        out = self.P * err + self.integ - self.D * self.acc_f
        # MulticopterRateControl: the yaw torque through AlphaFilter(1 / (2 pi MC_YAW_TQ_CUTOFF))
        if self.p.yaw_tq_cutoff_hz > 0.0:
            tau = 1.0 / (2.0 * math.pi * self.p.yaw_tq_cutoff_hz)
            self.yaw_f = self.yaw_f + h / (h + tau) * (out[..., 2] - self.yaw_f)
            out = out.copy()
            out[..., 2] = self.yaw_f
        # RateControl::updateIntegral: anti-windup on saturation, i_factor, limit
        err_i = np.where((self.sat_pos & (err > 0)) | (self.sat_neg & (err < 0)), 0.0, err)
        i_factor = np.maximum(0.0, 1.0 - (err_i / (400.0 * DEG)) ** 2)
        self.integ = np.clip(self.integ + i_factor * self.I * err_i * h,
                             -self.int_lim, self.int_lim)
        norm = np.clip(out, -1.0, 1.0)
        u = norm * self.scale
        u_sat = np.clip(u, -self.torque_max, self.torque_max)
        self.sat_pos = out * self.scale >= self.torque_max
        self.sat_neg = out * self.scale <= -self.torque_max
        self.last = {"torque_cmd": out * self.scale, "rate_sp": rate_sp}
        return u_sat


# ----------------------------------------------------------------------------- a law's oracle


class LawOracle(Controller):
    """A law's own numpy ``oracle`` (:class:`designer.laws.base.Law`, a user's law) as a
    controller of the numpy path: it is given the signals the law core's front end computes
    (the measured angles, rates, quaternion and body rates; the reference angles, rate and
    acceleration on every axis, as the simulator feeds every law core; the reference
    quaternion), h = the sample interval clamped to [dt_min, dt_max], and the core's parameter
    blocks of ``vector`` ((size,), or (n, size) per flight); its state is the law's ``init``
    (numpy ops) at the first step."""

    def __init__(self, design: Design, n: int, law: Law, vector: np.ndarray) -> None:
        super().__init__(design, n)
        if law.oracle is None:
            raise ValueError(f"law {law.name}: has no numpy oracle")
        self.name, self.law = law.name, law
        layout = core_param_layout(law)
        v = np.broadcast_to(np.asarray(vector, dtype=float), (n, layout.size))
        self.p = {b: v[:, layout.offset(b):layout.offset(b) + size]
                  for b, size, _ in layout.blocks}
        self.opts = law.options(design)
        self.x: dict[str, np.ndarray] | None = None

    def reset(self, meas: Measurement) -> None:
        self.x = None

    def step(self, meas: Measurement, ref: RefSample, h: float) -> np.ndarray:
        shape = meas.eta.shape
        eta_d = np.broadcast_to(ref.eta_d, shape)
        sig = {"eta": meas.eta, "eta_dot": meas.eta_dot, "q": meas.q, "omega": meas.omega,
               "eta_d": eta_d, "eta_d_dot": np.broadcast_to(ref.eta_d_dot, shape),
               "eta_d_ddot": np.broadcast_to(ref.eta_d_ddot, shape),
               "q_d": quaternion_from_euler(eta_d)}
        if self.x is None:
            cols = {k: [v[:, i] for i in range(v.shape[1])] for k, v in sig.items()}
            x0 = self.law.init(NumpyOps, self.opts, cols)
            self.x = {k: np.stack([np.broadcast_to(c, (self.n,)) for c in v], axis=1)
                      for k, v in x0.items()}
        hh = float(np.clip(h, self.p["dt_min"][0, 0], self.p["dt_max"][0, 0]))
        nxt, out = self.law.oracle(self.p, self.x, sig, hh)  # type: ignore[misc]
        self.x = {k: np.asarray(v, dtype=float) for k, v in nxt.items()}
        self.last = {"torque_cmd": np.asarray(out["torque_cmd"], dtype=float)}
        return np.asarray(out["torque"], dtype=float)


# ----------------------------------------------------------------------------- rival families

NAMES = ("ctsmbaadc", "ctsmbaadc_ff", "bssmc", "bssmc_sign", "tc", "tc_explicit", "anftsmc",
         "px4")
RIVALS = ("bssmc", "bssmc_sign", "tc", "tc_explicit", "anftsmc")  # tuned by the rule


def build_rival(name: str, design: Design, n: int, omega: np.ndarray) -> Controller:
    """A rival of the one-parameter family ``name`` at bandwidth omega ((3,) or (N, 3)), its
    robust terms sized by the rule the symbolic laws state (designer.laws.base:
    DISTURBANCE_FRACTION of torque_max / J, smoothing layers of SWITCH_BANDWIDTH rad/s)."""
    dbar = disturbance_bound(design)  # rad/s^2
    if name == "bssmc":
        return BSSMC(design, n, omega, dbar, dbar / SWITCH_BANDWIDTH)
    if name == "bssmc_sign":
        return BSSMC(design, n, omega, dbar, None)
    if name == "tc":
        return ContinuousTwisting(design, n, omega, implicit=True)
    if name == "tc_explicit":
        return ContinuousTwisting(design, n, omega, implicit=False)
    if name == "anftsmc":
        # tanh layer: small-signal stiffness D/eps = SWITCH_BANDWIDTH^2 on s (an angle);
        # adaptation reaches D in 1 s at |s| = 1 deg
        return ANFTSMC(design, n, omega, dbar, dbar / SWITCH_BANDWIDTH**2, dbar / (1.0 * DEG))
    raise KeyError(name)
