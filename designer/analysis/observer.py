"""FTDO gains (eq. 5): comparison with published families, and numerical convergence.

Eq. 5 is Levant's recursive second-order differentiator applied to the measured rate eta'
with the known part f + g u fed forward, so gamma1 -> d and gamma2 -> d' whenever
|d''| <= L.  The check compares (rho1, rho2, rho3) with a published convergent set and runs the
observer, discretised exactly as in the controller (explicit Euler at the loop rate), against
worst-case disturbances with |d''| <= L, reporting the time after which |gamma1 - d| stays
below a tolerance.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from designer import law
from designer.analysis.result import CheckResult, Verdict
from designer.backend import NumpyOps
from designer.design import AXES, Design

# Levant (2003), recursive form, n = 2: lambda_2, lambda_1, lambda_0 (top to bottom).
LEVANT_2003 = (2.0, 1.5, 1.1)
TOLERANCE = 0.02  # rad/s^2 on |gamma1 - d|
HORIZON = 10.0  # s
G0 = 9.80665
SCALE = 4.0  # the factor on L the fix of a FAIL tries both ways


def load_disturbance(design: Design, axis: int = 0) -> float:
    """The test step d0 of one axis (rad/s^2): the acceleration the paper's 117 g load at the
    arm's edge gives (Section IV.D), its torque m g arm over J of roll or pitch (on the roll
    arm, or on the pitch arm).  A hanging load has no yaw torque (its weight is parallel to
    the yaw axis), so on yaw the step is the load's share of the roll authority applied to the
    yaw authority, (m g arm / torque_max_roll) torque_max_yaw / J_zz: a step as large,
    against what the axis can oppose, as the load is on roll (m g arm / J_zz would exceed the
    yaw authority of a usual quad, e.g. twice on the SIH frame, a step no controller rejects)."""
    v = design.vehicle
    torque = 0.117 * G0 * v.arm_length
    if axis < 2:
        return torque / v.inertia[axis]
    if not v.torque_max[0] > 0.0:
        return torque / v.inertia[2]  # Positivity fails this design; keep the row finite
    return torque / v.torque_max[0] * v.torque_max[2] / v.inertia[2]


def disturbances(design: Design, t: np.ndarray, axis: int = 0) -> np.ndarray:
    """Worst-case-shaped test signals d(t) (rad/s^2), each with |d''| <= L of the axis, on
    the axis's load step d0 (:func:`load_disturbance`); shape (k, n)."""
    L = design.observer.L_axes[axis]
    d0 = load_disturbance(design, axis)
    rows = []
    for w in (1.0, 3.0, 10.0):  # sinusoids at the bound: amplitude L / w^2
        rows.append(d0 + L / w**2 * np.sin(w * t))
    # bang-bang d'' = +-L switching every second (the extremal signal of the class)
    dd = L * np.where(np.floor(t) % 2 == 0, 1.0, -1.0)
    h = t[1] - t[0]
    d1 = np.cumsum(dd) * h - 0.5 * L
    rows.append(d0 + np.cumsum(d1) * h)
    return np.array(rows)


