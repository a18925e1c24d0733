"""Discrete-time closed loop at the design's loop rate on the nominal model (eq. 2).

The numpy reference of the law runs at the loop rate with a zero-order hold on the torque,
the plant is integrated with RK4 substeps, from the paper's initial attitude [20, -20, 15] deg
to 0 (Section IV.B).  Reported: settling time to 0.1 deg, residual chattering (peak-to-peak
torque over the last second), peak torque against the limits, and time spent saturated.

A FAIL names the design key that causes it where the row can tell: the observer's disturbance
estimate, which has no disturbance to learn here, chattering at a torque beyond
OBSERVER_CHATTER of torque_max in the last second (observer.L too large for the loop rate);
the same flight passing once the output low-pass, the linear zone or the D term is taken out
(controller.torque_cutoff, linear_zone, rate_d: each tried alone, only when the row fails);
otherwise the gains, in the direction the failure shows (an oscillation: lower; a weak
response: raise).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from designer.analysis.observer import convergence_time
from designer.analysis.result import CheckResult, Verdict
from designer.design import AXES, Design
from designer.model import rk4_euler_model
from designer.reference import Reference

ETA0_DEG = (20.0, -20.0, 15.0)
DURATION = 5.0  # s
SETTLE_DEG = 0.1
MAX_SAT_FRACTION = 0.2  # of the run; saturation in the last second is a failure
OBSERVER_CHATTER = 0.5  # J |gamma1| / torque_max in the last second, with no disturbance
OSCILLATION = 0.05  # chattering p-p / torque_max in the last second: the loop oscillates


@dataclass(frozen=True)
class Run:
    t: np.ndarray  # (n,)
    eta: np.ndarray  # (n, 3) rad
    torque: np.ndarray  # (n, 3) N m applied
    saturated: np.ndarray  # (n, 3) bool
    d_hat: np.ndarray  # (n, 3) rad/s^2, the observer's disturbance estimate gamma1


def simulate_stabilisation(
    design: Design,
    duration: float = DURATION,
    eta0_deg: tuple[float, ...] = ETA0_DEG,
    disturbance: np.ndarray | float = 0.0,
) -> Run:
    """Closed loop of the discrete law and the Euler model; references eta_d = 0."""
    ref = Reference(design)
    h = design.dt
    n = int(round(duration / h))
    J = np.array(design.vehicle.inertia)
    eta = np.radians(np.array(eta0_deg, dtype=float))
    rate = np.zeros(3)
    zero = np.zeros(3)
    st = ref.initial_state(eta, rate)
    ts, etas, taus, sats = np.empty(n), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3), bool)
    dhat = np.empty((n, 3))
    for k in range(n):
        st, out = ref.core(st, eta, rate, zero, zero, zero, h)
        tau = out["torque"]
        ts[k], etas[k], taus[k], dhat[k] = k * h, eta, tau, out["d_hat"]
        sats[k] = np.abs(out["torque_cmd"]) > design.vehicle.torque_max
        eta, rate = rk4_euler_model(J, eta, rate, tau, disturbance, h)
        if not np.all(np.isfinite(eta)) or np.max(np.abs(eta)) > np.pi:
            m = k + 1
            return Run(ts[:m], etas[:m], taus[:m], sats[:m], dhat[:m])
    return Run(ts, etas, taus, sats, dhat)


def settling_time(t: np.ndarray, err: np.ndarray, tol: float) -> float:
    """Time after which |err| stays <= tol on every axis (inf if never)."""
    return convergence_time(t, np.max(np.abs(err), axis=-1), tol)


def check_discrete(design: Design) -> CheckResult:
    """Discrete closed loop: the discrete law on the nominal model from `[20, -20, 15]` deg:
    settling time to 0.1 deg, chattering, peak torque vs limits, saturation."""
    name = "Discrete closed loop"
    tmax = np.array(design.vehicle.torque_max)
    rule = (
        f"{design.loop.rate_hz:g} Hz, nominal eq. 2, [20, -20, 15] deg -> 0 in {DURATION:g} s: "
        f"|e| < {SETTLE_DEG:g} deg, saturated <= {MAX_SAT_FRACTION:.0%} of the run and "
        f"never in the last second"
    )
    if np.any(np.array(design.vehicle.inertia) <= 0) or np.any(tmax <= 0):
        return CheckResult(
            name,
            Verdict.FAIL,
            "not run: inertia and torque_max must be > 0",
            rule,
            "fix the positivity failures first",
        )
    run = simulate_stabilisation(design)
    n_full = int(round(DURATION / design.dt))
    if run.t.size < n_full:
        return CheckResult(
            name,
            Verdict.FAIL,
            f"diverged at t = {run.t[-1]:.3g} s",
            rule,
            _fix(design, run, "lower k1/k2 or raise the loop rate"),
        )
    ts = settling_time(run.t, np.degrees(run.eta), SETTLE_DEG)
    last = run.t > run.t[-1] - 1.0
    chatter = np.ptp(run.torque[last], axis=0)
    peak = np.max(np.abs(run.torque), axis=0)
    sat_frac = float(np.mean(np.any(run.saturated, axis=1)))
    sat_late = bool(np.any(run.saturated[last]))
    value = (
        f"settles in {ts:.3g} s; chattering p-p {np.max(chatter):.2g} N m; peak torque "
        f"({', '.join(f'{p:.3g}' for p in peak)}) / ({', '.join(f'{x:g}' for x in tmax)}) "
        f"N m; saturated {sat_frac:.1%}"
    )
    if not np.isfinite(ts):
        if np.any(chatter > OSCILLATION * tmax):
            generic = ("the loop oscillates: lower k1/k2 or raise the loop rate")
        else:
            generic = "raise k1/k2 or the loop rate; check torque_max is reachable"
        return CheckResult(name, Verdict.FAIL, value, rule, _fix(design, run, generic))
    if sat_late or sat_frac > MAX_SAT_FRACTION:
        return CheckResult(
            name,
            Verdict.FAIL,
            value,
            rule,
            _fix(design, run,
                 "lower k1/k2 or raise torque_max: the actuators saturate persistently"),
        )
    return CheckResult(name, Verdict.PASS, value, rule)


def _passes(design: Design) -> float | None:
    """The settling time of ``design``'s flight when it passes the row's rules, else None."""
    run = simulate_stabilisation(design)
    if run.t.size < int(round(DURATION / design.dt)):
        return None
    ts = settling_time(run.t, np.degrees(run.eta), SETTLE_DEG)
    last = run.t > run.t[-1] - 1.0
    sat = np.any(run.saturated, axis=1)
    ok = np.isfinite(ts) and not sat[last].any() and float(np.mean(sat)) <= MAX_SAT_FRACTION
    return float(ts) if ok else None


def _fmt(v: tuple[float, ...]) -> str:
    return "[" + ", ".join(f"{x:g}" for x in v) + "]"


def _fix(design: Design, run: Run, generic: str) -> str:
    """The fix of a failing flight: the keys the row finds causing it (see the module
    docstring), else ``generic``."""
    c, o = design.controller, design.observer
    tmax = np.array(design.vehicle.torque_max)
    J = np.array(design.vehicle.inertia)
    causes = []
    last = run.t > run.t[-1] - 1.0
    chatter = np.max(np.abs(run.d_hat[last]), axis=0) * J / tmax
    if np.any(chatter > OBSERVER_CHATTER):
        L = _fmt(o.L) if isinstance(o.L, tuple) else f"{o.L:g}"
        on = ", ".join(AXES[i] for i in range(3) if chatter[i] > OBSERVER_CHATTER)
        causes.append(
            f"the disturbance estimate gamma1 chatters at up to {np.max(chatter):.2g} x "
            f"torque_max ({on}) in the last second with no disturbance to learn: observer.L = "
            f"{L} is too large for the loop rate (eq. 5's discretisation error grows like "
            "L h): lower observer.L or raise loop.rate_hz")
    candidates = (
        ("torque_cutoff", (0.0, 0.0, 0.0),
         "the output low-pass lags the loop: raise controller.torque_cutoff or set it to 0"),
        ("linear_zone", (0.0, 0.0),
         "the linear zone's PD (kp = k1 eps_e^(alpha1 - 1), kd = k2 eps_r^(alpha2 - 1)) does "
         "not settle it: narrow controller.linear_zone"),
        ("rate_d", (0.0, 0.0, 0.0),
         "the D term destabilises the loop: lower controller.rate_d"),
    )
    for key, off, how in candidates:
        value = getattr(c, key)
        if not any(x > 0.0 for x in value):
            continue
        ts = _passes(replace(design, controller=replace(c, **{key: off})))
        if ts is not None:
            causes.append(f"the same flight passes (settles in {ts:.3g} s) without "
                          f"controller.{key} = {_fmt(value)}: {how}")
    return "; ".join(causes) if causes else generic
