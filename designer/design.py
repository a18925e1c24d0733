"""Design file: schema, loading and validation, and the paper's default design.

A design is read from TOML with :mod:`tomllib`.  Loading checks *structure*: every key is
known, every required key is present, every value has the right type and shape and is finite,
and names used as identifiers are safe.  Physical and stability rules (positive inertia,
Lemma 1, Hurwitz, ...) are *checks* (:mod:`designer.analysis`), so that a bad gain is
reported with its fix instead of refusing the file.

Every loading error is a :class:`DesignError` whose message names the file, the key, the value
and the rule.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import math
import re
import sys
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from designer.parameters import (
    CTSMBAADC_PARAMS,
    FRAME_BOUNDS,
    STALE_TIMEOUT_RANGE,
    Param,
    out_of_range,
)

AXES = ("roll", "pitch", "yaw")

# The top-level key ``law``: a law's registry name or a ``.py`` file (designer.laws.loading
# resolves it); missing, the paper's law.  A law's own rows are the table named after it.
LAW_KEY = "law"
DEFAULT_LAW = "ctsmbaadc"
LAW_NAME_RULE = (r"[a-z][a-z0-9_]{0,15}", "lower-case identifier of at most 16 characters")
# What the loader is told of the laws (designer.laws.loading.law_tables): each law's name and
# its parameter table; the rows whose design key is ``<name>.<row>`` are its section's keys.
LawTables = Mapping[str, Sequence[Param]]
LawValues = tuple[tuple[str, tuple[float, ...]], ...]


class DesignError(ValueError):
    """A design file that cannot be used; the message names file, key, value and rule."""


# ----------------------------------------------------------------------------- schema


@dataclass(frozen=True)
class Vehicle:
    """Rigid body and actuators (paper Section IV.A)."""

    mass: float = 1.636  # kg
    arm_length: float = 0.225  # m, centre to motor
    inertia: tuple[float, float, float] = (0.0232, 0.0249, 0.0342)  # Jxx, Jyy, Jzz, kg m^2
    max_motor_thrust: float = 8.0  # N per motor
    yaw_moment_coefficient: float = 0.016  # m, reaction torque per unit thrust
    torque_max: tuple[float, float, float] = (1.2, 1.2, 0.25)  # N m per axis, saturation
    # s, first-order lag from motor command to thrust (not in the paper: a typical ESC and
    # motor; PX4's SIH quad has 0.05)
    motor_time_constant: float = 0.02


@dataclass(frozen=True)
class Controller:
    """HCNTSMC sliding manifold and reaching law (eqs. 8-12, Table I)."""

    k1: tuple[float, float, float] = (40.0, 30.0, 30.0)  # multiplies sig^alpha1(e)
    k2: tuple[float, float, float] = (23.0, 16.5, 16.5)  # multiplies sig^alpha2(rho)
    alpha1: float = 0.5385
    alpha2: float = 0.70
    nu: float = 0.001  # reaching gain
    mu: float = 0.1  # reaching damping
    un_max: float = 20.0  # rad/s^2, clamp on the reaching state u_n
    reaching_update: str = "implicit"  # "implicit" (Acary-Brogliato) or "explicit" Euler
    # [eps_e (rad), eps_r (rad/s)]: sig^alpha linear below eps (bounded slope, noise-robust
    # variant, docs/derivation.md); 0 = the paper's law
    linear_zone: tuple[float, float] = (0.0, 0.0)
    # [roll, pitch, yaw] Hz: first-order low-pass on the applied torque (PX4's
    # MC_YAW_TQ_CUTOFF is 2 Hz on yaw); 0 = none, the paper's law
    torque_cutoff: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # [roll, pitch, yaw]: the rate in the manifold and the law (eqs. 8, 9, 11): "gyro" (the
    # measured eta', the paper) or "observer" (the observer's estimate gamma0 of eta', eq. 5)
    rate_source: tuple[str, str, str] = ("gyro", "gyro", "gyro")
    # [roll, pitch, yaw]: feedback of the low-passed rate-error derivative (PX4's rate D):
    # u gets -J rate_d r' (r' = d/dt of the rate error through a first-order low-pass at
    # rate_d_cutoff); dimensionless, 0 = none, the paper's law
    rate_d: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rate_d_cutoff: float = 30.0  # Hz, the D term's low-pass (PX4 IMU_DGYRO_CUTOFF: 30)


@dataclass(frozen=True)
class Observer:
    """Finite-time disturbance observer (eq. 5, Table I)."""

    rho: tuple[float, float, float] = (2.0, 4.5, 2.0)  # rho1, rho2, rho3
    # bound on |d''|, rad/s^4: one for every axis, or [roll, pitch, yaw]
    L: float | tuple[float, float, float] = 1.2
    # torque the observer's model is fed: "applied" (the paper) or "motors" (the applied
    # torque through a first-order model of vehicle.motor_time_constant, so the motor lag is
    # not learnt as a disturbance)
    torque_input: str = "applied"

    @property
    def L_axes(self) -> tuple[float, float, float]:
        """L per axis (roll, pitch, yaw): the one number three times, or the array."""
        if isinstance(self.L, tuple):
            return self.L
        return (self.L, self.L, self.L)


@dataclass(frozen=True)
class Loop:
    """Sampling and failsafes of the discrete-time controller."""

    rate_hz: float = 400.0  # nominal loop rate
    dt_min: float = 0.0005  # s, dt clamp
    dt_max: float = 0.02  # s, dt clamp
    stale_timeout: float = 0.1  # s, inputs older than this -> zero torque and reset
    gyro_max: float = 34.9  # rad/s (2000 deg/s, the usual gyro range): larger is implausible


@dataclass(frozen=True)
class Setpoint:
    """Second-order reference filter that yields eta_d, eta_d', eta_d''."""

    omega: float = 12.0  # rad/s natural frequency
    zeta: float = 1.0  # damping ratio


