"""PX4 module generator: wraps the float32 controller core in a PX4 work-queue module.

:func:`render_px4` returns the files of one PX4 module directory, keyed by relative path
``px4/<module.name>/<file>``:

* ``CMakeLists.txt``: ``px4_add_module`` (sources, ``MODULE_CONFIG module.yaml``);
* ``Kconfig``: the ``MODULES_<NAME>`` board option;
* ``module.yaml``: one PX4 parameter per element of :data:`designer.law.PARAMS`, plus the
  module's own parameters (enable, stale-input timeout);
* ``<Name>.hpp`` / ``<Name>.cpp``: the module class (``ModuleBase`` + ``ModuleParams`` +
  ``px4::ScheduledWorkItem`` on ``wq:rate_ctrl``);
* ``<prefix>_f32.h`` / ``<prefix>_f32.c``: a copy of the generated core (from
  :func:`designer.codegen.c_core.render_c`), unless ``include_core=False``.

Two PX4 module APIs are supported (``api``):

* ``"main"`` (default): the non-template ``ModuleBase`` with a per-module
  ``ModuleBase::Descriptor`` (PX4 pull request #26476, on ``main`` since February 2026);
* ``"v1.16"``: ``class X : public ModuleBase<X>`` (CRTP), PX4 up to and including v1.16.

:func:`detect_api` tells them apart from a PX4 tree's ``module.h``.  ``external=False``
(the in-tree layout) adds ``px4/<module.name>.px4board``, the board-configuration line.

Every name that reaches C++/CMake/YAML comes from the design and is checked here against the
identifier rules again (the design loader checks them too), so nothing can be injected into the
generated sources.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path, PurePath
from typing import Any

from designer.codegen.c_core import render_c
from designer.codegen.render import GENERATOR_VERSION, environment, preamble
from designer.design import Design
from designer.geometry import quad_x
from designer.law import PARAMS, observer_motor_lag, params_vector
from designer.parameters import CTSMBAADC_PARAMS, STALE_TIMEOUT_RANGE, Param

APIS = ("main", "v1.16")
DEFAULT_API = "main"  # the ModuleBase of current PX4 main
LAYOUTS = ("external", "in-tree")  # EXTERNAL_MODULES_LOCATION, or PX4's own src/modules

# Where a PX4-Autopilot tree declares ModuleBase (read by detect_api).
MODULE_H = "platforms/common/include/px4_platform_common/module.h"

PARAM_NAME_MAX = 16  # PX4 parameter names: at most 16 characters

# Units accepted by PX4's validation/module_schema.yaml (the subset this generator uses).
PX4_UNITS = frozenset({"s", "rad/s", "rad/s^2", "kg m^2", "Nm", "Hz"})

_NAME_RE = re.compile(r"[a-z][a-z0-9_]{0,39}")
_C_PREFIX_RE = re.compile(r"[a-z][a-z0-9_]{0,15}")
_PARAM_PREFIX_RE = re.compile(r"[A-Z][A-Z0-9]{0,4}")
_PARAM_NAME_RE = re.compile(r"[A-Z][A-Z0-9_]*")

_AXIS_WORDS = ("roll", "pitch", "yaw")


# The PX4 presentation of each PARAMS block (name stem, suffixes, descriptions, unit, range,
# decimals) is its row of the one parameter table, designer.parameters (looked up when
# called, so a test may replace it).
TABLE: tuple[Param, ...] = CTSMBAADC_PARAMS

_ELEMENT_WORDS: dict[str, tuple[str, ...]] = {
    "_R": _AXIS_WORDS,
    "1": ("1", "2", "3"),
    "XX": ("xx", "yy", "zz"),
}


@dataclass(frozen=True)
class Px4Param:
    """One PX4 parameter of the generated module."""

    name: str  # full PX4 name, e.g. CTSM_K1_R
    member: str  # C++ member holding it, e.g. _param_ctsm_k1_r
    cpp_type: str  # ParamFloat / ParamInt / ParamBool
    yaml_type: str  # float / int32 / boolean
    default: float | int
    short: str
    long: str
    unit: str | None
    min: float | int | None
    max: float | int | None
    decimal: int | None
    increment: float | None
    field: str | None  # C expression of the core params field, e.g. k1[0]; None: module param


# ----------------------------------------------------------------------------- helpers


def class_name(module_name: str) -> str:
    """CamelCase C++ class name of a module name: ``ctsm_att_control`` -> ``CtsmAttControl``."""
    _check(_NAME_RE, module_name, "module.name")
    return "".join(part[:1].upper() + part[1:] for part in module_name.split("_") if part)


def _check(pattern: re.Pattern[str], value: str, what: str) -> str:
    if not isinstance(value, str) or not pattern.fullmatch(value):
        raise ValueError(f"{what} = {value!r}: not a safe identifier for the PX4 module")
    return value


def yaml_float(value: float) -> str:
    """A float literal that YAML 1.1 (PyYAML, used by PX4's generators) reads as a float."""
    if not math.isfinite(value):
        raise ValueError(f"{value!r}: PX4 parameter values must be finite")
    text = repr(float(value))
    if "e" in text or "E" in text:
        mantissa, exponent = text.lower().split("e")
        if "." not in mantissa:
            mantissa += ".0"
        sign = "-" if exponent.startswith("-") else "+"
        text = f"{mantissa}e{sign}{exponent.lstrip('+-').zfill(2)}"
    return text


def _decimals_for(value: float, minimum: int) -> int:
    """Displayed decimals: at least ``minimum`` and enough to show ``value`` (at most 7)."""
    for d in range(minimum, 8):
        if math.isclose(round(value, d), value, rel_tol=1e-9, abs_tol=0.0):
            return d
    return 7


def px4_params(design: Design) -> list[Px4Param]:
    """The PX4 parameters of a design's module, in module.yaml order.

    Raises ValueError for a name longer than 16 characters, a duplicate name, or a design
    value outside the parameter's PX4 range.
    """
    prefix = _check(_PARAM_PREFIX_RE, design.module.param_prefix, "module.param_prefix")
    blocks = [name for name, _, _ in PARAMS.blocks]
    if blocks != [p.name for p in TABLE]:
        raise ValueError(
            f"designer.law.PARAMS blocks {blocks} do not match the parameter table "
            f"{[p.name for p in TABLE]}: update designer/parameters.py"
        )
    values = params_vector(design)
    out: list[Px4Param] = []
    off = 0
    for meta in TABLE:
        size = meta.size
        if len(meta.suffixes) != size:
            raise ValueError(f"PARAMS block {meta.name} has {size} elements, suffixes "
                             f"{meta.suffixes}")
        words = _ELEMENT_WORDS.get(meta.suffixes[0], ("",) * size)
        for i, suffix in enumerate(meta.suffixes):
            value = values[off + i]
            name = f"{prefix}_{meta.px4}{suffix}"
            if not meta.lo <= value <= meta.hi:
                key = meta.keys()[i]
                raise ValueError(
                    f"{design.source}: {key} = {value!r}: outside [{meta.lo!r}, {meta.hi!r}],"
                    f" the range of its PX4 parameter {name} (module.yaml); bring it into that "
                    "range"
                )
            field = f"{meta.name}[{i}]" if size > 1 else meta.name
            out.append(
                Px4Param(
                    name=name,
                    member="_param_" + name.lower(),
                    cpp_type="ParamFloat",
                    yaml_type="float",
                    default=value,
                    short=meta.title.replace("{i}", words[i]),
                    long=meta.long,
                    unit=meta.unit,
                    min=meta.lo,
                    max=meta.hi,
                    decimal=_decimals_for(value, meta.decimal),
                    increment=meta.increment,
                    field=field,
                )
            )
        off += size
    out.append(
        Px4Param(
            name=f"{prefix}_EN",
            member=f"_param_{prefix.lower()}_en",
            cpp_type="ParamBool",
            yaml_type="boolean",
            default=1,
            short=f"Enable {design.module.name}",
            long="If disabled the module publishes nothing (another controller may own "
            "vehicle_torque_setpoint and vehicle_thrust_setpoint) and keeps its state reset.",
            unit=None, min=None, max=None, decimal=None, increment=None, field=None,
        )
    )
    out.append(
        Px4Param(
            name=f"{prefix}_STALE_TMO",
            member=f"_param_{prefix.lower()}_stale_tmo",
            cpp_type="ParamFloat",
            yaml_type="float",
            default=design.loop.stale_timeout,
            short="Stale input timeout",
            long="If vehicle_attitude or vehicle_attitude_setpoint is older than this, or no "
            "vehicle_angular_velocity sample arrived for this long, the module publishes zero "
            "torque and resets the controller.",
            unit="s", min=STALE_TIMEOUT_RANGE[0], max=STALE_TIMEOUT_RANGE[1],
            decimal=_decimals_for(design.loop.stale_timeout, 3), increment=None, field=None,
        )
    )
    for p in out:
        _check(_PARAM_NAME_RE, p.name, "parameter name")
        if len(p.name) > PARAM_NAME_MAX:
            raise ValueError(
                f"PX4 parameter name {p.name} has {len(p.name)} characters; PX4 allows at most "
                f"{PARAM_NAME_MAX} (shorten module.param_prefix = {prefix!r})"
            )
        if p.unit is not None and p.unit not in PX4_UNITS:
            raise ValueError(f"{p.name}: unit {p.unit!r} is not a PX4 unit")
        if p.min is not None and not p.min <= p.default <= (p.max if p.max is not None
                                                            else math.inf):
            raise ValueError(f"{p.name}: default {p.default!r} outside [{p.min!r}, {p.max!r}]")
    names = [p.name for p in out]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"duplicate PX4 parameter names: {', '.join(dupes)}")
    return out


