"""The deployed closed loop: what flies, on a plant with the design's actuators.

Where :mod:`designer.analysis.discrete` checks the paper's property (the law on the nominal
Euler model, exact reference), this check flies the **generated float32 C core** (the file the
PX4 module compiles, :mod:`designer.sim.cstep`) with its own set-point filter, in the compiled
kernel, on the rigid-body plant with the X allocation and thrust limits, first-order motors of
``vehicle.motor_time_constant``, the attitude estimate one sample late, at ``loop.rate_hz``, no
sensor noise:

1. the [20, -20, 15] deg stabilisation for STAB_DURATION s: it must settle (|e| within
   SETTLE_DEG for the last second), else FAIL;
2. a hover from a HOVER_OFFSET_DEG offset for HOVER_DURATION s: the dominant torque oscillation
   per axis after 2 s, by the detector ``designer log`` applies to flight logs.  A homogeneous
   (sig^alpha) feedback against a lagging actuator holds a limit cycle whose frequency falls
   and amplitude grows with the lag (measured: 12.5 ms motors about 13 Hz, 50 ms about 4.5 Hz
   on the paper's gains); WARN when its torque amplitude exceeds CYCLE_TORQUE_FRACTION of
   torque_max or its attitude amplitude CYCLE_ATTITUDE_DEG on some axis (what the PX4 SIH
   flight of the paper's gains shows in yaw: 4.35 Hz, 0.06 N m of 0.4).

Not run (FAIL naming the key) when a design-time constant the f32 core compiles in (the linear
zone and its inverse, the output low-pass and D-term time constants, the motor model's) is
beyond float32's range, or when the core's parameter check refuses the design.

Any other law's row (:mod:`designer.analysis.law_checks`) flies that law's generated f32 core
the same way, as the simulator flies it (the scenario's reference fed forward, no set-point
filter), with the same verdicts but one: a law still beyond 1 deg in the last second whose
error there shrinks on every such axis (a rival at a slow bandwidth) is a WARN ("still
settling"), as the law's Discrete closed loop row says it, not a FAIL.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from designer.analysis.result import CheckResult, Verdict
from designer.design import AXES, Design
from designer.signals import spectrum
from designer.sim.kernel import simulate_compiled
from designer.sim.plants import PlantConfig
from designer.sim.run import SPECTRUM_SKIP, limit_cycles
from designer.sim.scenarios import hover, stabilisation
from designer.sim.simulate import Unstable

NAME = "Deployed closed loop"
FLT_MAX = float(np.finfo(np.float32).max)
STAB_DURATION = 6.0  # s
SETTLE_DEG = 1.0
HOVER_DURATION = 10.0  # s
HOVER_OFFSET_DEG = (2.0, -2.0, 3.0)
CYCLE_TORQUE_FRACTION = 0.05
CYCLE_ATTITUDE_DEG = 0.1


def _rule(design: Design, plant: PlantConfig | None = None, what: str = "with its filter"
          ) -> str:
    if plant is None:
        where = (f"rigid plant, {design.loop.rate_hz:g} Hz, motors "
                 f"{design.vehicle.motor_time_constant * 1e3:g} ms, 1-sample delay")
    else:
        where = (f"the given plant noise-free, {design.loop.rate_hz:g} Hz, motors "
                 f"{float(np.mean(plant.motor_tau_up)) * 1e3:g}/"
                 f"{float(np.mean(plant.motor_tau_down)) * 1e3:g} ms, "
                 f"{plant.att_delay}-sample delay")
    return (f"generated f32 C {what}, {where}: [20, -20, 15] deg "
            f"settles within {SETTLE_DEG:g} deg; hover limit cycle <= "
            f"{CYCLE_TORQUE_FRACTION:.0%} torque_max and {CYCLE_ATTITUDE_DEG:g} deg (WARN)")


def float32_overflows(design: Design) -> list[tuple[str, str]]:
    """(key = value, how to fix it) of each design key whose compiled-in constant exceeds
    float32's range in the f32 core (the generator refuses to print it)."""
    c = design.controller

    def fmt(v: tuple[float, ...]) -> str:
        return "[" + ", ".join(f"{x:g}" for x in v) + "]"

    def over(x: float) -> bool:
        return abs(x) > FLT_MAX

    out = []
    zone = c.linear_zone
    if any(e > 0.0 and (over(e) or over(1.0 / e)) for e in zone):
        out.append((f"controller.linear_zone = {fmt(zone)}",
                    f"keep each element within [{1.0 / FLT_MAX:.2g}, {FLT_MAX:.2g}] (0: no zone); "
                    "a zone wider than the attitude and rate ranges (pi rad, gyro_max) never "
                    "leaves its PD, too weak to settle (see the Discrete closed loop row)"))
    if any(f > 0.0 and over(1.0 / (2.0 * math.pi * f)) for f in c.torque_cutoff):
        out.append((f"controller.torque_cutoff = {fmt(c.torque_cutoff)} (time constant "
                    f"1/(2 pi f) beyond {FLT_MAX:.2g} s)",
                    "raise controller.torque_cutoff (0: no output low-pass)"))
    if any(k > 0.0 for k in c.rate_d) and (over(c.rate_d_cutoff)
                                           or over(1.0 / (2.0 * math.pi * c.rate_d_cutoff))):
        out.append((f"controller.rate_d_cutoff = {c.rate_d_cutoff:g}",
                    "raise controller.rate_d_cutoff (at most the loop's Nyquist rate)"))
    if any(over(k) for k in c.rate_d):
        out.append((f"controller.rate_d = {fmt(c.rate_d)}", "lower controller.rate_d"))
    return out


