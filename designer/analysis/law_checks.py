"""The check rows of any law written through :class:`designer.laws.base.Law`.

The paper's rows (Lemma 1, the manifold's Hurwitz test, eq. 5's observer, eq. 12's reaching
law) are derived for CTSMBAADC; a law of its own gets the rows that hold for any attitude
law, each on the law's own graphs behind the front end (:func:`designer.laws.frontend
.core_graphs`, the same definition the C core prints):

* **Parameter ranges**: every element of the parameter vector the core is generated with
  within its row's inclusive range in the law's table (what the core's ``P_init`` accepts);
* **Linear closed loop**: the Jacobian of the discrete closed loop (the law at the loop rate,
  each axis a rigid body J eta'' = u with the torque held over the sample) at rest: its
  spectral radius < 1 (PASS), within 1e-6 of 1 (WARN: a marginal mode, an adaptive gain or an
  integrator that nothing pulls back), > 1 (FAIL).  A law that is not differentiable there
  (a sign, a fractional power: the finite-time laws) has no linear part that decides its
  stability: WARN, said so, and the next row decides;
* **Discrete closed loop**: the law flown on the nominal model (eq. 2, RK4, zero-order hold)
  at the loop rate from the paper's initial attitude [20, -20, 15] deg for 5 s: within
  SETTLE_DEG at the end and off the torque limit in the last second (PASS; at the limit:
  WARN, chattering); at the limit more than half the last second otherwise: FAIL (a cycle at
  the limit); within 1 deg, or larger but shrinking over the last second
  (WARN: still settling); else FAIL (diverged, or an error that does not shrink: an
  oscillation or a drift);
* **Small-signal gain**: the law's loop at noise level against the motors, PX4's gyro filter
  and the attitude delay, its least phase margin (:mod:`designer.analysis.law_small_signal`);
* **Deployed closed loop**: the law's generated f32 C core flown in the compiled kernel on the
  rigid plant with the design's motors and a sample of attitude delay, as the paper's row
  (:mod:`designer.analysis.deployed`): it must settle; WARN on a hover limit cycle;
* **Actuators** and **Loop timing**: the rows of :mod:`designer.analysis.actuators` and
  :mod:`designer.analysis.loop_timing`, which read only the frame and the loop;
* **PX4 names**: the law's module, class and parameter names against PX4's own
  (:func:`designer.analysis.px4_names.check_law_px4_names`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import casadi as ca
import numpy as np

from designer.analysis.actuators import check_actuators
from designer.analysis.deployed import NAME as NAME_DEPLOYED
from designer.analysis.deployed import check_deployed
from designer.analysis.law_small_signal import NAME as NAME_SMALL_SIGNAL
from designer.analysis.law_small_signal import check_law_small_signal, quaternion_sx
from designer.analysis.loop_timing import check_loop_timing
from designer.analysis.px4_names import check_law_px4_names
from designer.analysis.result import CheckResult, Verdict
from designer.attitude import body_from_euler_rates, quaternion_from_euler
from designer.design import AXES, Design
from designer.laws.base import Law
from designer.laws.frontend import CoreGraphs, core_graphs, core_param_vector, core_params
from designer.model import rk4_euler_model
from designer.sim.plants import PlantConfig
from designer.sim.rival_tuning import controller_of

ETA0_DEG = (20.0, -20.0, 15.0)
DURATION = 5.0  # s
SETTLE_DEG = 0.1
WARN_DEG = 1.0
MARGINAL = 1e-6  # |spectral radius - 1| below which a mode is marginal


def check_law_ranges(law: Law, core: CoreGraphs, values: Sequence[float]) -> CheckResult:
    """Parameter ranges: every parameter value within its row's inclusive [lo, hi]."""
    rule = "every parameter within its row's [lo, hi] (the core's P_init accepts it)"
    bad = []
    off = 0
    for row in core_params(law):
        for i, key in enumerate(row.keys()):
            v = float(values[off + i])
            if not (math.isfinite(v) and row.lo <= v <= row.hi):
                bad.append(f"{key} = {v:g} outside [{row.lo:g}, {row.hi:g}]")
        off += row.size
    if bad:
        return CheckResult("Parameter ranges", Verdict.FAIL, "; ".join(bad), rule,
                           "set the value within its range in the design file's "
                           f"[{law.name}] section (or the key named)")
    return CheckResult("Parameter ranges", Verdict.PASS,
                       f"{len(values)} values within their ranges", rule)


