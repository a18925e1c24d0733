"""Scenarios of the paper's Section IV and user-defined ones from TOML.

A scenario gives the initial attitude, the reference (eta_d, eta_d', eta_d'') at every
controller sample, an external disturbance torque, an optional point load, and the window over
which the metrics are integrated.  The reference is the sum of

* steps: piecewise-constant absolute targets per axis, either raw (eta_d' = eta_d'' = 0) or
  passed through the design's second-order set-point filter (the same discrete recursion as the
  flight code, :meth:`designer.reference.Reference.filter`), and
* sinusoids: offset + amplitude sin(2 pi frequency t + phase), differentiated analytically.

All controllers of one run receive the same reference arrays.

TOML schema (angles in degrees, times in seconds, torques in N m, body FRD axes)::

    [scenario]
    name = "my-test"
    duration = 20.0
    initial_attitude = [20.0, -20.0, 15.0]   # roll, pitch, yaw at rest
    filter = true                            # steps through the set-point filter
    metric_window = [0.0, 20.0]              # optional, default [0, duration]

    [[scenario.step]]                        # zero or more; absolute target from `time` on
    time = 5.0
    axis = "roll"                            # roll | pitch | yaw
    value = 10.0

    [[scenario.sinusoid]]                    # zero or more
    axis = "yaw"
    amplitude = 15.0
    frequency = 0.05                         # Hz
    phase = 90.0                             # deg
    offset = 0.0

    [[scenario.disturbance]]                 # zero or more body torques
    start = 2.0
    stop = 10.0                              # optional, default: until the end
    torque = [0.1, 0.0, 0.0]

    [scenario.load]                          # optional point mass fixed to the body
    mass = 0.117                             # kg
    position = [0.0, 0.225, 0.0]             # m, body FRD

Refused when read, naming the key (:class:`ScenarioError`): a step ``time`` or disturbance
``start`` outside [0, duration], a ``stop`` before its ``start``, a negative frequency, angles
(step values, amplitudes, offsets, the initial roll and yaw) beyond 180 deg, torques beyond
:data:`MAX_TORQUE` N m, a load beyond :data:`MAX_LOAD_MASS` kg or :data:`MAX_LOAD_ARM` m.
With the design (:func:`designer.sim.run.validate_scenario`): frequencies at or above the
loop's Nyquist, a sinusoid whose rate amplitude exceeds the simulator's divergence limit, the
pitch's singularity and the sample count.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from designer.attitude import wrap_angle
from designer.design import AXES, Design

DEG = math.pi / 180.0
MAX_ANGLE_DEG = 180.0  # |step value|, |amplitude|, |offset|, |initial roll and yaw|
MAX_TORQUE = 100.0  # N m, per axis of a disturbance (the C core's torque_max bound)
MAX_LOAD_MASS = 100.0  # kg
MAX_LOAD_ARM = 10.0  # m, per axis of the load's position


@dataclass(frozen=True)
class Step:
    time: float  # s
    axis: int  # 0 roll, 1 pitch, 2 yaw
    value: float  # rad, absolute target from `time` on


@dataclass(frozen=True)
class Sinusoid:
    axis: int
    amplitude: float  # rad
    frequency: float  # Hz
    phase: float = 0.0  # rad
    offset: float = 0.0  # rad


@dataclass(frozen=True)
class Disturbance:
    start: float  # s
    torque: tuple[float, float, float]  # N m, body
    stop: float = math.inf


@dataclass(frozen=True)
class Load:
    mass: float  # kg
    position: tuple[float, float, float]  # m, body FRD


@dataclass(frozen=True)
class Scenario:
    """One experiment; see the module docstring for the meaning of each part."""

    name: str
    duration: float
    initial_attitude: tuple[float, float, float]  # rad
    steps: tuple[Step, ...] = ()
    sinusoids: tuple[Sinusoid, ...] = ()
    disturbances: tuple[Disturbance, ...] = ()
    load: Load | None = None
    filter: bool = True
    metric_window: tuple[float, float] | None = None
    description: str = field(default="", compare=False)

    def window(self) -> tuple[float, float]:
        return self.metric_window if self.metric_window is not None else (0.0, self.duration)

    def landed(self, design: Design) -> np.ndarray | None:
        """(K,) bool: the samples on the ground (None: airborne throughout)."""
        return None

    def plant_overrides(self) -> dict[str, object]:
        """PlantConfig fields the scenario needs (the mission: the PX4 feed and its rate)."""
        return {}

    def times(self, design: Design) -> np.ndarray:
        """Sample times 0, h, ..., < duration (K,)."""
        k = int(round(self.duration * design.loop.rate_hz))
        return np.arange(k) * design.dt

    def reference(self, design: Design) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(eta_d, eta_d', eta_d'') at every sample, each (K, 3)."""
        t = self.times(design)
        k = t.size
        target = np.zeros((k, 3))
        for ax in range(3):
            val = 0.0
            events = sorted((s for s in self.steps if s.axis == ax), key=lambda s: s.time)
            if not events:
                target[:, ax] = 0.0
                continue
            col = np.full(k, val)
            for s in events:
                col[t >= s.time - 1e-12] = s.value
            target[:, ax] = col
        if self.filter and self.steps:
            ref, rate, acc = _filtered(design, target)
        else:
            ref, rate, acc = target, np.zeros_like(target), np.zeros_like(target)
        for s in self.sinusoids:
            w = 2.0 * math.pi * s.frequency
            arg = w * t + s.phase
            ref[:, s.axis] += s.offset + s.amplitude * np.sin(arg)
            rate[:, s.axis] += s.amplitude * w * np.cos(arg)
            acc[:, s.axis] += -s.amplitude * w * w * np.sin(arg)
        return wrap_angle(ref), rate, acc

    def disturbance(self, t: float) -> np.ndarray:
        """External body torque (3,) at time t (N m)."""
        tau = np.zeros(3)
        for d in self.disturbances:
            if d.start <= t < d.stop:
                tau += np.asarray(d.torque)
        return tau