@dataclass(frozen=True)
class Module:
    """Names used in the generated C and PX4 module."""

    name: str = "ctsm_att_control"  # PX4 module (and directory) name
    c_prefix: str = "ctsm"  # prefix of every exported C symbol
    param_prefix: str = "CTSM"  # PX4 parameter prefix


@dataclass(frozen=True)
class Design:
    """A complete controller design."""

    vehicle: Vehicle = field(default_factory=Vehicle)
    controller: Controller = field(default_factory=Controller)
    observer: Observer = field(default_factory=Observer)
    loop: Loop = field(default_factory=Loop)
    setpoint: Setpoint = field(default_factory=Setpoint)
    module: Module = field(default_factory=Module)
    # the law: a registry name, or a .py file relative to the design file's folder
    law: str = DEFAULT_LAW
    # the law sections' values, ((design key, values per element), ...) sorted by key
    law_values: LawValues = ()
    source: str = field(default="<built-in>", compare=False)

    @property
    def dt(self) -> float:
        return 1.0 / self.loop.rate_hz

    def law_value(self, key: str) -> tuple[float, ...] | None:
        """The value a law section gives the row of design key ``key`` (``bssmc.omega``), or
        None when the file leaves it to the law."""
        for k, v in self.law_values:
            if k == key:
                return v
        return None

    def to_dict(self) -> dict[str, Any]:
        """The content (not ``source``); ``law`` and ``law_values`` only where they are not
        the defaults, so that a design of the paper's law keeps its digest."""
        d = asdict(self)
        d.pop("source")
        if d["law"] == DEFAULT_LAW:
            d.pop("law")
        if self.law_values:
            d["law_values"] = {k: list(v) for k, v in self.law_values}
        else:
            d.pop("law_values")
        return d

    def digest(self) -> str:
        """Short hash of the design's content (not of its file's formatting)."""
        return content_digest(self.to_dict())


