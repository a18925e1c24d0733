"""Entry point: run scenarios x controllers, write tables and figures.

``run_simulation`` is what the CLI calls; every controller of a scenario sees the same plant,
the same reference and the same noise sequence (common random numbers: one seed, draws in a
fixed order that does not depend on the controller).

A design that names a user law (``law = "my_law.py"``, or ``--law``) flies that law's
generated C core too, under the law's name (:func:`designer.sim.cstep.design_law` registers
it), beside the controllers asked for: one more row of every table, line of every figure and
Monte-Carlo entry, labelled by the law's title (:func:`designer.sim.metrics.label`).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from designer.design import AXES, Design
from designer.geometry import px4_mix, quad_x, torque_authority
from designer.progress import Steps, steps, wanted
from designer.signals import spectrum, total_variation
from designer.sim import kernel
from designer.sim import metrics as M
from designer.sim.controllers import NAMES, RIVALS
from designer.sim.cstep import CCoreController, design_law, flies, law_of, needs_omega
from designer.sim.feed import px4_feed
from designer.sim.mission import PHASES as MISSION_PHASES
from designer.sim.mission import MissionScenario, flight_record, mission, phase_metrics
from designer.sim.plants import PlantConfig, ideal_config
from designer.sim.plots import write_figures
from designer.sim.rival_tuning import (
    RivalGains,
    TuningSetup,
    ideal_setup,
    is_user_law,
    judged_setup,
    law_tuned,
    make_controller,
    merged_gains,
    tune_rivals,
    tune_user_law,
    tuned_omega,
)
from designer.sim.scenarios import Scenario, ScenarioError, get_scenario
from designer.sim.simulate import (
    ERROR_LIMIT,
    OMEGA_LIMIT,
    SimResult,
    Unstable,
    effective_config,
    simulate,
)

DEFAULT_CONTROLLERS = ("ctsmbaadc", "ctsmbaadc_ff", "bssmc", "bssmc_sign", "tc", "tc_explicit",
                       "anftsmc", "px4")
RIVAL_TUNINGS = ("judged", "ideal")  # the equal-effort rule's plant and window (tune_rivals)
DEFAULT_SCENARIOS = ("stabilisation", "tracking", "load")
SETTLE_BAND_DEG = 0.1
PAPER_SCENARIO = "load"  # Table II is the load experiment


@dataclass
class SimulationResults:
    """Everything one ``run_simulation`` produced."""

    design: Design
    plant: PlantConfig
    seed: int
    scenarios: dict[str, Scenario]
    runs: dict[str, dict[str, SimResult]]  # scenario -> controller -> result
    metrics: dict[str, dict[str, dict[str, list[float]]]]  # scenario -> controller -> name -> 3
    tables: dict[str, list[dict]]  # scenario -> Table II-shaped rows
    tuning: dict[str, RivalGains]  # scenario -> the rivals' gains it was flown with
    files: list[Path] = field(default_factory=list)
    plant_label: str = "rigid plant preset"  # the preset flown, as the reports name it


# PX4's SIH quad (src/modules/simulation/simulator_sih, PX4 02e73e3b): first-order motors of
# SIH_T_TAU = 0.05 s both ways, thrust linear in the command; SIH_KDW's angular damping,
# -0.025 N m s/rad x omega on every axis (sih.cpp's "first order angular damper"); gyro noise
# 0.14 / 0.07 / 0.03 rad/s per axis (sih.cpp, armed) through PX4's gyro low-pass, the
# second-order LowPassFilter2p at IMU_GYRO_CUTOFF 40 Hz on the gyro's samples; the estimate
# one sample late.  Not modelled: the accelerometer/EKF path.  The vehicle (mass, inertia,
# 5 N motors, 0.2 m arms) is the design's.
SIH_PLANT = PlantConfig(motor_tau_up=0.05, motor_tau_down=0.05, gyro_noise=(0.14, 0.07, 0.03),
                        gyro_cutoff_hz=40.0, gyro_filter_order=2, angular_damping=0.025,
                        att_noise=0.0002, att_delay=1)
PLANTS = ("rigid", "euler", "ideal-rigid", "sih")


def plant_config(plant: str = "rigid", **overrides: object) -> PlantConfig:
    """``"rigid"`` (realistic defaults), ``"euler"`` (paper model, ideal), ``"ideal-rigid"``
    (rigid body, no noise/lag/delay) or ``"sih"`` (PX4's SIH quad, :data:`SIH_PLANT`), with
    field overrides."""
    if plant == "rigid":
        cfg = PlantConfig()
    elif plant == "sih":
        cfg = SIH_PLANT
    elif plant == "euler":
        cfg = ideal_config("euler")
    elif plant == "ideal-rigid":
        cfg = ideal_config("rigid")
    else:
        raise ValueError(f"plant = {plant!r}: must be one of {', '.join(PLANTS)}")
    return cfg.with_(**overrides) if overrides else cfg


def preset_label(plant: str = "rigid", overrides: dict | None = None) -> str:
    """How the report files name the plant: the preset the user chose (``"sih plant preset"``),
    not its model type (``PlantConfig.kind``, "rigid" for three of the four presets), with the
    fields ``overrides`` changed."""
    label = f"{plant} plant preset"
    if overrides:
        label += f" with {', '.join(sorted(overrides))} overridden"
    return label


def flight_metrics(res: SimResult) -> dict[str, list[float]]:
    """Per-axis metrics of flight 0 of a result (see designer.sim.metrics)."""
    a = res.acc
    out = {
        "ise": a.ise[0], "iadu": a.iadu[0], "iadu_applied": a.iadu_applied[0],
        "settling_time": a.last_outside[0], "peak_torque": a.peak_torque[0],
        "time_saturated": a.time_saturated[0], "max_error_deg": np.rad2deg(a.max_error[0]),
    }
    tr = res.traj
    sc = res.scenario
    if tr is not None:
        e = tr.error[:, 0, :]
        band = math.radians(SETTLE_BAND_DEG)
        if sc.steps:
            out.update(M.step_metrics(tr.t, e, sc.steps, sc.duration, band))
        else:
            out["overshoot_pct"] = M.overshoot(e)
    return {k: [float(x) for x in np.asarray(v)] for k, v in out.items()}


SPECTRUM_SKIP = 2.0  # s: the start of a flight (its transient) is left out of the spectrum


def limit_cycles(res: SimResult) -> list | None:
    """Dominant torque oscillation per axis of flight 0 (``Oscillation`` or None each), by the
    detector ``designer log`` applies to flight logs (:func:`designer.signals.spectrum`),
    after SPECTRUM_SKIP s; None when the flight is too short for its windows."""
    tr = res.traj
    if tr is None:
        return None
    sp = spectrum(tr.t, tr.torque[:, 0, :], [(SPECTRUM_SKIP, float(tr.t[-1]))])
    return None if sp is None else sp.peaks


def oscillation_markdown(runs: dict[str, dict[str, SimResult]]) -> str:
    """Table of the dominant torque oscillations (frequency, amplitude) per run and axis."""
    lines = ["| scenario | controller | roll | pitch | yaw |", "|---|---|---|---|---|"]
    for name, by_ctrl in runs.items():
        for c, r in by_ctrl.items():
            peaks = limit_cycles(r)
            if peaks is None:
                cells = ["(flight too short)"] * 3
            else:
                cells = ["none" if p is None else f"{p.freq:.2f} Hz, {p.amp:.3g} N m"
                         for p in peaks]
            lines.append(f"| {name} | {M.label(c)} | " + " | ".join(cells) + " |")
    return ("Dominant torque oscillation above 1 Hz (the `designer log` detector), after "
            f"{SPECTRUM_SKIP:g} s:\n\n" + "\n".join(lines) + "\n")


def log_comparable(res: SimResult, design: Design) -> dict[str, np.ndarray | float] | None:
    """Flight 0 measured as ``designer log`` measures a PX4 log, after SPECTRUM_SKIP s: the
    attitude-error RMS per axis (deg), the normalised torque's total variation per second per
    axis (torque / the frame's torque_authority, PX4's vehicle_torque_setpoint) and the motor
    commands' mean total variation per second (PX4's allocator on the design's frame, thrust
    held: actuator_motors).  None without a recorded trajectory."""
    tr = res.traj
    if tr is None or tr.t.size < 3:
        return None
    m = tr.t > SPECTRUM_SKIP
    t = tr.t[m]
    span = float(t[-1] - t[0]) if t.size > 1 else 0.0
    if span <= 0.0:
        return None
    window = [(float(t[0]), float(t[-1]) + 1.0)]  # the log's airborne interval, half-open
    tn = tr.torque[m, 0, :] / torque_authority(design.vehicle)
    motors = tn @ px4_mix(quad_x(design.vehicle))[:, :3].T
    return {
        "err_rms_deg": np.degrees(np.sqrt(np.mean(tr.error[m, 0, :] ** 2, axis=0))),
        "torque_tv": total_variation(t, tn, window) / span,
        "motor_tv": float(total_variation(t, motors, window).mean() / span),
    }


def log_comparable_markdown(runs: dict[str, dict[str, SimResult]], design: Design) -> str:
    """Table of :func:`log_comparable` per run, in the units ``designer log`` prints."""
    lines = ["| scenario | controller | err RMS [deg] | torque TV [/s] | motor TV [/s] |",
             "|---|---|---|---|---|"]
    for name, by_ctrl in runs.items():
        for c, r in by_ctrl.items():
            v = log_comparable(r, design)
            if v is None:
                continue
            lines.append(f"| {name} | {M.label(c)} | "
                         + " / ".join(f"{x:.3g}" for x in v["err_rms_deg"]) + " | "
                         + " / ".join(f"{x:.3g}" for x in v["torque_tv"]) + " | "
                         + f"{v['motor_tv']:.3g} |")
    return ("As `designer log` measures a flight (after "
            f"{SPECTRUM_SKIP:g} s; torque normalised by the frame's authority, motors through "
            "PX4's allocator, roll / pitch / yaw):\n\n" + "\n".join(lines) + "\n")


# Resource bounds (measured: ~330 B of recorded trajectory and figure data per sample and
# controller, ~300 B of per-flight results per Monte-Carlo flight and controller).
MEMORY_BUDGET = 2**30  # bytes
RECORD_BYTES_PER_SAMPLE = 400
MC_BYTES_PER_FLIGHT = 300
MIN_SAMPLES = 10  # a flight of fewer samples has no step response to measure (nor a figure)
PITCH_LIMIT_DEG = 90.0  # the ZYX Euler model (eq. 2) is singular at pitch +-90 deg


def max_samples(n_controllers: int) -> int:
    """Largest flight (samples) whose recordings for n controllers fit MEMORY_BUDGET."""
    return MEMORY_BUDGET // (RECORD_BYTES_PER_SAMPLE * max(1, n_controllers))


def max_montecarlo(n_controllers: int) -> int:
    """Largest Monte-Carlo N whose per-flight results for n controllers fit MEMORY_BUDGET."""
    return MEMORY_BUDGET // (MC_BYTES_PER_FLIGHT * max(1, n_controllers))


def validate_scenario(sc: Scenario, design: Design, n_controllers: int, where: str) -> None:
    """ScenarioError unless the scenario's sample count fits the resources and its attitudes
    lie in the model's domain; ``where`` names the scenario (file or built-in name)."""
    rate = design.loop.rate_hz
    k = int(round(sc.duration * rate))
    top = max_samples(n_controllers)
    if k < MIN_SAMPLES:
        raise ScenarioError(
            f"{where}: scenario.duration = {sc.duration:g} s: {k} samples at {rate:g} Hz; at "
            f"least {MIN_SAMPLES} are needed (duration >= {MIN_SAMPLES / rate:g} s)")
    if k > top:
        raise ScenarioError(
            f"{where}: scenario.duration = {sc.duration:g} s: {k:.3g} samples at {rate:g} Hz for "
            f"{n_controllers} controller(s) need ~{k * n_controllers * RECORD_BYTES_PER_SAMPLE:.2g}"
            f" bytes of recordings; at most {top} samples fit the {MEMORY_BUDGET / 2**30:g} GiB "
            f"budget (duration <= {top / rate:.4g} s, or fewer controllers)")
    lim = math.radians(PITCH_LIMIT_DEG)
    rule = (f"|pitch| < {PITCH_LIMIT_DEG:g} deg: the ZYX Euler model is singular at "
            f"+-{PITCH_LIMIT_DEG:g} deg")
    pitch0 = sc.initial_attitude[1]
    if not abs(pitch0) < lim:
        raise ScenarioError(f"{where}: scenario.initial_attitude[1] = {math.degrees(pitch0):g} "
                            f"deg: {rule}; start from a pitch inside (-90, 90) deg")
    for i, st in enumerate(sc.steps):
        if st.axis == 1 and not abs(st.value) < lim:
            raise ScenarioError(f"{where}: scenario.step[{i}].value = "
                                f"{math.degrees(st.value):g} deg (pitch): {rule}")
    for i, sn in enumerate(sc.sinusoids):
        if sn.axis == 1 and not abs(sn.offset) + abs(sn.amplitude) < lim:
            raise ScenarioError(
                f"{where}: scenario.sinusoid[{i}]: pitch offset + amplitude = "
                f"{math.degrees(abs(sn.offset) + abs(sn.amplitude)):g} deg: {rule}")
        if not sn.frequency < rate / 2:
            raise ScenarioError(
                f"{where}: scenario.sinusoid[{i}].frequency = {sn.frequency:g} Hz: must be "
                f"below the loop's Nyquist frequency, {rate / 2:g} Hz (loop.rate_hz = "
                f"{rate:g}): a reference the loop samples can only be slower")
        peak = 2.0 * math.pi * sn.frequency * abs(sn.amplitude)
        if peak > OMEGA_LIMIT:
            raise ScenarioError(
                f"{where}: scenario.sinusoid[{i}]: amplitude x 2 pi frequency = {peak:.3g} "
                f"rad/s: the reference's rate must stay within {OMEGA_LIMIT:g} rad/s, beyond "
                "which the simulator counts a flight as diverged")