def _closed_loop(core: CoreGraphs, design: Design, derived: np.ndarray) -> tuple[ca.Function,
                                                                                np.ndarray]:
    """F(z) = z+ for z = (eta, omega, x): the law at rest's set-point and the linearised
    rigid body at the loop rate, and z* (at rest, the law's initial state)."""
    h = design.dt
    J = np.array(design.vehicle.inertia)
    eta, om = ca.SX.sym("eta", 3), ca.SX.sym("omega", 3)
    x = ca.SX.sym("x", core.state.size)
    qsp, z3 = ca.DM([1.0, 0.0, 0.0, 0.0]), ca.DM.zeros(3)
    x_next, y = core.step(x, quaternion_sx(eta), om, qsp, h, z3, z3, z3, ca.DM(derived))
    u = y[core.outputs.offset("torque"):core.outputs.offset("torque") + 3]
    acc = u / ca.DM(J)
    z = ca.vertcat(eta, om, x)
    F = ca.Function("F", [z], [ca.vertcat(eta + h * om + 0.5 * h * h * acc, om + h * acc,
                                          x_next)])
    x0 = np.array(core.init(qsp, z3, qsp, z3, z3, z3)).ravel()  # at rest on the set-point
    return F, np.concatenate([np.zeros(6), x0])


def _central(F: ca.Function, z0: np.ndarray, step: float) -> np.ndarray:
    cols = []
    for j in range(z0.size):
        dz = np.zeros(z0.size)
        dz[j] = step
        cols.append((np.array(F(z0 + dz)).ravel() - np.array(F(z0 - dz)).ravel()) / (2 * step))
    return np.stack(cols, axis=1)


def check_law_linear(core: CoreGraphs, design: Design, derived: np.ndarray) -> CheckResult:
    """Linear closed loop: the discrete closed loop's Jacobian at rest, spectral radius < 1
    (WARN within 1e-6 of 1; WARN where the law is not differentiable at rest)."""
    name = "Linear closed loop"
    rule = (f"spectral radius of the closed loop's Jacobian at rest < 1 at {design.loop.rate_hz:g}"
            " Hz (WARN: marginal, or no linear part)")
    F, z0 = _closed_loop(core, design, derived)
    A = np.array(ca.Function("A", [F.sx_in(0)], [ca.jacobian(F(F.sx_in(0)), F.sx_in(0))])(z0))
    how = ""
    if not np.all(np.isfinite(A)):  # an expression whose derivative is not finite at rest as
        # written (acos at 1, sqrt at 0) may still be differentiable: central differences
        A, how = _central(F, z0, 1e-5), " (by central differences)"
        if not np.allclose(A, _central(F, z0, 1e-6), rtol=1e-3, atol=1e-6):
            A = np.full_like(A, np.nan)
    smooth = bool(np.all(np.isfinite(A)))
    rng = np.random.default_rng(0)
    f0 = np.array(F(z0)).ravel()
    for scale in (1e-6, 1e-7):  # differentiable at rest: F moves as A says on small steps
        if not smooth:
            break
        dz = scale * rng.normal(size=z0.size)
        lin = A @ dz
        fd = np.array(F(z0 + dz)).ravel() - f0
        smooth = bool(np.linalg.norm(fd - lin) <= 1e-3 * max(np.linalg.norm(lin), scale))
    if not smooth:
        return CheckResult(name, Verdict.WARN, "not differentiable at rest (a sign or a "
                           "fractional power): no linear part decides stability", rule,
                           "the Discrete closed loop row decides")
    if core.state.blocks[0][0] == "unused":  # a stateless law's placeholder: x+ = x
        A = A[:6, :6]
    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    value = f"spectral radius {rho:.6f} ({A.shape[0]} states){how}"
    if rho > 1.0 + MARGINAL:
        return CheckResult(name, Verdict.FAIL, value, rule,
                           "lower the law's gains (or raise loop.rate_hz): a mode grows at rest")
    if rho > 1.0 - MARGINAL:
        return CheckResult(name, Verdict.WARN, value + ": a marginal mode", rule,
                           "an integrator or adaptive gain nothing pulls back at rest")
    return CheckResult(name, Verdict.PASS, value, rule)


