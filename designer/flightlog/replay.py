"""A flight log's set-points flown again in the simulator, and the two compared phase by phase.

:func:`replay_scenario` turns the airborne part of a PX4 log into a scenario: the logged
``vehicle_attitude_setpoint.q_d`` (held between publications, as the module holds it) as the
reference, its ``yaw_sp_move_rate`` as the reference yaw rate (what the PX4 feed passes on,
:mod:`designer.sim.feed`), the logged attitude at the start as the initial attitude.
:func:`replay` flies it on a plant preset through the PX4 feed (set-points at the log's own
publication rate) and :func:`compare` computes, over the log's phases (takeoff, hovers,
landing, and the rest of the airborne time as "move"), the attitude-error RMS and peak and the
normalised torque's variation per second, for the log and the simulation.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from designer import laws
from designer.attitude import euler_from_quaternion
from designer.design import Design
from designer.flightlog.metrics import (
    GRID_HZ,
    SMOOTH_S,
    Phases,
    attitude_series,
    complement,
    detect_phases,
    flight_phases,
    intersect,
    smooth,
)
from designer.flightlog.reading import FlightLog
from designer.laws.px4_cascade import stock_values
from designer.signals import Interval, hold
from designer.sim.cstep import flies, flown_names
from designer.sim.kernel import simulate_compiled
from designer.sim.mission import (
    PHASES,
    MissionScenario,
    flight_record,
    kinematics,
    mission,
    phase_metrics,
)
from designer.sim.plants import PlantConfig
from designer.sim.rival_tuning import controller_of, judged_setup, tuned_omega
from designer.sim.run import plant_config
from designer.sim.scenarios import Scenario

RATIO_LIMIT = 1.5  # issue 26's criterion: simulated within 1.5x of flown


@dataclass(frozen=True)
class SampledScenario(Scenario):
    """A scenario whose reference is given sample by sample (a replayed log)."""

    samples: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(default=None,
                                                                      compare=False)

    def reference(self, design: Design) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.samples is None:
            return super().reference(design)
        k = self.times(design).size
        return tuple(s[:k] for s in self.samples)  # type: ignore[return-value]


@dataclass
class Replay:
    """A log's airborne set-points as a scenario, and where it sits in the log."""

    scenario: SampledScenario
    t0: float  # s: the log time of the scenario's t = 0
    phases: dict[str, list[Interval]]  # in log time, clipped to the scenario
    setpoint_rate_hz: float  # the log's median publication rate of the set-point


def _phases(ph: Phases, air: Interval) -> dict[str, list[Interval]]:
    """The log's phases inside the airborne interval ``air``; "move": the rest of it."""
    out: dict[str, list[Interval]] = {}
    named: list[Interval] = []
    for name in ("takeoff", "hover", "landing"):
        iv = intersect(getattr(ph, name) or [], [air])
        out[name] = iv
        named += iv
    out["move"] = complement(sorted(named), air[0], air[1])
    return out