def _filtered(design: Design, target: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The design's set-point filter run over a target sequence (K, 3), started at rest."""
    w, z, h = design.setpoint.omega, design.setpoint.zeta, design.dt
    k = target.shape[0]
    ref, rate, acc = np.empty((k, 3)), np.empty((k, 3)), np.empty((k, 3))
    r, v = target[0].copy(), np.zeros(3)
    for i in range(k):
        a = w * w * wrap_angle(target[i] - r) - 2.0 * z * w * v
        ref[i], rate[i], acc[i] = r, v, a
        v = v + h * a
        r = wrap_angle(r + h * v)
    return ref, rate, acc


# ----------------------------------------------------------------------------- built-ins

LOAD_MASS = 0.117  # kg, Section IV.D
LOAD_AXIS_NOTE = "117 g at (0, +l, 0) body FRD: +0.258 N m roll torque when level"


def stabilisation() -> Scenario:
    """Section IV.B: from [20, -20, 15] deg at rest to eta_d = 0 (raw, unfiltered)."""
    return Scenario(
        name="stabilisation",
        duration=10.0,
        initial_attitude=(20 * DEG, -20 * DEG, 15 * DEG),
        filter=False,
        description="from [20, -20, 15] deg at rest to eta_d = 0 (reference not filtered)",
    )


def tracking() -> Scenario:
    """Section IV.C: [-10 sin(0.1 pi t), 10 sin(0.1 pi t), 15 cos(0.1 pi t)] deg, 2 periods."""
    f = 0.05  # Hz: 0.1 pi rad/s
    return Scenario(
        name="tracking",
        duration=40.0,
        initial_attitude=(0.0, 0.0, 15 * DEG),  # eta_d(0), at rest
        sinusoids=(
            Sinusoid(0, -10 * DEG, f),
            Sinusoid(1, 10 * DEG, f),
            Sinusoid(2, 15 * DEG, f, phase=math.pi / 2),
        ),
        description="[-10 sin(0.1 pi t), 10 sin(0.1 pi t), 15 cos(0.1 pi t)] deg, analytic "
        "derivatives; starts at eta_d(0) at rest",
    )


def load_steps() -> Scenario:
    """Section IV.D: 117 g load at the +y arm tip from t = 0, plus 10 deg set-point steps.

    Steps (raw, unfiltered: the paper's "abrupt variations"): roll 10 deg at 5 s, back to 0 at
    10 s; pitch at 15 s / 20 s; yaw at 25 s / 30 s.  The load gives about
    0.117 * 9.81 * 0.225 = 0.258 N m of roll torque when level and adds m l^2 to the plant's
    Jxx and Jzz.
    """
    steps = []
    for ax in range(3):
        t0 = 5.0 + 10.0 * ax
        steps += [Step(t0, ax, 10 * DEG), Step(t0 + 5.0, ax, 0.0)]
    return Scenario(
        name="load",
        duration=35.0,
        initial_attitude=(0.0, 0.0, 0.0),
        steps=tuple(steps),
        load=Load(LOAD_MASS, (0.0, 0.225, 0.0)),
        filter=False,
        description=f"{LOAD_AXIS_NOTE}, attached from t = 0; raw 10 deg steps: roll 5-10 s, "
        "pitch 15-20 s, yaw 25-30 s",
    )


def hover() -> Scenario:
    """Level hover at eta_d = 0 for 20 s from rest: what a limit cycle shows on (the PX4 SIH
    flights hold such a hover for 15 s)."""
    return Scenario(
        name="hover",
        duration=20.0,
        initial_attitude=(0.0, 0.0, 0.0),
        filter=False,
        description="level hover at eta_d = 0 from rest, 20 s (limit cycles, noise)",
    )


BUILTIN = {"stabilisation": stabilisation, "tracking": tracking, "load": load_steps,
           "hover": hover}


# ----------------------------------------------------------------------------- TOML


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names the file and the key."""


def _num(where: str, key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ScenarioError(f"{where}: {key} = {v!r}: must be a finite number")
    return float(v)


def _vec(where: str, key: str, v: Any) -> tuple[float, float, float]:
    if not isinstance(v, list) or len(v) != 3:
        raise ScenarioError(f"{where}: {key} = {v!r}: must be an array of 3 numbers")
    return tuple(_num(where, f"{key}[{i}]", x) for i, x in enumerate(v))  # type: ignore[return-value]


def _bounded(where: str, key: str, v: float, lo: float, hi: float, unit: str,
             why: str = "") -> float:
    """``v`` unless it lies outside [lo, hi] (then ScenarioError naming the key and rule)."""
    if not lo <= v <= hi:
        raise ScenarioError(f"{where}: {key} = {v:g}: must be within [{lo:g}, {hi:g}] {unit}"
                            + (f" ({why})" if why else ""))
    return v


def _angle(where: str, key: str, v: Any) -> float:
    """A finite angle in degrees within +-MAX_ANGLE_DEG, in radians."""
    x = _num(where, key, v)
    return _bounded(where, key, x, -MAX_ANGLE_DEG, MAX_ANGLE_DEG, "deg") * DEG


def _axis(where: str, key: str, v: Any) -> int:
    if v not in AXES:
        raise ScenarioError(f"{where}: {key} = {v!r}: must be one of {', '.join(AXES)}")
    return AXES.index(v)


def _check_keys(where: str, table: dict[str, Any], allowed: set[str], name: str) -> None:
    extra = sorted(set(table) - allowed)
    if extra:
        raise ScenarioError(
            f"{where}: unknown key {name}.{extra[0]}: allowed are {', '.join(sorted(allowed))}"
        )


def scenario_from_dict(data: dict[str, Any], source: str = "<dict>") -> Scenario:
    """Build a Scenario from a parsed TOML document (see the module docstring)."""
    if set(data) != {"scenario"}:
        raise ScenarioError(f"{source}: the file must contain exactly one [scenario] table")
    s = data["scenario"]
    _check_keys(
        source, s,
        {"name", "duration", "initial_attitude", "filter", "metric_window", "step", "sinusoid",
         "disturbance", "load", "description"},
        "scenario",
    )
    for req in ("name", "duration"):
        if req not in s:
            raise ScenarioError(f"{source}: missing key scenario.{req}")
    name = s["name"]
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}", name):
        raise ScenarioError(
            f"{source}: scenario.name = {name!r}: must be 1-64 letters, digits, '_', '.', '-' "
            "(it names output files)"
        )
    duration = _num(source, "scenario.duration", s["duration"])
    if duration <= 0:
        raise ScenarioError(f"{source}: scenario.duration = {duration!r}: must be > 0")
    eta0 = _vec(source, "scenario.initial_attitude", s.get("initial_attitude", [0, 0, 0]))
    for i in (0, 2):  # pitch: (-90, 90), refused with the design (run.validate_scenario)
        _bounded(source, f"scenario.initial_attitude[{i}]", eta0[i], -MAX_ANGLE_DEG,
                 MAX_ANGLE_DEG, "deg")
    filt = s.get("filter", True)
    if not isinstance(filt, bool):
        raise ScenarioError(f"{source}: scenario.filter = {filt!r}: must be true or false")
    window = None
    if "metric_window" in s:
        w = s["metric_window"]
        if not isinstance(w, list) or len(w) != 2:
            raise ScenarioError(f"{source}: scenario.metric_window = {w!r}: must be [t_i, t_f]")
        window = (_num(source, "metric_window[0]", w[0]), _num(source, "metric_window[1]", w[1]))
        if not 0 <= window[0] < window[1] <= duration:
            raise ScenarioError(
                f"{source}: scenario.metric_window = {w!r}: need 0 <= t_i < t_f <= duration"
            )
    steps = []
    for i, st in enumerate(s.get("step", [])):
        where = f"scenario.step[{i}]"
        _check_keys(source, st, {"time", "axis", "value"}, where)
        t = _bounded(source, f"{where}.time", _num(source, f"{where}.time", st.get("time")),
                     0.0, duration, "s", "the scenario's [0, duration]")
        steps.append(Step(t, _axis(source, f"{where}.axis", st.get("axis")),
                          _angle(source, f"{where}.value", st.get("value"))))
    sins = []
    for i, sn in enumerate(s.get("sinusoid", [])):
        where = f"scenario.sinusoid[{i}]"
        _check_keys(source, sn, {"axis", "amplitude", "frequency", "phase", "offset"}, where)
        f = _num(source, f"{where}.frequency", sn.get("frequency"))
        if f < 0:
            raise ScenarioError(f"{source}: {where}.frequency = {f:g}: must be >= 0 Hz")
        sins.append(Sinusoid(_axis(source, f"{where}.axis", sn.get("axis")),
                             _angle(source, f"{where}.amplitude", sn.get("amplitude")), f,
                             _num(source, f"{where}.phase", sn.get("phase", 0.0)) * DEG,
                             _angle(source, f"{where}.offset", sn.get("offset", 0.0))))
    dists = []
    for i, d in enumerate(s.get("disturbance", [])):
        where = f"scenario.disturbance[{i}]"
        _check_keys(source, d, {"start", "stop", "torque"}, where)
        start = _bounded(source, f"{where}.start", _num(source, f"{where}.start",
                                                         d.get("start", 0.0)),
                         0.0, duration, "s", "the scenario's [0, duration]")
        stop = _num(source, f"{where}.stop", d["stop"]) if "stop" in d else math.inf
        if stop < start:
            raise ScenarioError(f"{source}: {where}.stop = {stop:g}: must be >= its start "
                                f"({start:g} s)")
        torque = _vec(source, f"{where}.torque", d.get("torque"))
        for k, x in enumerate(torque):
            _bounded(source, f"{where}.torque[{k}]", x, -MAX_TORQUE, MAX_TORQUE, "N m")
        dists.append(Disturbance(start, torque, stop))
    load = None
    if "load" in s:
        ld = s["load"]
        _check_keys(source, ld, {"mass", "position"}, "scenario.load")
        mass = _bounded(source, "scenario.load.mass", _num(source, "scenario.load.mass",
                                                           ld.get("mass")),
                        0.0, MAX_LOAD_MASS, "kg")
        pos = _vec(source, "scenario.load.position", ld.get("position"))
        for k, x in enumerate(pos):
            _bounded(source, f"scenario.load.position[{k}]", x, -MAX_LOAD_ARM, MAX_LOAD_ARM, "m")
        load = Load(mass, pos)
    return Scenario(
        name=name, duration=duration, initial_attitude=tuple(x * DEG for x in eta0),  # type: ignore[arg-type]
        steps=tuple(steps), sinusoids=tuple(sins), disturbances=tuple(dists), load=load,
        filter=filt, metric_window=window, description=str(s.get("description", source)),
    )


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario TOML file."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read scenario file: {exc.strerror}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: not valid TOML: {exc}") from exc
    return scenario_from_dict(data, source=str(p))


def get_scenario(name_or_path: str) -> Scenario:
    """A built-in scenario by name, or a TOML file by path."""
    if name_or_path in BUILTIN:
        return BUILTIN[name_or_path]()
    if name_or_path.endswith(".toml") or Path(name_or_path).exists():
        return load_scenario(name_or_path)
    raise ScenarioError(
        f"unknown scenario {name_or_path!r}: built-ins are {', '.join(BUILTIN)}, "
        "or give a path to a .toml file"
    )