def check_law_discrete(core: CoreGraphs, design: Design, derived: np.ndarray) -> CheckResult:
    """Discrete closed loop: from [20, -20, 15] deg on the nominal model at the loop rate,
    |e| < 0.1 deg after 5 s (WARN < 1 deg)."""
    name = "Discrete closed loop"
    rule = (f"from {list(ETA0_DEG)} deg, max |e| < {SETTLE_DEG:g} deg after {DURATION:g} s on "
            f"eq. 2 at {design.loop.rate_hz:g} Hz (WARN < {WARN_DEG:g} deg)")
    h, J = design.dt, np.array(design.vehicle.inertia)
    eta, rate = np.deg2rad(ETA0_DEG), np.zeros(3)
    qsp, z3 = np.array([1.0, 0, 0, 0]), np.zeros(3)
    omega = body_from_euler_rates(eta, rate)
    x = np.array(core.init(quaternion_from_euler(eta), omega, qsp, z3, z3, z3)).ravel()
    steps = int(round(DURATION / h))
    t_off = core.outputs.offset("torque")
    tmax = np.array(design.vehicle.torque_max)
    sat, settle, peak = 0, None, 0.0
    tail_err: list[float] = []
    tail_sat = 0
    for k in range(steps):
        omega = body_from_euler_rates(eta, rate)
        xn, y = core.step(x, quaternion_from_euler(eta), omega, qsp, h, z3, z3, z3, derived)
        x, u = np.array(xn).ravel(), np.array(y).ravel()[t_off:t_off + 3]
        if not np.all(np.isfinite(u)):
            return CheckResult(name, Verdict.FAIL, f"non-finite torque at t = {k * h:.3f} s",
                               rule, "the law diverges: lower its gains")
        at_limit = bool(np.any(np.abs(u) >= tmax * (1 - 1e-9)))
        sat += at_limit
        tail_sat += at_limit and k >= steps - int(round(1.0 / h))
        peak = max(peak, float(np.max(np.abs(u) / tmax)))
        eta, rate = rk4_euler_model(J, eta, rate, u, 0.0, h)
        err = float(np.max(np.abs(np.rad2deg(eta))))
        if k >= steps - int(round(1.0 / h)):
            tail_err.append(err)
        if not math.isfinite(err) or err > 360.0:
            return CheckResult(name, Verdict.FAIL, f"diverged at t = {k * h:.3f} s", rule,
                               "the law diverges: lower its gains (or raise loop.rate_hz)")
        if err >= SETTLE_DEG:
            settle = None
        elif settle is None:
            settle = (k + 1) * h
    final = np.abs(np.rad2deg(eta))
    worst = int(np.argmax(final))
    tail = np.array(tail_err)  # the last second's largest |e| per sample
    half = len(tail) // 2
    shrinking = bool(tail[half:].max() < tail[:half].max())
    value = (f"final |e| {final.max():.3g} deg ({AXES[worst]}), settled "
             + (f"at {settle:.2f} s" if settle is not None else "never")
             + f", peak torque {peak:.2f} torque_max, saturated {sat * h:.2f} s")
    if final.max() < SETTLE_DEG and tail_sat == 0:
        return CheckResult(name, Verdict.PASS, value, rule)
    if final.max() < SETTLE_DEG:
        return CheckResult(name, Verdict.WARN, value + f": at the torque limit {tail_sat * h:.2f}"
                           " s of the last second (chattering)", rule,
                           "lower the law's switching gains, or raise loop.rate_hz")
    if tail_sat * h > 0.5:
        return CheckResult(name, Verdict.FAIL, value + f": at the torque limit {tail_sat * h:.2f}"
                           " s of the last second", rule,
                           f"{AXES[worst]} cycles at the torque limit: lower the law's gains on "
                           "that axis (or raise loop.rate_hz)")
    if final.max() < WARN_DEG or (shrinking and final.max() < max(ETA0_DEG)):
        return CheckResult(name, Verdict.WARN, value + ": still settling", rule,
                           f"{AXES[worst]} settles slowly: raise the law's gains on that axis")
    return CheckResult(name, Verdict.FAIL, value + ": not converging", rule,
                       f"{AXES[worst]} does not converge (an oscillation or a drift): lower the "
                       "law's gains on that axis (or raise loop.rate_hz)")


def check_law(design: Design, law: Law, given: Mapping[str, Sequence[float]] | None = None,
              plant: PlantConfig | None = None) -> list[CheckResult]:
    """Every row of a law (see the module docstring), in order; ``plant``: the preset the
    Deployed closed loop row flies (None: the design's own motors, as the paper's row)."""
    core = core_graphs(law, law.options(design))
    values = core_param_vector(law, design, given)
    rows = [check_law_ranges(law, core, values)]
    actuators = check_actuators(design)
    if rows[0].verdict is Verdict.FAIL:
        skip = "not run: Parameter ranges fails"
        rows += [CheckResult(n, Verdict.FAIL, skip, "runs on parameters within their ranges",
                             "fix the failures above first")
                 for n in ("Linear closed loop", "Discrete closed loop", NAME_SMALL_SIGNAL,
                           NAME_DEPLOYED)]
    else:
        derived = np.array(core.derive(ca.DM(values))).ravel()
        rows += [check_law_linear(core, design, derived),
                 check_law_discrete(core, design, derived),
                 check_law_small_signal(core, design, derived)]
        if actuators.verdict is Verdict.FAIL:
            rows.append(CheckResult(NAME_DEPLOYED, Verdict.FAIL, "not run: Actuators fails",
                                    "runs only on designs that pass Actuators",
                                    "fix the failures above first"))
        else:
            omega = (given or {}).get("omega")
            rows.append(check_deployed(design, plant, controller=controller_of(law),
                                       omega=None if omega is None else tuple(omega)))
    return rows + [actuators, check_loop_timing(design), check_law_px4_names(design, law, given)]