def replay_scenario(log: FlightLog, design: Design) -> Replay:
    """The longest airborne interval of ``log`` as a scenario at the design's loop rate."""
    ph = flight_phases(log)
    sp = log.topic("vehicle_attitude_setpoint")
    att = log.topic("vehicle_attitude")
    if sp is None or "q_d[0]" not in sp or att is None:
        raise ValueError(f"{log.path}: no vehicle_attitude_setpoint.q_d or vehicle_attitude")
    if not ph.airborne:
        raise ValueError(f"{log.path}: not airborne")
    air = max(ph.airborne, key=lambda iv: iv[1] - iv[0])
    duration = math.floor((air[1] - air[0]) * design.loop.rate_hz) / design.loop.rate_hz
    t = air[0] + np.arange(int(round(duration * design.loop.rate_hz))) * design.dt
    q_d = np.stack([np.asarray(sp[f"q_d[{i}]"], float) for i in range(4)], axis=1)
    ok = np.isfinite(q_d).all(1) & (np.linalg.norm(q_d, axis=1) > 0.5)
    ts, q_d = sp["t"][ok], q_d[ok]
    eta_d = euler_from_quaternion(hold(ts, q_d, t, first_held=True))
    rate = np.zeros_like(eta_d)
    if "yaw_sp_move_rate" in sp:
        yr = np.nan_to_num(np.asarray(sp["yaw_sp_move_rate"], float)[ok])
        rate[:, 2] = hold(ts, yr, t, first_held=True)
    q0 = np.stack([np.asarray(att[f"q[{i}]"], float) for i in range(4)], axis=1)
    eta0 = euler_from_quaternion(hold(att["t"], q0, np.array([air[0]]), first_held=True))[0]
    sc = SampledScenario(name=f"replay_{log.name}", duration=duration,
                         initial_attitude=tuple(float(x) for x in eta0), filter=False,
                         description=f"the set-points of {log.name}, airborne "
                         f"{air[0]:.1f}-{air[1]:.1f} s",
                         samples=(eta_d, rate, np.zeros_like(eta_d)))
    dts = np.diff(ts)
    rate_hz = 1.0 / float(np.median(dts[dts > 0])) if np.any(dts > 0) else design.loop.rate_hz
    end = air[0] + duration
    return Replay(sc, air[0], _phases(ph, (air[0], end)), rate_hz)


def replay(log: FlightLog, design: Design, plant: PlantConfig, controller: str = "ctsmbaadc",
           seed: int = 0, rival_omega: np.ndarray | None = None) -> tuple[Replay, dict]:
    """Fly the log's set-points: (the replay, the flight's record with ``t``, ``err``, the
    normalised ``torque``)."""
    rp = replay_scenario(log, design)
    cfg = plant.with_(feed="px4", setpoint_rate_hz=min(rp.setpoint_rate_hz,
                                                        design.loop.rate_hz))
    res = simulate_compiled(design, rp.scenario, cfg, n=1, seed=seed, record=True,
                            controller=controller, rival_omega=rival_omega)
    return rp, flight_record(res, design, rp.scenario.reference(design)[0], rp.t0)


def _flown(log: FlightLog) -> tuple[object, np.ndarray, np.ndarray]:
    """The log's attitude series, torque set-point times and torques (ValueError if none)."""
    a = attitude_series(log)
    tq = log.topic("vehicle_torque_setpoint")
    if isinstance(a, str) or tq is None:
        raise ValueError(f"{log.path}: {a if isinstance(a, str) else 'no torque set-point'}")
    torque = np.stack([np.asarray(tq[f"xyz[{i}]"], float) for i in range(3)], axis=1)
    return a, tq["t"], torque


def simulated_mission(design: Design, plant: PlantConfig, controller: str = "ctsmbaadc",
                      seed: int = 0, rival_omega: np.ndarray | None = None
                      ) -> tuple[MissionScenario, dict]:
    """The built-in mission flown (its wander and the plant's noise drawn with ``seed``):
    (the scenario, its record with ``t``, ``err``, the normalised ``torque``)."""
    sc = mission(seed)
    res = simulate_compiled(design, sc, plant, n=1, seed=seed, record=True,
                            controller=controller, rival_omega=rival_omega)
    return sc, flight_record(res, design, sc.reference(design)[0])


def mission_phases(sc: MissionScenario) -> dict[str, list[Interval]]:
    """The mission's takeoff, hovers, landing and move, found from its translation
    (:func:`designer.sim.mission.kinematics`) by :func:`designer.flightlog.metrics.
    detect_phases`, the rule of a flight's, over its airborne span."""
    air = (sc.intervals("landed")[0][1], sc.intervals("landed")[-1][0])
    kin = kinematics(sc, 1e-3)
    g = np.arange(air[0], air[1], 1.0 / GRID_HZ)
    n = int(round(SMOOTH_S * GRID_HZ))
    z, vz, vxy, yaw_rate = (smooth(np.interp(g, kin["t"], kin[k]), n)
                            for k in ("z", "vz", "vxy", "yaw_rate"))
    to, hv, la = detect_phases(g, z, vz, vxy, yaw_rate)
    ph = Phases(None, [air], [to] if to else [], hv, [la] if la else [], None, "", {})
    return _phases(ph, air)