def _shrinking(err: np.ndarray, start: float) -> bool:
    """The last second's error (samples x axes, deg) below ``start`` (the flight's largest
    initial error) on every axis and its second half's peak below its first half's on every
    axis still beyond SETTLE_DEG: a slow law still converging, not a cycle or a drift."""
    half = err.shape[0] // 2
    first, second = err[:half].max(axis=0), err[half:].max(axis=0)
    out = second > SETTLE_DEG
    return bool(np.all(err.max(axis=0) < start) and np.all(second[out] < first[out]))


def check_deployed(design: Design, plant: PlantConfig | None = None,
                   controller: str = "ctsmbaadc",
                   omega: tuple[float, ...] | None = None) -> CheckResult:
    """Deployed closed loop: the generated f32 C with its set-point filter on the rigid plant with
    the design's `motor_time_constant`, one-sample delay, loop rate: must settle; WARN on a
    hover limit cycle above 5 % of `torque_max` or 0.1 deg (the paper design WARNs: yaw 9.2 Hz
    at 20 ms motors; the SIH design with 50 ms motors: yaw 4.36 Hz, as its SIH flight).
    Another law's core flies the same way (`designer check --law`: ``controller`` its name in
    the simulator, ``omega`` the bandwidths a rule outside the law gives it)."""
    paper = controller == "ctsmbaadc"
    rule = _rule(design, plant, "with its filter" if paper else f"of {controller}'s core")
    gains = "k1/k2" if paper else "the law's gains"
    tau = design.vehicle.motor_time_constant
    cfg = PlantConfig(motor_tau_up=tau, motor_tau_down=tau, gyro_noise=0.0, att_noise=0.0,
                      att_delay=1)
    if plant is not None:  # that plant's motors, filters and delay; noise-free, so that a
        cfg = replace(plant, gyro_noise=0.0, att_noise=0.0)  # cycle is the loop's own
    overflows = float32_overflows(design) if paper else []
    if overflows:
        return CheckResult(NAME, Verdict.FAIL,
                           "not run: " + "; ".join(k for k, _ in overflows)
                           + ": overflows float32 in the f32 core", rule,
                           "; ".join(f for _, f in overflows))
    fly = {"controller": controller, "rival_omega": None if omega is None
           else np.asarray(omega, dtype=float)}
    try:
        stab = simulate_compiled(design, replace(stabilisation(), duration=STAB_DURATION), cfg,
                                 record=True, **fly)
        offset = tuple(math.radians(x) for x in HOVER_OFFSET_DEG)
        hov = simulate_compiled(design, replace(hover(), duration=HOVER_DURATION,
                                                initial_attitude=offset), cfg, record=True,
                                **fly)
    except ValueError as exc:  # the core refuses the parameters (e.g. torque_max > authority)
        return CheckResult(NAME, Verdict.FAIL, f"not run: {exc}", rule,
                           "bring the design key of the field the core names within that "
                           "field's rule (docs/c_api.md: P_params_validate; torque_max <= the "
                           "Actuators row's authority)")
    except Unstable as exc:
        return CheckResult(NAME, Verdict.FAIL, f"diverged: {exc}", rule,
                           f"lower {gains}, raise the loop rate or use faster motors")
    t = stab.traj.t
    err = np.degrees(np.abs(stab.traj.error[:, 0, :]))
    late = t > t[-1] - 1.0
    worst_late = err[late].max(axis=0)
    outside = np.flatnonzero(np.max(err, axis=1) > SETTLE_DEG)
    settle = float(t[outside[-1]] + design.dt) if outside.size else 0.0
    tr = hov.traj
    peaks = limit_cycles(hov)  # the torque's, as simulate reports them
    sp_e = spectrum(tr.t, np.degrees(tr.error[:, 0, :]), [(SPECTRUM_SKIP, float(tr.t[-1]))])
    tmax = np.array(design.vehicle.torque_max)
    cycles, loud = [], []
    for a in range(3):
        p = peaks[a] if peaks is not None else None
        if p is None:
            cycles.append(f"{AXES[a]} none")
            continue
        e = sp_e.peaks[a] if sp_e is not None else None
        e_amp = e.amp if e is not None and abs(e.freq - p.freq) < 0.5 else 0.0
        cycles.append(f"{AXES[a]} {p.freq:.3g} Hz {p.amp:.2g} N m ({e_amp:.2g} deg)")
        if p.amp > CYCLE_TORQUE_FRACTION * tmax[a] or e_amp > CYCLE_ATTITUDE_DEG:
            loud.append(f"{AXES[a]} {p.freq:.3g} Hz, {p.amp / tmax[a]:.0%} of torque_max")
    value = (f"settles to {SETTLE_DEG:g} deg in {settle:.3g} s; hover limit cycle: "
             + ", ".join(cycles))
    if np.any(worst_late > SETTLE_DEG) and not paper and _shrinking(err[late], float(err[0].max())):
        return CheckResult(NAME, Verdict.WARN, value + ": still settling", rule,
                           f"the deployed loop settles slowly: raise {gains} on "
                           f"{', '.join(AXES[a] for a in np.flatnonzero(worst_late > SETTLE_DEG))}")
    if np.any(worst_late > SETTLE_DEG):
        return CheckResult(NAME, Verdict.FAIL, value, rule,
                           f"the deployed loop does not settle: lower {gains}"
                           + (" or the filter's sp_omega" if paper else "")
                           + ", or check the motor time constant")
    if loud:
        why = "the sig^alpha feedback" if paper else "the law's feedback"
        return CheckResult(NAME, Verdict.WARN, value, rule,
                           "limit cycle " + "; ".join(loud) + f": {why} against the motor "
                           f"lag; lower {gains} on that axis (hot motors, audible chatter)")
    return CheckResult(NAME, Verdict.PASS, value, rule)