def source_name(design: Design) -> str:
    """The design source as printed in the preambles: its file name only (as the C core
    generator prints it), so the output does not depend on the directory of the design."""
    src = design.source.replace("\n", " ").replace("\r", " ")
    return src if src.startswith("<") else PurePath(src).name


def _core_files(design: Design) -> dict[str, str]:
    """``<prefix>_f32.h`` and ``.c`` from the C core generator, by file name."""
    rendered: Any = render_c(design)
    base = f"{design.module.c_prefix}_f32"
    wanted = {f"{base}.h", f"{base}.c"}
    found: dict[str, str] = {}
    for path, text in dict(rendered).items():
        fname = str(path).replace("\\", "/").rsplit("/", 1)[-1]
        if fname in wanted:
            found[fname] = text
    missing = sorted(wanted - set(found))
    if missing:
        raise RuntimeError(f"render_c(design) did not produce {', '.join(missing)}")
    return dict(sorted(found.items()))


class Px4TreeError(ValueError):
    """A ``--px4-tree`` that is not a PX4-Autopilot checkout, or whose API is unclear."""


_COMMENT_RE = re.compile(r"/\*.*?\*/|//[^\n]*", re.S)
_TEMPLATE_BASE_RE = re.compile(
    r"template\s*<\s*(?:class|typename)\s+\w+\s*>\s*class\s+ModuleBase\b")