def content_digest(content: dict) -> str:
    """Short hash of a design's content dict (:meth:`Design.to_dict`, or a part of it)."""
    blob = json.dumps(content, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


SECTIONS: dict[str, type] = {
    "vehicle": Vehicle,
    "controller": Controller,
    "observer": Observer,
    "loop": Loop,
    "setpoint": Setpoint,
    "module": Module,
}

# Value rules checked at load time (structure, not stability).
_CHOICES = {("controller", "reaching_update"): ("implicit", "explicit"),
            ("observer", "torque_input"): ("applied", "motors")}
# Keys that are one number for every axis, or an array of 3 (roll, pitch, yaw).
_NUMBER_OR_AXES = {("observer", "L")}
# The same, per element of an array.
_ELEMENT_CHOICES = {("controller", "rate_source"): ("gyro", "observer")}
_NAME_RULES = {
    ("module", "name"): (r"[a-z][a-z0-9_]{0,39}", "lower-case C identifier, at most 40 chars"),
    ("module", "c_prefix"): (r"[a-z][a-z0-9_]{0,15}", "lower-case C identifier, at most 16 chars"),
    ("module", "param_prefix"): (r"[A-Z][A-Z0-9]{0,4}", "1-5 upper-case letters/digits"),
}
# Keys that may be left out (files written before they existed); the default is then used.
OPTIONAL_KEYS = {("loop", "gyro_max"), ("vehicle", "motor_time_constant"),
                 ("controller", "linear_zone"), ("controller", "torque_cutoff"),
                 ("controller", "rate_source"), ("controller", "rate_d"),
                 ("controller", "rate_d_cutoff"), ("observer", "torque_input")}
# Keys whose every element must be >= 0 (0 switches the feature off), and what 0 means.
_NONNEGATIVE_AT_LOAD = {("controller", "linear_zone"): "no linear zone",
                        ("controller", "torque_cutoff"): "no output low-pass",
                        ("controller", "rate_d"): "no D term"}
# Resource bounds on the loop rate: every check simulates at most CHECK_HORIZON_S seconds at
# the loop rate (designer.analysis.observer.HORIZON) and measures over the last second.
MIN_RATE_HZ = 10.0
MAX_RATE_HZ = 100_000.0
CHECK_HORIZON_S = 10.0
_POSITIVE_AT_LOAD = {
    ("vehicle", "motor_time_constant"),
    ("loop", "gyro_max"),
    ("loop", "rate_hz"),
    ("loop", "dt_min"),
    ("loop", "dt_max"),
    ("loop", "stale_timeout"),
    ("setpoint", "omega"),
    ("setpoint", "zeta"),
    ("controller", "rate_d_cutoff"),
}


def default_design() -> Design:
    """The paper's design: Section IV.A vehicle and Table I gains."""
    return Design()


# ----------------------------------------------------------------------------- loading


def _fmt(value: Any) -> str:
    """A value as it reads in TOML (true, 1979-05-27, [1.0, 2.0], {a = 1}), shortened."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, int) and abs(value) > 10**20:
        return f"{str(value)[:12]}... ({len(str(abs(value)))} digits)"
    if isinstance(value, datetime.date | datetime.time):
        return value.isoformat()
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_fmt(v)}" for k, v in value.items()) + "}"
    return repr(value)


def _coerce(where: str, key: str, value: Any, default: Any) -> Any:
    """Convert one TOML value to the type of the schema default, or raise DesignError."""
    if isinstance(default, tuple):
        n = len(default)
        if not isinstance(value, list) or len(value) != n:
            kind = "strings" if all(isinstance(x, str) for x in default) else "numbers"
            raise DesignError(f"{where}: {key} = {_fmt(value)}: must be an array of {n} {kind}")
        return tuple(_coerce(where, f"{key}[{i}]", v, default[i]) for i, v in enumerate(value))
    if isinstance(default, str):
        if not isinstance(value, str):
            raise DesignError(f"{where}: {key} = {_fmt(value)}: must be a string")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise DesignError(f"{where}: {key} = {_fmt(value)}: must be a number")
        try:
            number = float(value)
        except OverflowError:  # an integer beyond the double range
            raise DesignError(f"{where}: {key} = {_fmt(value)}: must be finite (a double: "
                              f"|x| <= {sys.float_info.max:.4g})") from None
        if not math.isfinite(number):
            raise DesignError(f"{where}: {key} = {_fmt(value)}: must be finite")
        return number
    raise AssertionError(f"unsupported schema type for {key}")  # pragma: no cover


def law_spec_of(data: Mapping[str, Any], source: str = "<dict>") -> str:
    """The document's top-level ``law`` (:data:`DEFAULT_LAW` when missing), checked for shape
    only: a law's name or a ``.py`` path (which laws exist is designer.laws.loading's)."""
    if LAW_KEY not in data:
        return DEFAULT_LAW
    value = data[LAW_KEY]
    if isinstance(value, dict):
        raise DesignError(f"{source}: [{LAW_KEY}] is a table: law is a top-level key, "
                          'law = "NAME" or law = "path/to/law.py" before the first [section]')
    pattern, rule = LAW_NAME_RULE
    if not isinstance(value, str) or not (
            re.fullmatch(pattern, value) or (value.endswith(".py") and len(value) > 3)):
        raise DesignError(f"{source}: {LAW_KEY} = {_fmt(value)}: must be a law's name (a {rule}; "
                          "`designer laws` lists them) or the path of a .py file that defines "
                          "LAW, relative to the design file's folder")
    return value


def _law_section(source: str, sname: str, table: Any,
                 rows: Sequence[Param]) -> list[tuple[str, tuple[float, ...]]]:
    """The values of a law's section ``[sname]``: every key one of the law's own rows (design
    key ``<sname>.<row>``), one number for every element or an array of the row's size, each
    within the row's inclusive range."""
    if not isinstance(table, dict):
        raise DesignError(f"{source}: {sname} = {_fmt(table)}: must be a table [{sname}]")
    own = {p.design_key[len(sname) + 1:]: p for p in rows
           if p.value is None and p.design_key.startswith(f"{sname}.")}
    for key in table:
        if key not in own:
            allowed = ", ".join(own) if own else "none (the law has no rows of its own)"
            raise DesignError(f"{source}: unknown key {sname}.{key} = {_fmt(table[key])}: "
                              f"allowed keys in [{sname}] are {allowed}")
    out = []
    for key, value in table.items():
        p, full = own[key], f"{sname}.{key}"
        shape = "a number" + (f" or an array of {p.size} numbers" if p.size > 1 else "")
        if isinstance(value, list):
            if len(value) != p.size:
                raise DesignError(f"{source}: {full} = {_fmt(value)}: must be {shape}")
            keys = [f"{full}[{i}]" if p.size > 1 else full for i in range(p.size)]
            keyed = [(k, _coerce(source, k, v, 0.0), s)
                     for k, v, s in zip(keys, value, p.suffixes, strict=True)]
        else:
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise DesignError(f"{source}: {full} = {_fmt(value)}: must be {shape}")
            keyed = [(full, _coerce(source, full, value, 0.0), "" if p.size > 1 else
                      p.suffixes[0])]
        for k, x, suffix in keyed:
            if not p.lo <= x <= p.hi:
                raise DesignError(
                    f"{source}: {k} = {_fmt(x)}: must be >= {p.lo:g} and <= {p.hi:g}, the "
                    f"range of {p.doc} (what the law's C core and its PX4 parameter "
                    f"<PREFIX>_{p.px4}{suffix} accept)")
        vals = tuple(x for _, x, _ in keyed)
        out.append((full, vals if len(vals) == p.size else vals * p.size))
    return out


