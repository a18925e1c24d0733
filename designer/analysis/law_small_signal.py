"""Small-signal gain of any law against the actuators: its loop's phase margin at noise level.

The paper's row (:mod:`designer.analysis.linear_zone`) reads kp and kd off the paper's formulas.
A law of its own has no such formulas, so this row measures its core's graph
(:func:`designer.laws.frontend.core_graphs`, what the C core prints), per axis:

1. **The law as a linear system at noise level.**  From rest on the set-point (the law's own
   initial state), the step's state and torque are differenced, centrally, in that axis's
   measured attitude with the step ATT_NOISE_REF and its measured rate with GYRO_NOISE_REF
   (the reference noise levels of the paper's row), and in each state with the state's own
   one-step excursion under those inputs (1e-9 where they do not move it): x+ = A x + B w,
   u = C x + D w, w = (eta_i, omega_i).  For a differentiable law these are its Jacobians
   (exactly, for a linear law such as PX4's cascade: tested); where the law has a sign or a
   fractional power the differences are its secant slopes at the noise amplitude, the gain
   the noise sees (sig^a: k a^... at sigma; a sign: 1 / sigma, a describing gain).
2. **The loop**, broken at the torque: L(jw) = -(C_eta(z) e^(-jw h d) + C_omega(z) G(jw) jw)
   M(jw) P(z), z = e^(jw h), with C_w(z) = D_w + C (z I - A)^-1 B_w the law's transfer from
   each measurement, P(z) = h^2 (z + 1) / (2 J (z - 1)^2) the rigid axis behind a zero-order
   hold, M = 1 / (1 + jw tau) the design's motors, G = w_g^2 / (w_g^2 - w^2 + sqrt(2) j w w_g)
   PX4's second-order Butterworth gyro low-pass (LowPassFilter2p at IMU_GYRO_CUTOFF, 40 Hz by
   default; the paper's row takes it first order) and d = 1 sample of attitude delay (the
   Deployed closed loop row's plant).
3. **Phase margin** at every crossover |L| = 1 below the Nyquist frequency (a log grid of
   GRID points from 0.1 rad/s, the paper's row's ``loop_margin``: each crossover interpolated
   in log |L| against log w, the phase unwrapped from the low end), the least; WARN below
   PM_WARN_DEG (as the paper's row; negative: the loop is unstable at noise level, which the
   Deployed closed loop row then shows as a limit cycle), PASS otherwise, and PASS with "no
   crossover" when |L| < 1 at every frequency above the lowest.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from designer.analysis.linear_zone import (
    ATT_NOISE_REF,
    GYRO_CUTOFF_HZ,
    GYRO_NOISE_REF,
    PM_WARN_DEG,
    loop_margin,
)
from designer.analysis.result import CheckResult, Verdict
from designer.design import AXES, Design
from designer.laws.frontend import CoreGraphs

NAME = "Small-signal gain"
GRID = 600  # log-spaced frequencies from W_MIN to the Nyquist frequency
W_MIN = 0.1  # rad/s
STATE_STEP_MIN = 1e-9
ATT_DELAY = 1  # samples: the Deployed closed loop row's plant


def quaternion_sx(eta: ca.SX) -> ca.SX:
    """The attitude quaternion of ZYX Euler angles ``eta`` (casadi), as
    :func:`designer.attitude.quaternion_from_euler`."""
    c = [ca.cos(eta[i] / 2) for i in range(3)]
    s = [ca.sin(eta[i] / 2) for i in range(3)]
    return ca.vertcat(c[0] * c[1] * c[2] + s[0] * s[1] * s[2],
                      s[0] * c[1] * c[2] - c[0] * s[1] * s[2],
                      c[0] * s[1] * c[2] + s[0] * c[1] * s[2],
                      c[0] * c[1] * s[2] - s[0] * s[1] * c[2])


def _step_function(core: CoreGraphs, derived: np.ndarray) -> tuple[ca.Function, np.ndarray]:
    """S(x, eta, omega, h) = (x+, torque) at rest's set-point (no feed-forward), and x at
    rest."""
    x = ca.SX.sym("x", core.state.size)
    eta, om, h = ca.SX.sym("eta", 3), ca.SX.sym("omega", 3), ca.SX.sym("h")
    qsp, z3 = ca.DM([1.0, 0.0, 0.0, 0.0]), ca.DM.zeros(3)
    x_next, y = core.step(x, quaternion_sx(eta), om, qsp, h, z3, z3, z3, ca.DM(derived))
    t = core.outputs.offset("torque")
    S = ca.Function("S", [x, eta, om, h], [x_next, y[t:t + 3]])
    return S, np.array(core.init(qsp, z3, qsp, z3, z3, z3)).ravel()


def secant_model(core: CoreGraphs, design: Design, derived: np.ndarray, axis: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) of the law on ``axis`` at noise level (the module docstring, item 1): B and
    D have two columns, the measured attitude and rate of that axis; C and D give its torque."""
    S, x0 = _step_function(core, derived)
    h = design.dt
    z3 = np.zeros(3)

    def run(x: np.ndarray, eta: np.ndarray, om: np.ndarray) -> tuple[np.ndarray, float]:
        xn, u = S(x, eta, om, h)
        return np.array(xn).ravel(), float(np.array(u).ravel()[axis])

    steps = (ATT_NOISE_REF, GYRO_NOISE_REF)
    cols_x, cols_u = [], []
    moved = np.zeros(x0.size)
    for j, sigma in enumerate(steps):
        dw = np.zeros(3)
        dw[axis] = sigma
        eta_p, om_p = (dw, z3) if j == 0 else (z3, dw)
        eta_m, om_m = (-dw, z3) if j == 0 else (z3, -dw)
        xp, up = run(x0, eta_p, om_p)
        xm, um = run(x0, eta_m, om_m)
        cols_x.append((xp - xm) / (2 * sigma))
        cols_u.append((up - um) / (2 * sigma))
        moved = np.maximum(moved, np.abs(xp - xm) / 2)
    B, D = np.stack(cols_x, axis=1), np.array(cols_u)
    A = np.zeros((x0.size, x0.size))
    C = np.zeros(x0.size)
    if core.state.blocks[0][0] != "unused":  # a stateless law's placeholder: no dynamics
        for j in range(x0.size):
            d = max(float(moved[j]), STATE_STEP_MIN)
            dx = np.zeros(x0.size)
            dx[j] = d
            xp, up = run(x0 + dx, z3, z3)
            xm, um = run(x0 - dx, z3, z3)
            A[:, j] = (xp - xm) / (2 * d)
            C[j] = (up - um) / (2 * d)
    return A, B, C, D