def compare_mission(log: FlightLog, design: Design, plant: PlantConfig,
                    controller: str = "ctsmbaadc", seed: int = 0,
                    rival_omega: np.ndarray | None = None) -> list[dict]:
    """Per phase: the log's beside the built-in mission's, simulated; the mission's phases
    found by the rule the log's are (:func:`mission_phases`)."""
    sc, sim = simulated_mission(design, plant, controller, seed, rival_omega)
    sim_iv = mission_phases(sc)
    ph = flight_phases(log)
    if not ph.airborne:
        raise ValueError(f"{log.path}: not airborne")
    air = max(ph.airborne, key=lambda iv: iv[1] - iv[0])
    flown_iv = _phases(ph, air)
    return _rows(log, flown_iv, sim, sim_iv)


def compare(log: FlightLog, design: Design, plant: PlantConfig, controller: str = "ctsmbaadc",
            seed: int = 0, rival_omega: np.ndarray | None = None) -> list[dict]:
    """Per phase: the flown and the simulated metrics (rows of dicts, phases with samples)."""
    rp, sim = replay(log, design, plant, controller, seed, rival_omega)
    return _rows(log, rp.phases, sim, rp.phases)


def _rows(log: FlightLog, flown_iv: dict[str, list[Interval]], sim: dict,
          sim_iv: dict[str, list[Interval]]) -> list[dict]:
    """Per phase with samples on both sides: the log's metrics over ``flown_iv`` beside the
    simulated record's over ``sim_iv``."""
    a, t_tq, torque = _flown(log)
    rows = []
    for name in PHASES:
        flown = phase_metrics(a.t, a.err, t_tq, torque, flown_iv.get(name, []))
        simulated = phase_metrics(sim["t"], sim["err"], sim["t"], sim["torque"],
                                  sim_iv.get(name, []))
        if flown is not None and simulated is not None:
            rows.append({"phase": name, "flown": flown, "simulated": simulated})
    return rows


def within(rows: list[dict], key: str, limit: float = RATIO_LIMIT) -> np.ndarray:
    """(phases, 3) booleans: simulated / flown of ``key`` within [1/limit, limit]."""
    r = np.array([row["simulated"][key] / row["flown"][key] for row in rows])
    return (r <= limit) & (r >= 1.0 / limit)


def markdown(rows: list[dict], title: str) -> str:
    """The comparison as a markdown table (degrees; torque TV in normalised units per s)."""
    out = [f"### {title}", "",
           "| phase | s | err RMS flown [deg] | simulated | ratio | err max flown [deg] | "
           "simulated | torque TV flown [/s] | simulated | ratio |",
           "|---|---|---|---|---|---|---|---|---|---|"]

    def tri(x: np.ndarray, deg: bool = False) -> str:
        v = np.degrees(x) if deg else x
        return " / ".join(f"{y:.3g}" for y in v)

    for row in rows:
        f, s = row["flown"], row["simulated"]
        out.append(f"| {row['phase']} | {float(f['seconds']):.1f} | {tri(f['err_rms'], True)} | "
                   f"{tri(s['err_rms'], True)} | {tri(s['err_rms'] / f['err_rms'])} | "
                   f"{tri(f['err_max'], True)} | {tri(s['err_max'], True)} | "
                   f"{tri(f['torque_tv'])} | {tri(s['torque_tv'])} | "
                   f"{tri(s['torque_tv'] / f['torque_tv'])} |")
    return "\n".join(out) + "\n"