def design_from_dict(data: dict[str, Any], source: str = "<dict>",
                     laws: LawTables | None = None) -> Design:
    """Validate a parsed TOML document and build a Design (missing sections -> error).

    ``laws`` names the laws whose sections the document may hold (each law's parameter
    table, :func:`designer.laws.loading.law_tables`); without it a law section is unknown."""
    laws = dict(laws or {})
    clash = sorted(set(laws) & (set(SECTIONS) | {LAW_KEY}))
    if clash:
        raise ValueError(f"a law named {clash[0]!r} would clash with the design's own keys")
    spec = law_spec_of(data, source)
    unknown = sorted(set(data) - set(SECTIONS) - set(laws) - {LAW_KEY})
    if unknown:
        raise DesignError(
            f"{source}: unknown section [{unknown[0]}]: allowed sections are "
            + ", ".join(f"[{s}]" for s in SECTIONS)
            + (", and a law's own: " + ", ".join(f"[{s}]" for s in laws) if laws else "")
        )
    parts: dict[str, Any] = {}
    for sname, cls in SECTIONS.items():
        if sname not in data:
            raise DesignError(f"{source}: missing section [{sname}]: every section is required")
        table = data[sname]
        if not isinstance(table, dict):
            raise DesignError(f"{source}: {sname} = {_fmt(table)}: must be a table [{sname}]")
        defaults = cls()
        names = [f.name for f in fields(cls)]
        for key in table:
            if key not in names:
                hint = (" (law is a top-level key: put it before the first [section])"
                        if key == LAW_KEY else "")
                raise DesignError(
                    f"{source}: unknown key {sname}.{key} = {_fmt(table[key])}: "
                    f"allowed keys in [{sname}] are {', '.join(names)}{hint}"
                )
        values = {}
        for name in names:
            full = f"{sname}.{name}"
            if name not in table and (sname, name) in OPTIONAL_KEYS:
                values[name] = getattr(defaults, name)
                continue
            if name not in table:
                raise DesignError(f"{source}: missing key {full}: it is required")
            default = getattr(defaults, name)
            if (sname, name) in _NUMBER_OR_AXES:  # a number, or one per axis
                value = table[name]
                if isinstance(value, list):
                    default = (0.0, 0.0, 0.0)
                elif isinstance(value, bool) or not isinstance(value, int | float):
                    raise DesignError(f"{source}: {full} = {_fmt(value)}: must be a number or "
                                      "an array of 3 numbers [roll, pitch, yaw]")
            v = _coerce(source, full, table[name], default)
            if (sname, name) in _CHOICES and v not in _CHOICES[(sname, name)]:
                allowed = ", ".join(_fmt(c) for c in _CHOICES[(sname, name)])
                raise DesignError(f"{source}: {full} = {_fmt(v)}: must be one of {allowed}")
            if (sname, name) in _ELEMENT_CHOICES and not all(
                    x in _ELEMENT_CHOICES[(sname, name)] for x in v):
                allowed = ", ".join(_fmt(c) for c in _ELEMENT_CHOICES[(sname, name)])
                raise DesignError(f"{source}: {full} = {_fmt(list(v))}: every element must be "
                                  f"one of {allowed}")
            if (sname, name) in _NAME_RULES:
                pattern, rule = _NAME_RULES[(sname, name)]
                if not re.fullmatch(pattern, v):
                    raise DesignError(f"{source}: {full} = {_fmt(v)}: must be a {rule}")
            if (sname, name) in _NONNEGATIVE_AT_LOAD and not all(x >= 0.0 for x in v):
                raise DesignError(f"{source}: {full} = {_fmt(list(v))}: every element must be "
                                  f">= 0 (0: {_NONNEGATIVE_AT_LOAD[(sname, name)]})")
            if (sname, name) in _POSITIVE_AT_LOAD and not v > 0.0:
                raise DesignError(f"{source}: {full} = {_fmt(v)}: must be > 0")
            values[name] = v
        parts[sname] = cls(**values)
    law_values = [kv for sname, rows in laws.items() if sname in data
                  for kv in _law_section(source, sname, data[sname], rows)]
    built = Design(**parts, law=spec, law_values=tuple(sorted(law_values)), source=source)
    _within_parameter_ranges(built)
    loop = parts["loop"]
    if not MIN_RATE_HZ <= loop.rate_hz <= MAX_RATE_HZ:
        raise DesignError(
            f"{source}: loop.rate_hz = {_fmt(loop.rate_hz)}: must lie within "
            f"[{MIN_RATE_HZ:g}, {MAX_RATE_HZ:g}] Hz: the checks simulate "
            f"{CHECK_HORIZON_S:g} s at the loop rate (at most {CHECK_HORIZON_S * MAX_RATE_HZ:.0e} "
            "samples) and measure over its last second (PX4's IMU_GYRO_RATEMAX allows "
            "100-2000 Hz)"
        )
    if loop.dt_min > loop.dt_max:
        raise DesignError(
            f"{source}: loop.dt_min = {_fmt(loop.dt_min)}: must be <= loop.dt_max = "
            f"{_fmt(loop.dt_max)} (the clamp [dt_min, dt_max] on the measured sample interval)"
        )
    if not loop.dt_min <= 1.0 / loop.rate_hz <= loop.dt_max:
        raise DesignError(
            f"{source}: loop.rate_hz = {loop.rate_hz!r}: its period 1/rate_hz must lie within "
            f"[loop.dt_min, loop.dt_max] = [{loop.dt_min!r}, {loop.dt_max!r}]"
        )
    cut = parts["controller"].torque_cutoff
    if not all(f <= loop.rate_hz / 2.0 for f in cut):
        raise DesignError(
            f"{source}: controller.torque_cutoff = {_fmt(list(cut))}: every element must be "
            f"<= loop.rate_hz / 2 = {loop.rate_hz / 2.0:g} Hz (Nyquist; 0: no output low-pass)"
        )
    fd = parts["controller"].rate_d_cutoff
    if any(k > 0.0 for k in parts["controller"].rate_d) and not fd <= loop.rate_hz / 2.0:
        raise DesignError(
            f"{source}: controller.rate_d_cutoff = {_fmt(fd)}: must be "
            f"<= loop.rate_hz / 2 = {loop.rate_hz / 2.0:g} Hz (Nyquist) while controller.rate_d "
            "is on"
        )
    return built