def loop_gain(design: Design, model: tuple[np.ndarray, ...], axis: int, w: np.ndarray
              ) -> np.ndarray:
    """L(jw) of the module docstring's item 2 on ``axis`` at the frequencies ``w`` (rad/s)."""
    A, B, C, D = model
    h = design.dt
    J = design.vehicle.inertia[axis]
    tau = design.vehicle.motor_time_constant
    wg = 2.0 * math.pi * GYRO_CUTOFF_HZ
    out = np.empty(w.size, dtype=complex)
    eye = np.eye(A.shape[0])
    for k, wk in enumerate(w):
        z = np.exp(1j * wk * h)
        if A.size:
            tf = D + C @ np.linalg.solve(z * eye - A, B)
        else:
            tf = D.astype(complex)
        gyro = wg * wg / (wg * wg - wk * wk + math.sqrt(2.0) * 1j * wk * wg)
        law = tf[0] * np.exp(-1j * wk * h * ATT_DELAY) + tf[1] * (1j * wk) * gyro
        plant = h * h * (z + 1) / (2 * J * (z - 1) ** 2)
        out[k] = -law * plant / (1 + 1j * wk * tau)
    return out


def margins(design: Design, model: tuple[np.ndarray, ...], axis: int) -> tuple[float, float]:
    """(crossover rad/s, phase margin deg) of the least margin over every crossover below the
    Nyquist frequency, by the paper's row's :func:`designer.analysis.linear_zone.loop_margin`
    (the phase unwrapped from the low end, so a loop lagging past -360 deg is not read as a
    margin); (nan, 90) when |L| stays below 1."""
    w = np.geomspace(W_MIN, math.pi / design.dt * 0.999, GRID)
    return loop_margin(loop_gain(design, model, axis, w), w)


def check_law_small_signal(core: CoreGraphs, design: Design, derived: np.ndarray
                           ) -> CheckResult:
    """Small-signal gain: per axis the law's loop at noise level (the module docstring), its
    least phase margin over the crossovers; WARN below PM_WARN_DEG."""
    rule = (f"phase margin >= {PM_WARN_DEG:g} deg of the law's loop at noise level "
            f"({GYRO_NOISE_REF:g} rad/s, {ATT_NOISE_REF:g} rad), motors "
            f"{design.vehicle.motor_time_constant * 1e3:g} ms, gyro low-pass "
            f"{GYRO_CUTOFF_HZ:g} Hz, {ATT_DELAY} sample delay, {design.loop.rate_hz:g} Hz")
    parts, low = [], []
    for a in range(3):
        wc, pm = margins(design, secant_model(core, design, derived, a), a)
        if math.isnan(wc):
            parts.append(f"{AXES[a]} no crossover")
            continue
        parts.append(f"{AXES[a]} PM {pm:.0f} deg at {wc / (2 * math.pi):.3g} Hz")
        if pm < PM_WARN_DEG:
            low.append((a, pm))
    value = "; ".join(parts)
    if low:
        worst = min(low, key=lambda t: t[1])
        what = ("unstable at noise level: the noise sees a gain the actuators cannot follow"
                if worst[1] < 0 else "little margin against the actuators")
        return CheckResult(NAME, Verdict.WARN, value, rule,
                           f"{', '.join(AXES[a] for a, _ in low)}: {what}; lower the law's "
                           "gains on that axis, or smooth its switching terms (a boundary "
                           "layer), or faster motors (see the Deployed closed loop row)")
    return CheckResult(NAME, Verdict.PASS, value, rule)