def simulated_controller(name: str, plant: str) -> str:
    """The simulator's name of ``--controller NAME``: a controller the simulator flies
    (:func:`designer.sim.cstep.flown_names`) or a built-in law's (``px4_cascade``: ``px4``,
    :func:`designer.sim.rival_tuning.controller_of`); ValueError naming the plant preset
    ``plant`` for any other."""
    if flies(name):
        return name
    if name in laws.LAWS:
        return controller_of(laws.LAWS[name])
    raise ValueError(f"--controller {name}: the simulator has no compiled path for it on the "
                     f"{plant!r} plant preset (choose from {', '.join(flown_names())}, or a "
                     f"law's name: {', '.join(laws.LAWS)})")


def with_stock_gains(design: Design, log: FlightLog) -> tuple[Design, str]:
    """The design with PX4's cascade flying the gains the log's own stock controllers flew
    (its MC_* parameters, :func:`designer.laws.px4_cascade.stock_values`) on every row the
    design's ``[px4_cascade]`` section does not set, and a note saying which ("" when the log
    has no stock gains, or they are what the design flies already)."""
    gains = stock_values(log.params, "the log's parameters")
    if isinstance(gains, str):
        return design, ""
    law = laws.get("px4_cascade")
    own = law.design_values(design)
    taken = {row: v for row, v in gains.items() if row not in own}
    before = law.param_layout.split(law.param_vector(design))  # what the design flies
    changed = {row: v for row, v in taken.items()
               if not np.allclose(v, before[row], rtol=1e-6, atol=0.0)}
    if not changed:
        return design, ""
    values = dict(design.law_values)
    values.update({f"px4_cascade.{row}": tuple(v) for row, v in taken.items()})
    flown = replace(design, law_values=tuple(sorted(values.items())))
    rows = ", ".join(f"{row} {' / '.join(f'{x:g}' for x in v)}" for row, v in changed.items())
    return flown, f"px4 flies the log's own gains (its MC_* parameters): {rows}"


def command(logs: list[FlightLog], design: Design | None, plant: str, controller: str,
            out: Path | None, err: Callable[[str], None], with_mission: bool = False) -> int:
    """``designer log --replay`` (each log's set-points flown again) or ``--mission`` (the
    built-in mission flown), compared per phase with each log; the exit status (2: no
    design, or a log that cannot be compared)."""
    flag = "--mission" if with_mission else "--replay"
    if design is None:
        err(f"{flag} needs --design (the design the logs flew)")
        return 2
    try:
        controller = simulated_controller(controller, plant)
    except ValueError as exc:
        err(str(exc))
        return 2
    # a rival whose bandwidth the design leaves to the equal-effort rule flies the rule's, as
    # `designer simulate` and `generate --law` give it (the load scenario on this preset)
    omega = tuned_omega(design, controller, judged_setup(plant_config(plant)))
    if omega is not None:
        err(f"{controller} flies the equal-effort rule's omega = "
            f"{' / '.join(f'{w:.4g}' for w in omega)} rad/s (the load scenario on the {plant} "
            "preset; set it in the design's section of the law to fly another)")
    text = []
    for log in logs:
        flown = design
        if controller == "px4":
            flown, note = with_stock_gains(design, log)
            if note:
                err(f"{log.path}: {note}")
        try:
            if with_mission:
                rows = compare_mission(log, flown, plant_config(plant), controller,
                                       rival_omega=omega)
            else:
                rows = compare(log, flown, plant_config(plant), controller, rival_omega=omega)
        except (KeyError, ValueError) as exc:
            err(f"{log.path}: cannot {'compare' if with_mission else 'replay'}: "
                f"{str(exc).strip(chr(39))}")
            return 2
        what = "the mission scenario flown" if with_mission else "replayed"
        text.append(markdown(rows, f"{log.name}: flown and {what} ({controller}, {plant} "
                             "plant preset, PX4 feed)"))
    print("\n".join(text), end="")
    if out is not None:
        try:
            out.mkdir(parents=True, exist_ok=True)
            name = "mission.md" if with_mission else "replay.md"
            (out / name).write_text("\n".join(text), encoding="utf-8")
        except OSError as exc:
            err(f"--out {out}: cannot write ({exc.strerror or exc})")
            return 2
        err(f"wrote {out / name}")
    return 0