def _within_parameter_ranges(design: Design) -> None:
    """Refuse a value above what the C core's P_init and its PX4 parameter accept (the one
    parameter table, designer.parameters): 1e300 is not a gain to check and then fail to
    generate.  A value below the range is the Positivity or Hurwitz check's FAIL (with its
    fix), or the generator's range error, not a load error."""
    source = design.source
    for key, value, px4_name, p in out_of_range(CTSMBAADC_PARAMS, design):
        section, name = p.design_key.split(".")
        if not isinstance(getattr(getattr(design, section), name), tuple):
            key = p.design_key  # one number in the file (observer.L), read per axis
        if value > p.hi:
            raise DesignError(
                f"{source}: {key} = {_fmt(value)}: must be <= {p.hi:g}, the largest value the "
                f"C core and its PX4 parameter <PREFIX>_{px4_name} accept (range "
                f"[{p.lo:g}, {p.hi:g}])"
            )
    for key, (hi_frame, unit) in FRAME_BOUNDS.items():
        section, name = key.split(".")
        value = getattr(getattr(design, section), name)
        if value > hi_frame:
            raise DesignError(
                f"{source}: {key} = {_fmt(value)}: must be <= {hi_frame:g} {unit} (a "
                "plausibility bound far above any quadrotor's)"
            )
    lo, hi = STALE_TIMEOUT_RANGE
    if design.loop.stale_timeout > hi:
        raise DesignError(
            f"{source}: loop.stale_timeout = {_fmt(design.loop.stale_timeout)}: must be <= "
            f"{hi:g} s, the largest value its PX4 parameter <PREFIX>_STALE_TMO accepts (range "
            f"[{lo:g}, {hi:g}] s)"
        )