_DESCRIPTOR_RE = re.compile(r"\bclass\s+ModuleBase\s*\{.*?\bstruct\s+Descriptor\b", re.S)


def detect_api(tree: str | Path) -> str:
    """The module API (``"main"`` or ``"v1.16"``) of the PX4 tree at ``tree``, read from
    its ``platforms/common/include/px4_platform_common/module.h``.

    ``"main"``: a non-template ``class ModuleBase`` with a nested ``struct Descriptor``;
    ``"v1.16"``: ``template<class T> class ModuleBase``.  Comments are ignored (current
    main mentions ``ModuleBase<T>`` in one).  Raises :class:`Px4TreeError`.
    """
    root = Path(tree)
    header = root / MODULE_H
    if not root.is_dir():
        raise Px4TreeError(f"--px4-tree {root}: no such directory")
    if not header.is_file():
        raise Px4TreeError(
            f"--px4-tree {root}: not a PX4-Autopilot tree (no {MODULE_H}); pass the root of "
            "a PX4-Autopilot checkout, or --px4-api main|v1.16"
        )
    code = _COMMENT_RE.sub(" ", header.read_text(encoding="utf-8", errors="replace"))
    template = _TEMPLATE_BASE_RE.search(code) is not None
    descriptor = _DESCRIPTOR_RE.search(code) is not None
    if template == descriptor:
        raise Px4TreeError(
            f"{header}: cannot tell the ModuleBase API (template ModuleBase<T>: {template}, "
            f"ModuleBase::Descriptor: {descriptor}); pass --px4-api main or v1.16"
        )
    return "v1.16" if template else "main"