def divergence(res: SimResult, where: str) -> str:
    """How flight 0 of a recorded result diverged: when it first left the simulator's limits
    (|rate| <= OMEGA_LIMIT rad/s, |attitude error| <= ERROR_LIMIT rad, finite), by which axis
    and how far, and its largest body rate."""
    peak = float(np.nanmax(res.acc.max_rate)) if res.acc.max_rate.size else math.nan
    tail = f"; largest |body rate| {peak:.3g} rad/s (seed {res.seed})"
    tr = res.traj
    if tr is None:
        return f"{where}: the flight diverged{tail}"
    e, r = np.abs(tr.error[:, 0, :]), np.abs(tr.eta_dot[:, 0, :])
    nonfinite = ~(np.isfinite(e).all(axis=1) & np.isfinite(r).all(axis=1))
    with np.errstate(invalid="ignore"):
        out = nonfinite | (e.max(axis=1) > ERROR_LIMIT) | (r.max(axis=1) > OMEGA_LIMIT)
    if not out.any():
        return f"{where}: the flight diverged{tail}"
    k = int(np.argmax(out))
    if nonfinite[k]:
        what = "a non-finite state"
    elif r[k].max() > OMEGA_LIMIT:
        a = int(np.argmax(r[k]))
        what = f"{AXES[a]} rate {r[k, a]:.3g} rad/s > {OMEGA_LIMIT:g}"
    else:
        a = int(np.argmax(e[k]))
        what = (f"{AXES[a]} attitude error {math.degrees(e[k, a]):.3g} deg > "
                f"{math.degrees(ERROR_LIMIT):g}")
    return f"{where}: the flight diverged at t = {tr.t[k]:.3g} s ({what}){tail}"