def load_design(path: str | Path | None, laws: LawTables | None = None) -> Design:
    """Load a design file; ``None`` gives the built-in default.  ``laws``: as for
    :func:`design_from_dict` (designer.laws.loading.load passes every known law's table)."""
    if path is None:
        return default_design()
    return design_from_dict(read_design_data(path), source=str(Path(path)), laws=laws)


def read_design_data(path: str | Path) -> dict[str, Any]:
    """A design file parsed as TOML, not yet validated (DesignError if it cannot be read)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise DesignError(f"{p}: cannot read design file: {exc.strerror}") from exc
    if raw.startswith(b"\xef\xbb\xbf"):
        raise DesignError(f"{p}: starts with a UTF-8 byte-order mark, which TOML does not "
                          "allow: save the file as UTF-8 without BOM")
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise DesignError(f"{p}: not UTF-8 text: {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise DesignError(f"{p}: not valid TOML: {exc}") from exc
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise DesignError(f"{p}: not valid TOML: {exc}") from exc
    return data


# ----------------------------------------------------------------------------- writing

_COMMENTS: dict[str, dict[str, str]] = {
    "vehicle": {
        "_": "Rigid body and actuators (paper Section IV.A).",
        "mass": "kg",
        "arm_length": "m, centre of the frame to a motor",
        "inertia": "[Jxx, Jyy, Jzz] kg m^2, principal moments of inertia",
        "max_motor_thrust": "N, thrust of one motor at full command",
        "yaw_moment_coefficient": "m, rotor reaction torque per newton of thrust",
        "torque_max": "[roll, pitch, yaw] N m, torque saturation of the controller output",
        "motor_time_constant": "s, first-order lag from motor command to thrust (PX4 SIH: 0.05)",
    },
    "controller": {
        "_": "Sliding manifold s = e'' + k1 sig^alpha1(e) + k2 sig^alpha2(e') (eq. 8),\n"
        "# reaching law u_n' + mu u_n = -(nu + mu |u_n|) sign(s) (eq. 12), Table I.",
        "k1": "[roll, pitch, yaw] 1/s^2-like gain on sig^alpha1(e); Hurwitz: p^2 + k2 p + k1",
        "k2": "[roll, pitch, yaw] gain on sig^alpha2(e')",
        "alpha1": "exponent on e; Lemma 1: alpha1 = alpha2 / (2 - alpha2)",
        "alpha2": "exponent on e', 0 < alpha2 < 1",
        "nu": "rad/s^3, reaching gain (> 0)",
        "mu": "1/s, reaching damping (> 0)",
        "un_max": "rad/s^2, clamp on the reaching state u_n",
        "reaching_update": '"implicit" (Acary-Brogliato, no chattering) or "explicit" Euler',
        "linear_zone": "[eps_e rad, eps_r rad/s]: sig^alpha linear below eps (noise-robust); "
        "0 = the paper's law",
        "torque_cutoff": "[roll, pitch, yaw] Hz, first-order low-pass on the applied torque "
        "(PX4 MC_YAW_TQ_CUTOFF: 2 on yaw); 0 = none",
        "rate_source": '[roll, pitch, yaw] rate in the law: "gyro" (measured, the paper) or '
        '"observer" (its estimate gamma0)',
        "rate_d": "[roll, pitch, yaw] dimensionless, rate-error derivative feedback (phase lead "
        "like PX4's MC_*RATE_D); 0 = none",
        "rate_d_cutoff": "Hz, low-pass of that derivative (PX4 IMU_DGYRO_CUTOFF: 30)",
    },
    "observer": {
        "_": "Finite-time disturbance observer (eq. 5, Table I).",
        "rho": "[rho1, rho2, rho3] differentiator gains",
        "L": "rad/s^4, bound on |d''| (the Lipschitz constant of d'); one number, or [roll, "
        "pitch, yaw]",
        "torque_input": '"applied" (the paper) or "motors" (through a first-order model of '
        "vehicle.motor_time_constant)",
    },
    "loop": {
        "_": "Discrete-time loop and failsafes.",
        "rate_hz": "Hz, nominal controller rate (PX4 vehicle_angular_velocity rate)",
        "dt_min": "s, lower clamp on the measured sample interval",
        "dt_max": "s, upper clamp on the measured sample interval",
        "stale_timeout": "s, inputs older than this give zero torque and a reset",
        "gyro_max": "rad/s, largest plausible body rate (gyro range); beyond: rejected (EGYRO)",
    },
    "setpoint": {
        "_": "Second-order reference filter giving eta_d, eta_d', eta_d'' from the setpoint.",
        "omega": "rad/s, natural frequency",
        "zeta": "damping ratio",
    },
    "module": {
        "_": "Names in the generated code.",
        "name": "PX4 module name (lower-case C identifier)",
        "c_prefix": "prefix of every exported C symbol",
        "param_prefix": "PX4 parameter prefix (1-5 upper-case characters)",
    },
}


_TABLE_ROWS = {p.design_key: p for p in CTSMBAADC_PARAMS}


def key_comment(section: str, key: str) -> str:
    """The comment ``designer init`` writes after a key: its meaning, and for a key of the
    one parameter table (designer.parameters) that table's range, what the loader, the C
    core and the PX4 parameter accept."""
    text = _COMMENTS[section][key]
    row = _TABLE_ROWS.get(f"{section}.{key}")
    return text if row is None else f"{text}; within [{row.lo:g}, {row.hi:g}]"


def _toml_value(v: Any) -> str:
    if isinstance(v, tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(float(v))


def design_to_toml(design: Design, laws: LawTables | None = None) -> str:
    """Render a design as a commented TOML document that loads back to the same design (given
    the same law tables); the laws in ``laws`` get their section in full, the rows left to the
    law as comments (``designer init --law``)."""
    lines = [
        "# designer design file: CTSMBAADC quadrotor attitude controller.",
        "# Start from the paper's values (Mechali et al., Table I) and edit.",
        "# `designer check` validates the stability conditions of this file.",
        "",
    ]
    if design.law != DEFAULT_LAW:
        lines += [f"{LAW_KEY} = {json.dumps(design.law)}  # the law: a registered name "
                  "(`designer laws`) or a .py file, relative to this file's folder", ""]
    d = design.to_dict()
    for sname in SECTIONS:
        lines.append(f"# {_COMMENTS[sname]['_']}")
        lines.append(f"[{sname}]")
        for key, value in d[sname].items():
            lines.append(f"{key} = {_toml_value(value)}  # {key_comment(sname, key)}")
        lines.append("")
    return "\n".join(lines + _law_sections_toml(design, laws or {}))


def _law_sections_toml(design: Design, laws: LawTables) -> list[str]:
    """The law sections: every value the design sets, and each row of the laws in ``laws``
    that it leaves to the law as a comment."""
    lines: list[str] = []
    names = list(laws) + sorted({k.split(".")[0] for k, _ in design.law_values} - set(laws))
    for sname in names:
        rows = {p.design_key: p for p in laws.get(sname, ())
                if p.value is None and p.design_key.startswith(f"{sname}.")}
        given = {k: v for k, v in design.law_values if k.startswith(f"{sname}.")}
        keys = list(rows) + sorted(set(given) - set(rows))
        if not keys:
            continue
        lines += [f"# The parameters of the law {sname}; a row left out is the law's own "
                  "value (the equal-effort rule's for a rival).", f"[{sname}]"]
        for key in keys:
            p = rows.get(key)
            note = f"  # {p.doc}, within [{p.lo:g}, {p.hi:g}]" if p else ""
            if key in given:
                v = given[key]
                lines.append(f"{key.split('.', 1)[1]} = "
                             f"{_toml_value(v if len(v) > 1 else v[0])}{note}")
            else:
                lines.append(f"# {key.split('.', 1)[1]} = ...{note}")
        lines.append("")
    return lines