@dataclass(frozen=True)
class _Bound:
    """A module.yaml range the module enforces at parameter update (PX4 does not)."""

    name: str
    member: str
    min: str  # C float literal
    max: str


def _bounds(params: list[Px4Param]) -> list[_Bound]:
    out = []
    for p in params:
        if p.min is None:
            continue
        if p.max is None:  # pragma: no cover - every ranged parameter has both bounds
            raise ValueError(f"{p.name}: a minimum without a maximum")
        out.append(_Bound(p.name, p.member, _c_float(p.min), _c_float(p.max)))
    return out


def _rotor_shape(design: Design) -> list[dict[str, str]]:
    """The design's X quad (designer.geometry.quad_x, PX4 rotor order) as the module compares
    it with CA_ROTORn_PX/PY/KM/CT: positions in units of the mean arm component, moment and
    thrust coefficients in units of their mean magnitude (the allocator normalises each axis,
    so only this shape matters)."""
    rotors = quad_x(design.vehicle)
    arm = sum(abs(r.px) + abs(r.py) for r in rotors) / (2 * len(rotors))
    km = sum(abs(r.km) for r in rotors) / len(rotors)
    ct = sum(abs(r.ct) for r in rotors) / len(rotors)
    if not (arm > 0 and km > 0 and ct > 0):
        raise ValueError("vehicle: arm_length, yaw_moment_coefficient and max_motor_thrust "
                         "must be > 0 for the allocator geometry check")
    return [
        {"px": _c_float(r.px / arm), "py": _c_float(r.py / arm), "km": _c_float(r.km / km),
         "ct": _c_float(r.ct / ct)}
        for r in rotors
    ]


def board_config(design: Design) -> str:
    """Body of ``px4/<module.name>.px4board``: the line that enables the module in a PX4
    board configuration (in-tree layout), with how to use it."""
    name = _check(_NAME_RE, design.module.name, "module.name")
    return (
        f"# In-tree build of {name}: copy px4/{name}/ to PX4-Autopilot/src/modules/{name}/\n"
        "# (src/modules/Kconfig picks up its Kconfig) and append the line below to the board\n"
        "# configuration, e.g. boards/px4/sitl/default.px4board or\n"
        "# boards/px4/fmu-v6x/default.px4board. Keep CONFIG_MODULES_MC_ATT_CONTROL and\n"
        "# CONFIG_MODULES_MC_RATE_CONTROL: PX4 main needs them to build and boot; replace them\n"
        f"# at run time (docs/px4.md).\nCONFIG_MODULES_{name.upper()}=y\n"
    )


# ----------------------------------------------------------------------------- render


def _observer_motor_text(design: Design) -> str:
    """What ``status`` adds after the observer's torque source: the motor model it goes through
    (observer.torque_input = "motors"), or nothing."""
    tau = observer_motor_lag(design)
    return f", through the motor model ({tau * 1000.0:g} ms)" if tau > 0.0 else ""