def scenario_named(name_or_path: str) -> Scenario:
    """:func:`designer.sim.scenarios.get_scenario`, and ``"mission"``
    (:func:`designer.sim.mission.mission`)."""
    return mission() if name_or_path == "mission" else get_scenario(name_or_path)


def resolve_arguments(
    design: Design,
    scenarios: list[str] | None,
    controllers: list[str] | None,
    plant: str = "rigid",
    backend: str = "compiled",
    plant_overrides: dict | None = None,
) -> tuple[dict[str, Scenario], list[str], PlantConfig]:
    """Validate the arguments of :func:`run_simulation` before anything runs or is written:
    (scenarios by name, controllers, plant config).  The user law the design names
    (:func:`designer.sim.cstep.design_law`) is added to the controllers, last, unless they
    name it.  KeyError for an unknown controller, ScenarioError for a bad scenario,
    ValueError for the rest (a LawError, a ValueError, for a law file that cannot be loaded)."""
    scenarios = list(DEFAULT_SCENARIOS) if not scenarios else scenarios
    controllers = list(DEFAULT_CONTROLLERS) if not controllers else list(controllers)
    names = with_design_law(design, NAMES)
    for c in controllers:
        if c not in names:
            raise KeyError(f"unknown controller {c!r}: choose from {', '.join(names)}")
    controllers = list(with_design_law(design, controllers))
    if backend not in ("compiled", "numpy"):
        raise ValueError(f"backend = {backend!r}: must be 'compiled' or 'numpy'")
    cfg = plant_config(plant, **(plant_overrides or {}))

    def px4_feed_flown(c: PlantConfig, what: str) -> None:
        if px4_feed(c.feed) and (backend != "compiled" or c.kind != "rigid"):
            raise ValueError(f"{what} (the inputs through the generated module layer) flies on "
                             "the compiled rigid plant only: --backend compiled with a rigid "
                             f"plant (not {plant if c.kind != 'rigid' else 'the numpy backend'})")

    px4_feed_flown(cfg, "feed 'px4'")
    scs: dict[str, Scenario] = {}
    for s in scenarios:
        sc = scenario_named(s)
        validate_scenario(sc, design, len(controllers), s)
        px4_feed_flown(effective_config(sc, cfg), f"scenario {s}, through the PX4 feed")
        if sc.name in scs:
            raise ScenarioError(f"{s}: scenario.name = {sc.name!r} is given twice; each scenario "
                                "names its output files, so the names must differ")
        scs[sc.name] = sc
    return scs, controllers, cfg