def simulate_observer(design: Design, h: float, axis: int = 0
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, d, gamma1, gamma0 - eta') for the test signals, with the observer gains of one axis
    (its L); eta' integrates d exactly (trapezoid)."""
    lam = list(law.observer_lambdas(design, axis))
    t = np.arange(0.0, HORIZON, h)
    d = disturbances(design, t, axis)
    y = np.concatenate(
        [np.zeros((d.shape[0], 1)), np.cumsum(0.5 * (d[:, 1:] + d[:, :-1]) * h, 1)], 1
    )
    g0, g1, g2 = y[:, 0].copy(), np.zeros(d.shape[0]), np.zeros(d.shape[0])
    est = np.empty_like(d)
    rate_err = np.empty_like(d)
    for k in range(t.size):
        est[:, k] = g1
        rate_err[:, k] = g0 - y[:, k]
        l0, l1, l2 = law.observer_terms(NumpyOps, g0, g1, g2, y[:, k], lam)
        g0, g1, g2 = g0 + h * l0, g1 + h * l1, g2 + h * l2
    return t, d, est, rate_err


def rate_error_peak(design: Design, axis: int = 0) -> float:
    """Largest |gamma0 - eta'| (rad/s) of eq. 5 at the loop rate, with one axis's gains, while
    it learns the test disturbances (the 117 g load from t = 0, plus the |d''| <= L signals):
    the error of the rate an axis with ``controller.rate_source = "observer"`` feeds the law."""
    _, _, _, rate_err = simulate_observer(design, design.dt, axis)
    return float(np.max(np.abs(rate_err)))


def _fmt_L(design: Design) -> str:
    L = design.observer.L
    return "[" + ", ".join(f"{x:g}" for x in L) + "]" if isinstance(L, tuple) else f"{L:g}"


def convergence_time(t: np.ndarray, err: np.ndarray, tol: float) -> float:
    """Time after which |err| stays <= tol (inf if it is above tol at the end)."""
    above = np.flatnonzero(np.abs(err) > tol)
    if above.size == 0:
        return 0.0
    if above[-1] == t.size - 1:
        return float("inf")
    return float(t[above[-1] + 1])


def check_observer(design: Design) -> CheckResult:
    """FTDO convergence: the observer at the loop rate converges on worst-case disturbances with
    `|d''| <= L` (from the 117 g load's step: its torque over J on roll and pitch, its share of
    the roll authority on yaw, which a hanging load does not torque; every axis with a distinct
    `L` and step); convergence time reported."""
    rho = design.observer.rho
    name = "FTDO convergence"
    rule = (
        f"gamma1 -> d: |gamma1 - d| <= {TOLERANCE:g} rad/s^2 within {HORIZON:g} s, "
        f"observer at the loop rate from gamma1 = 0, d = d0 + signals with |d''| <= L "
        f"(d0 = the 117 g load's step: m g arm / J on roll and pitch, its share of the roll "
        f"authority on yaw)"
    )
    L = design.observer.L_axes
    if not all(r > 0 for r in rho) or not all(x > 0 for x in L):
        return CheckResult(
            name,
            Verdict.FAIL,
            f"rho = {rho}, L = {_fmt_L(design)}",
            rule,
            "rho_i and L must be > 0",
        )
    if not all(j > 0 for j in design.vehicle.inertia):
        # the test disturbance is the load's torque over J: meaningless without inertia
        return CheckResult(
            name,
            Verdict.FAIL,
            f"not run: vehicle.inertia = {list(design.vehicle.inertia)}",
            rule,
            "make every vehicle.inertia entry > 0 (see Positivity)",
        )
    d0 = [load_disturbance(design, i) for i in range(3)]
    pairs = list(zip(L, d0, strict=True))
    axes = sorted({pairs.index(x) for x in pairs})  # the first axis of each distinct (L, d0)
    results, resid = [], 0.0
    for i in axes:
        t, d, est, _ = simulate_observer(design, design.dt, i)
        results.append((max(convergence_time(t, est[k] - d[k], TOLERANCE)
                            for k in range(d.shape[0])), i))
        resid = max(resid, float(np.max(np.abs(est - d)[:, t > HORIZON - 1.0])))
    worst, at = max(results, key=lambda r: r[0])  # the first axis on a tie
    where = f" ({AXES[at]}, L {L[at]:g})" if len(set(L)) > 1 else ""
    family = (
        "= Levant 2003"
        if np.allclose(rho, LEVANT_2003)
        else f"not Levant 2003 {LEVANT_2003}, so checked numerically"
    )
    value = (
        f"rho = ({rho[0]:g}, {rho[1]:g}, {rho[2]:g}) {family}; worst convergence "
        f"{worst:.3g} s{where}, residual {resid:.2g} rad/s^2; steps d0 "
        f"{' / '.join(f'{x:.3g}' for x in d0)} rad/s^2"
    )
    if not np.isfinite(worst):
        return CheckResult(name, Verdict.FAIL, value, rule, _direction(design, at))
    return CheckResult(name, Verdict.PASS, value, rule)


def _residual(design: Design, axis: int) -> float:
    """Largest |gamma1 - d| over the last second of the test signals, one axis."""
    t, d, est, _ = simulate_observer(design, design.dt, axis)
    return float(np.max(np.abs(est - d)[:, t > HORIZON - 1.0]))


def _direction(design: Design, axis: int) -> str:
    """The fix of a failing axis: L too small (the estimate still converging at the horizon)
    or too large for the loop rate (eq. 5's explicit-Euler error floor, which grows like L h),
    told apart by the residual of the same test with that axis's L divided and multiplied by
    SCALE: too large when the residual grows with L across the three (the floor's signature;
    while it converges the residual is not monotone in L)."""
    o = design.observer
    L = list(o.L_axes)

    def at(f: float) -> float:
        axes = list(L)
        axes[axis] = L[axis] * f
        return _residual(replace(design, observer=replace(o, L=tuple(axes))), axis)

    now, low, high = _residual(design, axis), at(1.0 / SCALE), at(SCALE)
    where = f" on {AXES[axis]}" if len(set(L)) > 1 else ""
    if low < now < high:
        return (f"lower observer.L{where} (residual {now:.2g} rad/s^2 at L = {L[axis]:g}, "
                f"{low:.2g} at L / {SCALE:g}, {high:.2g} at {SCALE:g} L): eq. 5's "
                "discretisation error floor grows like L h, so this L is too large for the "
                "loop rate; or raise loop.rate_hz")
    return (f"raise observer.L{where} (the estimate is still converging at {HORIZON:g} s; "
            "convergence time grows like sqrt(|d0| / L)) or the gains rho2, rho3; the paper's "
            "(2, 4.5, 2) converges for L = 1.2")