def render_px4(
    design: Design,
    api: str = DEFAULT_API,
    *,
    include_core: bool = True,
    external: bool = True,
) -> dict[str, str]:
    """Files of the PX4 module, ``{"px4/<module.name>/<file>": text}``, byte-deterministic.

    ``api``: ``"main"`` (non-template ``ModuleBase`` with ``Descriptor``, current PX4) or
    ``"v1.16"`` (``ModuleBase<T>``, PX4 <= v1.16).  ``include_core``: also place the generated
    float32 core (``<prefix>_f32.{h,c}``, from :func:`designer.codegen.c_core.render_c`) in
    the module directory; RuntimeError if that generator is unavailable.  ``external``: mark
    the module ``EXTERNAL`` in ``px4_add_module`` (for ``EXTERNAL_MODULES_LOCATION`` builds);
    False is the in-tree layout (the directory goes into PX4's ``src/modules``) and adds
    ``px4/<module.name>.px4board`` (:func:`board_config`).
    """
    if api not in APIS:
        raise ValueError(f"api = {api!r}: must be one of {', '.join(repr(a) for a in APIS)}")
    name = _check(_NAME_RE, design.module.name, "module.name")
    c_prefix = _check(_C_PREFIX_RE, design.module.c_prefix, "module.c_prefix")
    param_prefix = _check(_PARAM_PREFIX_RE, design.module.param_prefix, "module.param_prefix")
    cls = class_name(name)
    core = f"{c_prefix}_f32"
    params = px4_params(design)
    source = source_name(design)
    digest = design.digest()

    ctx: dict[str, Any] = {
        "api": api,
        "name": name,
        "NAME": name.upper(),
        "cls": cls,
        "core": core,
        "CORE": core.upper(),
        "param_prefix": param_prefix,
        "params": params,
        "core_params": [p for p in params if p.field is not None],
        "en": next(p for p in params if p.name == f"{param_prefix}_EN"),
        "stale": next(p for p in params if p.name == f"{param_prefix}_STALE_TMO"),
        "bounds": _bounds(params),
        "authority": "/".join(p.name for p in params
                              if (p.field or "").startswith("torque_authority")),
        "rotors": _rotor_shape(design),
        "nominal_dt": _c_float(design.dt),
        "rate_hz": design.loop.rate_hz,
        "observer_motor": _observer_motor_text(design),
        "external": external,
        "generator_version": GENERATOR_VERSION,
        "digest": digest,
        "yaml_float": yaml_float,
        "yaml_str": lambda s: json.dumps(s, ensure_ascii=True),
    }
    env = environment()
    hash_comment = preamble(source, digest, "#")
    cpp_comment = preamble(source, digest, "//")
    files = {
        "CMakeLists.txt": hash_comment + env.get_template("px4/CMakeLists.txt.j2").render(ctx),
        "Kconfig": hash_comment + env.get_template("px4/Kconfig.j2").render(ctx),
        "module.yaml": hash_comment + env.get_template("px4/module.yaml.j2").render(ctx),
        f"{cls}.hpp": cpp_comment + env.get_template("px4/module.hpp.j2").render(ctx),
        f"{cls}.cpp": cpp_comment + env.get_template("px4/module.cpp.j2").render(ctx),
    }
    if include_core:
        files.update(_core_files(design))
    out = {f"px4/{name}/{fname}": text for fname, text in sorted(files.items())}
    if not external:
        out[f"px4/{name}.px4board"] = hash_comment + board_config(design)
    return out


def _c_float(value: float) -> str:
    """A C float literal (``f`` suffix) that round-trips the value's float32 rounding."""
    if not math.isfinite(value):
        raise ValueError(f"{value!r}: not a finite C literal")
    text = repr(float(value))
    if "." not in text and "e" not in text:
        text += ".0"
    return text + "f"