def with_design_law(design: Design, controllers: list[str] | tuple[str, ...]
                    ) -> tuple[str, ...]:
    """``controllers`` and, last, the user law the design names (its name) unless they hold
    it already."""
    law = design_law(design)
    extra = (law.name,) if law is not None and law.name not in controllers else ()
    return (*controllers, *extra)


def run_simulation(
    design: Design,
    scenarios: list[str] | None,
    controllers: list[str] | None,
    out_dir: Path,
    seed: int = 0,
    plant: str = "rigid",
    plant_overrides: dict | None = None,
    progress: bool = False,
    plots: bool = True,
    formats: tuple[str, ...] = ("png", "svg"),
    backend: str = "compiled",
    precision: str = "f32",
    rival_tuning: str = "judged",
) -> SimulationResults:
    """Simulate each scenario (built-in name or TOML path) with each controller, one flight.

    ``backend="compiled"`` runs the flights on the rigid plant through the numba kernel
    (:func:`designer.sim.kernel.simulate_compiled`, about 50× faster for one flight), where
    every controller is its generated C core in ``precision`` (in f64 the same results as the
    numpy oracles to ~1e-11); the Euler plant uses :func:`designer.sim.simulate.simulate`
    with the same C through ctypes (:class:`designer.sim.cstep.CCoreController`), and
    ``backend="numpy"`` the numpy oracles.

    The rivals are tuned by the equal-effort rule (:func:`designer.sim.rival_tuning.tune_rivals`)
    on each scenario's own plant and full window (``rival_tuning="judged"``), or by the former
    rule on the ideal Euler plant (``"ideal"``).

    ``None`` or empty lists mean DEFAULT_SCENARIOS / DEFAULT_CONTROLLERS; a user law the
    design names is flown too (:func:`resolve_arguments`), with the gains of the design's
    section of the law, else the law's own (a law with an ``omega`` row the design leaves out
    is tuned by the rivals' rule, :func:`designer.sim.rival_tuning.tune_user_law`); on the
    numpy backend it flies its own numpy ``oracle`` (its C in double when it has none).
    Raises Unstable if a flight diverges, KeyError for an unknown controller, ScenarioError
    for a bad scenario.

    Writes into ``out_dir``: ``metrics.csv`` (long form), ``table2_<scenario>.md/.csv``,
    ``tuning.md``, ``results.json`` and (``plots``) ``figures/<scenario>_*.png|svg``.
    """
    scs, controllers, cfg = resolve_arguments(design, scenarios, controllers, plant, backend,
                                              plant_overrides)
    if rival_tuning not in RIVAL_TUNINGS:
        raise ValueError(f"rival_tuning = {rival_tuning!r}: must be one of "
                         f"{', '.join(RIVAL_TUNINGS)}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)  # only once every argument is known good
    label = preset_label(plant, plant_overrides)
    # the rivals flown whose omega the rule gives (not those the design's law section sets)
    rivals = [c for c in controllers if c in RIVALS and needs_omega(c, design)]
    law_rule = [c for c in controllers if law_tuned(design, c)]  # a user law's omega by the rule
    tuned = bool(rivals) or bool(law_rule)
    bars = bool(progress) and wanted()  # a bar per scenario over its flights, on a terminal
    setups: dict[str, TuningSetup] = {
        name: ideal_setup() if rival_tuning == "ideal" else judged_setup(cfg, sc)
        for name, sc in scs.items()}
    tuning: dict[str, RivalGains] = {}
    with Steps(len(scs), "simulate", bars and tuned) as bar:  # the tuning takes seconds
        for name in scs:
            bar.start(f"tuning the rivals (equal-effort rule, {name})")
            if tuned:  # recorded with the preset tuned on, not its model type (gains.plant)
                where = label if rival_tuning == "judged" else preset_label("euler")
                gains = only(tune_rivals(design, setups[name]), rivals) if rivals else None
                for c in law_rule:
                    gains = merged_gains(gains, tune_user_law(design, c, setups[name]))
                tuning[name] = replace(gains, plant=where)
    runs: dict[str, dict[str, SimResult]] = {}
    mets: dict[str, dict[str, dict[str, list[float]]]] = {}
    tables: dict[str, list[dict]] = {}
    files: list[Path] = []
    for name, sc in scs.items():
        runs[name], mets[name] = {}, {}
        for c in steps(controllers, len(controllers), name, bars):
            if backend == "compiled" and kernel.supported(c, effective_config(sc, cfg)):
                res = kernel.simulate_compiled(design, sc, cfg, n=1, seed=seed, record=True,
                                               check=False, controller=c, precision=precision,
                                               rival_omega=tuned_omega(design, c, setups[name]))
            else:
                if backend == "compiled" and flies(c):  # the C, any plant
                    ctrl = CCoreController(design, 1, precision=precision, controller=c,
                                           omega=tuned_omega(design, c, setups[name]))
                else:
                    ctrl = make_controller(c, design, 1, setups[name])
                res = simulate(design, sc, ctrl, cfg, n=1, seed=seed, record=True,
                               check=False, progress=progress)
                if isinstance(ctrl, CCoreController):
                    res.extra["c_library"] = str(ctrl.lib)
            if res.extra["unstable"].size:  # said with when and how it left the limits
                raise Unstable(divergence(res, f"{name}/{c}"))
            runs[name][c] = res
            mets[name][c] = flight_metrics(res)
        tables[name] = M.table2_rows({c: {k: np.array(v) for k, v in m.items()}
                                      for c, m in mets[name].items()},
                                     paper=name == PAPER_SCENARIO)
        if isinstance(sc, MissionScenario):
            files.append(_write_phases(out_dir / f"phases_{name}.md", sc, runs[name], design,
                                       f"{name} ({label}, seed {seed})"))
        md = out_dir / f"table2_{name}.md"
        md.write_text(M.table2_markdown(tables[name], f"{name} ({label}, seed {seed})"),
                      encoding="utf-8")
        files += [md, M.write_csv(out_dir / f"table2_{name}.csv", tables[name])]
        if plots:
            trajs = {c: r.traj for c, r in runs[name].items()}
            files += write_figures(trajs, name, out_dir / "figures", formats)
    long_rows = [
        {"scenario": s, "controller": c, "metric": k, "axis": AXES[i], "value": v[i]}
        for s, cm in mets.items() for c, m in cm.items() for k, v in m.items() for i in range(3)
    ]
    files.append(M.write_csv(out_dir / "metrics.csv", long_rows))
    osc = out_dir / "oscillations.md"
    osc.write_text(oscillation_markdown(runs) + "\n" + log_comparable_markdown(runs, design),
                   encoding="utf-8")
    files.append(osc)
    own = [c for c in controllers if is_user_law(c) and not law_tuned(design, c)]
    files.append(_write_tuning(out_dir / "tuning.md", tuning, label,
                               {c: own_gains(design, c) for c in own}))
    res = SimulationResults(design, cfg, seed, scs, runs, mets, tables, tuning, files, label)
    files.append(_write_json(out_dir / "results.json", res))
    return res


def only(gains: RivalGains, names: list[str]) -> RivalGains:
    """``gains`` of the controllers ``names`` alone (the record of the rivals a run flies with
    the rule's omega; :func:`tune_rivals` tunes and caches all of them at once)."""
    keep = lambda d: {c: v for c, v in d.items() if c in names}  # noqa: E731
    return replace(gains, omega=keep(gains.omega), achieved_ise=keep(gains.achieved_ise),
                   achieved_settling=keep(gains.achieved_settling))


def _write_phases(path: Path, sc: MissionScenario, runs: dict[str, SimResult],
                  design: Design, title: str) -> Path:
    """The mission's per-phase table: attitude-error RMS and peak, torque variation."""
    eta_d = sc.reference(design)[0]
    out = [f"# Mission per phase: {title}", "",
           "Attitude error against the set-point, RMS and peak per axis (roll / pitch / yaw, "
           "deg); the torque's variation per second in PX4's normalised units (`designer log "
           "--mission` puts a flight's beside it).", "",
           "| controller | phase | s | err RMS [deg] | err max [deg] | torque TV [/s] |",
           "|---|---|---|---|---|---|"]
    for c, res in runs.items():
        r = flight_record(res, design, eta_d)
        for name in MISSION_PHASES:
            m = phase_metrics(r["t"], r["err"], r["t"], r["torque"], sc.intervals(name))
            if m is None:
                continue
            out.append(f"| {c} | {name} | {float(m['seconds']):.1f} | "
                       + " | ".join(" / ".join(f"{v:.3g}" for v in x) for x in
                                    (np.degrees(m["err_rms"]), np.degrees(m["err_max"]),
                                     m["torque_tv"])) + " |")
    path.write_text("\n".join(out) + "\n", encoding="utf-8")
    return path


def own_gains(design: Design, controller: str) -> dict[str, list[float]]:
    """The gains a user law flies (its rows of its own section: the design's values, else
    the law's ``values`` given nothing), by row name."""
    law = law_of(controller)
    vec = law.param_vector(design, {})
    blocks = law.param_layout.split(vec)
    return {p.name: [float(x) for x in blocks[p.name]] for p in law.params if p.value is None}


def _write_tuning(path: Path, tunings: dict[str, RivalGains], label: str,
                  own: dict[str, dict[str, list[float]]] | None = None) -> Path:
    lines = ["# Rival tuning (equal-effort rule)", ""]
    if own:
        lines += ["User laws flown with their own gains (the design's section of the law, "
                  "else the law's own values), not tuned:", ""]
        lines += [f"* {M.label(c)}: " + "; ".join(
            f"{k} = [{', '.join(f'{x:.4g}' for x in v)}]" for k, v in g.items())
            for c, g in own.items()]
        lines.append("")
    if not tunings:
        lines.append("No tuned rival in this run.")
    for scenario, tuning in tunings.items():
        if tuning.setup == "ideal":
            where = ("the former rule's tuning flight: ideal Euler plant, [20, −20, 15]° "
                     "stabilisation with a constant 20 % torque_max disturbance, 4 s")
            settle = "2 % settling (s)"
        else:
            where = (f"the plant ({label}) and the whole metric window of scenario "
                     f"{tuning.scenario} it is judged on, the tuning seed's noise")
            settle = "last time outside 0.1° (s)"
        lines += [
            f"## {scenario}", "",
            "Rule: each rival is a one-parameter family in a bandwidth ω per axis; ω is the "
            f"smallest value whose ISE on {where} is no larger than CTSMBAADC's (fed the exact "
            "reference) on that axis, else the smallest ISE found.  See "
            "designer.sim.rival_tuning.tune_rivals.", "",
            "| controller | ω roll | ω pitch | ω yaw | ISE roll | ISE pitch | ISE yaw | "
            f"{settle} |", "|---|---|---|---|---|---|---|---|",
            "| CTSMBAADC (target) | - | - | - | "
            + " | ".join(f"{x:.4g}" for x in tuning.target_ise) + " | "
            + ", ".join(f"{x:.3g}" for x in tuning.target_settling) + " |",
        ]
        for c, w in tuning.omega.items():
            lines.append(
                f"| {M.label(c)} | " + " | ".join(f"{x:.4g}" for x in w) + " | "
                + " | ".join(f"{x:.4g}" for x in tuning.achieved_ise[c]) + " | "
                + ", ".join(f"{x:.3g}" for x in tuning.achieved_settling[c]) + " |"
            )
        lines.append("")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _jsonable(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.floating | np.integer):
        return _jsonable(x.item())
    return x


def _write_json(path: Path, res: SimulationResults) -> Path:
    data = {
        "design_digest": res.design.digest(),
        "plant": {k: _jsonable(v) for k, v in asdict(res.plant).items()},
        "plant_label": res.plant_label,
        "seed": res.seed,
        "scenarios": {k: s.description for k, s in res.scenarios.items()},
        "metrics": _jsonable(res.metrics),
        "tables": _jsonable(res.tables),
        "tuning": {k: _jsonable(asdict(v)) for k, v in res.tuning.items()} or None,
        "figures": [str(p.relative_to(path.parent)) for p in res.files if p.suffix == ".png"],
    }
    path.write_text(json.dumps(data, indent=1), encoding="utf-8")
    return path
