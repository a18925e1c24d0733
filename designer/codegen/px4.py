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

**Any law** (:func:`render_law_px4`, issue 21): the same templates wrap the f32 core of a law
written through :class:`designer.laws.base.Law` (:mod:`designer.codegen.law_core`), its PX4
parameters being the core's parameter rows (:func:`designer.laws.frontend.core_params`).  What
only the paper's core offers is switched off by what the law's core reads: the yaw
feed-forward (``rate_ff``/``acc_ff`` on yaw, when the law's graph depends on them; the yaw
acceleration also needs ``J`` and ``torque_max`` rows for its clamp), the applied torque
(``torque_applied``, the paper's observer), the statuses ``EINCONSISTENT``/``ESTATE`` and its
reference filter.  Names are unique per law so that every module builds into one PX4 tree
(:func:`law_module_names`): module ``<law>_att_control`` (unless the design sets
``module.name``), C prefix :func:`designer.codegen.law_core.law_prefix`, PX4 parameter
prefix (:data:`PX4_PREFIXES` for the built-in laws, else ``Law.px4_prefix``, else the first
five letters and digits of the law's name; ``module.param_prefix`` when the design sets it),
Kconfig symbol ``MODULES_<MODULE>``; the work item and its perf counters are named by
``MODULE_NAME``, which PX4 sets to the module's ``MAIN``.  A name that another built-in law's
module (or the paper's) already uses is refused.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePath
from typing import Any

import casadi as ca

from designer.codegen.c_core import render_c
from designer.codegen.config import MathMode
from designer.codegen.law_core import law_prefix, render_law_c
from designer.codegen.module_layer import LayerFeatures, render_module_layer
from designer.codegen.render import GENERATOR_VERSION, environment, preamble
from designer.design import Design, Module, default_design
from designer.geometry import quad_x
from designer.law import OUTPUTS, PARAMS, Layout, observer_motor_lag, params_vector
from designer.laws import LAWS
from designer.laws.base import Law
from designer.laws.frontend import NORM_OUTPUT, core_graphs, core_param_vector, core_params
from designer.parameters import CTSMBAADC_PARAMS, STALE_TIMEOUT_RANGE, Param

APIS = ("main", "v1.16")
DEFAULT_API = "main"  # the ModuleBase of current PX4 main
LAYOUTS = ("external", "in-tree")  # EXTERNAL_MODULES_LOCATION, or PX4's own src/modules

# Where a PX4-Autopilot tree declares ModuleBase (read by detect_api).
MODULE_H = "platforms/common/include/px4_platform_common/module.h"

PARAM_NAME_MAX = 16  # PX4 parameter names: at most 16 characters

PX4_SHORT_MAX = 70  # PX4's validation/module_schema.yaml: description.short maxlength

# Units accepted by PX4's validation/module_schema.yaml (the subset the laws' tables use).
PX4_UNITS = frozenset({"s", "rad", "rad/s", "rad/s^2", "deg/s", "1/s", "kg m^2", "Nm", "Hz"})

# The PX4 parameter prefix of each built-in law's module (at most 5 characters, none a prefix
# of PX4's own parameters): the paper's, then the rivals' of Table II.
PX4_PREFIXES: dict[str, str] = {
    "ctsmbaadc": Module().param_prefix,  # CTSM
    "bssmc": "BSM",  # backstepping sliding mode, boundary layer
    "bssmc_sign": "BSS",  # backstepping sliding mode, sign
    "tc": "TCI",  # continuous twisting, implicit (backward Euler)
    "tc_explicit": "TCE",  # continuous twisting, explicit (forward Euler)
    "anftsmc": "ANF",  # adaptive non-singular fast terminal sliding mode
    "px4_cascade": "PXC",  # PX4's attitude P + rate PID cascade
}
PAPER_LAW = "ctsmbaadc"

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


def _element_words(suffixes: tuple[str, ...]) -> tuple[str, ...]:
    """The word of each element in a short description ("roll", "xx", "1", ...)."""
    words = _ELEMENT_WORDS.get(suffixes[0], ("",) * len(suffixes))
    if len(words) < len(suffixes):  # e.g. four coefficients c1..c4
        words = tuple(s.strip("_").lower() for s in suffixes)
    return words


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


def _table_params(prefix: str, table: Sequence[Param], values: Sequence[float],
                  source: str) -> list[Px4Param]:
    """One PX4 parameter per element of the rows of ``table``, defaults ``values`` (flat, in
    table order); ValueError naming the design key for a default outside its row's range."""
    out: list[Px4Param] = []
    off = 0
    for meta in table:
        size = meta.size
        if len(meta.suffixes) != size:
            raise ValueError(f"PARAMS block {meta.name} has {size} elements, suffixes "
                             f"{meta.suffixes}")
        words = _element_words(meta.suffixes)
        for i, suffix in enumerate(meta.suffixes):
            value = values[off + i]
            name = f"{prefix}_{meta.px4}{suffix}"
            if not meta.lo <= value <= meta.hi:
                key = meta.keys()[i]
                raise ValueError(
                    f"{source}: {key} = {value!r}: outside [{meta.lo!r}, {meta.hi!r}],"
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
    return out


def _module_params(prefix: str, module_name: str, stale_timeout: float) -> list[Px4Param]:
    """The module's own parameters: enable and the stale-input timeout."""
    return [
        Px4Param(
            name=f"{prefix}_EN",
            member=f"_param_{prefix.lower()}_en",
            cpp_type="ParamBool",
            yaml_type="boolean",
            default=1,
            short=f"Enable {module_name}",
            long="If disabled the module publishes nothing (another controller may own "
            "vehicle_torque_setpoint and vehicle_thrust_setpoint) and keeps its state reset.",
            unit=None, min=None, max=None, decimal=None, increment=None, field=None,
        ),
        Px4Param(
            name=f"{prefix}_STALE_TMO",
            member=f"_param_{prefix.lower()}_stale_tmo",
            cpp_type="ParamFloat",
            yaml_type="float",
            default=stale_timeout,
            short="Stale input timeout",
            long="If vehicle_attitude or vehicle_attitude_setpoint is older than this, or no "
            "vehicle_angular_velocity sample arrived for this long, the module publishes zero "
            "torque and resets the controller.",
            unit="s", min=STALE_TIMEOUT_RANGE[0], max=STALE_TIMEOUT_RANGE[1],
            decimal=_decimals_for(stale_timeout, 3), increment=None, field=None,
        ),
    ]


def _checked(out: list[Px4Param], prefix: str) -> list[Px4Param]:
    """``out`` after PX4's rules: name syntax and length, unit, short description, default
    within the range, no duplicate."""
    for p in out:
        _check(_PARAM_NAME_RE, p.name, "parameter name")
        if len(p.name) > PARAM_NAME_MAX:
            raise ValueError(
                f"PX4 parameter name {p.name} has {len(p.name)} characters; PX4 allows at most "
                f"{PARAM_NAME_MAX} (shorten module.param_prefix = {prefix!r})"
            )
        if p.unit is not None and p.unit not in PX4_UNITS:
            raise ValueError(f"{p.name}: unit {p.unit!r} is not a PX4 unit")
        if len(p.short) > PX4_SHORT_MAX or "\n" in p.short:
            raise ValueError(f"{p.name}: short description {p.short!r} is not one line of at "
                             f"most {PX4_SHORT_MAX} characters (PX4's module schema)")
        if p.min is not None and not p.min <= p.default <= (p.max if p.max is not None
                                                            else math.inf):
            raise ValueError(f"{p.name}: default {p.default!r} outside [{p.min!r}, {p.max!r}]")
    names = [p.name for p in out]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"duplicate PX4 parameter names: {', '.join(dupes)}")
    return out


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
    out = _table_params(prefix, TABLE, params_vector(design), design.source)
    out += _module_params(prefix, design.module.name, design.loop.stale_timeout)
    return _checked(out, prefix)


# ----------------------------------------------------------------------------- law names


@dataclass(frozen=True)
class ModuleNames:
    """The names a law's module defines in a PX4 tree (each unique per law)."""

    law: str
    module: str  # module, directory, CMake MAIN and shell command; MODULE_NAME of its work item
    c_prefix: str  # prefix of the core's C symbols (<c_prefix>_f32_*)
    param_prefix: str  # PX4 parameters <param_prefix>_*

    @property
    def cls(self) -> str:
        """The module's C++ class."""
        return class_name(self.module)

    @property
    def kconfig(self) -> str:
        """The module's Kconfig symbol (CONFIG_MODULES_<NAME> in a board file)."""
        return f"MODULES_{self.module.upper()}"


def derived_px4_prefix(name: str) -> str:
    """The PX4 parameter prefix of a law that names none: the first five letters and digits
    of its name, upper case (``pd_attitude`` -> ``PDATT``)."""
    return re.sub(r"[^a-z0-9]", "", name.lower()).upper()[:5]


def _names(law: Law, design: Design) -> tuple[ModuleNames, str]:
    """A law's module names and where its PX4 prefix comes from, unchecked."""
    default, module = Module(), design.module
    name = module.name if module.name != default.name else f"{law.name}_att_control"
    c_prefix = law_prefix(law, design)
    if module.param_prefix != default.param_prefix:
        prefix, why = module.param_prefix, "module.param_prefix of the design"
    elif law.px4_prefix is not None:
        prefix, why = law.px4_prefix, "the law's px4_prefix"
    elif law.name in LAWS and law.name in PX4_PREFIXES:
        prefix, why = PX4_PREFIXES[law.name], "built in"
    else:
        prefix, why = derived_px4_prefix(law.name), "derived from the law's name"
    return ModuleNames(law.name, name, c_prefix, prefix), why


def builtin_module_names() -> dict[str, ModuleNames]:
    """The names of every built-in law's module with the default ``[module]``, the paper's
    first (what a law's names must differ from)."""
    d = default_design()
    m = d.module
    out = {PAPER_LAW: ModuleNames(PAPER_LAW, m.name, m.c_prefix, m.param_prefix)}
    for law in LAWS.values():
        out[law.name] = _names(law, d)[0]
    return out


def law_module_names(law: Law, design: Design) -> ModuleNames:
    """The names of ``law``'s module for ``design`` (see the module docstring); ValueError
    for a name that is not a safe identifier or that another built-in law's module uses."""
    names, why = _names(law, design)
    _check(_NAME_RE, names.module, "module.name")
    _check(_C_PREFIX_RE, names.c_prefix, "module.c_prefix")
    if not isinstance(names.param_prefix, str) or not _PARAM_PREFIX_RE.fullmatch(
            names.param_prefix):
        raise ValueError(
            f"law {law.name!r}: PX4 parameter prefix {names.param_prefix!r} ({why}) is not 1 to "
            "5 upper-case letters and digits starting with a letter; set px4_prefix on the Law "
            "or module.param_prefix in the design")
    own = law.name in LAWS  # a user law never has a built-in law's name (designer.laws.loading)
    for other, theirs in builtin_module_names().items():
        if own and other == law.name:
            continue
        for what, ours, taken in (("module name", names.module, theirs.module),
                                  ("C++ class", names.cls, theirs.cls),
                                  ("C prefix", names.c_prefix, theirs.c_prefix),
                                  ("PX4 parameter prefix", names.param_prefix,
                                   theirs.param_prefix)):
            if ours == taken:
                source = f" ({why})" if what == "PX4 parameter prefix" else ""
                raise ValueError(
                    f"law {law.name!r}: its {what} {ours}{source} is already the built-in "
                    f"law {other}'s (module {theirs.module}), so the two modules could not be "
                    "built into one PX4 tree; choose another (px4_prefix on the Law, or "
                    "module.name, module.c_prefix, module.param_prefix in the design)")
    return names


def law_px4_params(law: Law, design: Design,
                   given: Mapping[str, Sequence[float]] | None = None) -> list[Px4Param]:
    """The PX4 parameters of ``law``'s module, in module.yaml order: one per element of the
    core's rows (:func:`designer.laws.frontend.core_params`, defaults the core's values),
    then enable and the stale-input timeout.  ValueError as :func:`px4_params`."""
    names = law_module_names(law, design)
    prefix = names.param_prefix
    out = _table_params(prefix, core_params(law), core_param_vector(law, design, given),
                        design.source)
    out += _module_params(prefix, names.module, design.loop.stale_timeout)
    return _checked(out, prefix)


def source_name(design: Design) -> str:
    """The design source as printed in the preambles: its file name only (as the C core
    generator prints it), so the output does not depend on the directory of the design."""
    src = design.source.replace("\n", " ").replace("\r", " ")
    return src if src.startswith("<") else PurePath(src).name


def _core_files(design: Design, math_mode: MathMode = "exact") -> dict[str, str]:
    """``<prefix>_f32.h`` and ``.c`` from the C core generator, by file name; with the fast
    maths also the exact ``.c`` (:func:`_with_exact_fallback`)."""
    rendered: Any = render_c(design, math=math_mode)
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
    if math_mode != "exact":
        found = _with_exact_fallback(found, base, dict(render_c(design))[f"c/{base}.c"])
    return dict(sorted(found.items()))


EXACT_FALLBACK = "CONFIG_BOARD_CONSTRAINED_FLASH"  # the boards that build the exact core


def _with_exact_fallback(core: dict[str, str], base: str, exact_c: str) -> dict[str, str]:
    """The fast core's module files plus ``<base>_exact.c``: the module's CMakeLists.txt
    compiles it instead on the 1 MB boards (:data:`EXACT_FALLBACK`), where the fast tables
    do not fit (docs/px4.md, "On a Pixhawk"); the header is the same for both maths."""
    return {**core, f"{base}_exact.c": exact_c}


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
    return _board_config(design.module.name)


def _board_config(module_name: str) -> str:
    name = _check(_NAME_RE, module_name, "module.name")
    return (
        f"# In-tree build of {name}: copy px4/{name}/ to PX4-Autopilot/src/modules/{name}/\n"
        "# (src/modules/Kconfig picks up its Kconfig) and append the line below to the board\n"
        "# configuration, e.g. boards/px4/sitl/default.px4board or\n"
        "# boards/px4/fmu-v6x/default.px4board. Keep CONFIG_MODULES_MC_ATT_CONTROL and\n"
        "# CONFIG_MODULES_MC_RATE_CONTROL: PX4 main needs them to build and boot; replace them\n"
        f"# at run time (docs/px4.md).\nCONFIG_MODULES_{name.upper()}=y\n"
    )


# ----------------------------------------------------------------------------- what the core offers


@dataclass(frozen=True)
class CoreFeatures:
    """What the wrapped core is and offers, which switches parts of the templates."""

    law: str  # registry name (``ctsmbaadc`` for the paper's)
    label: str  # in the module's descriptions: CTSMBAADC, BSSMC, ...
    title: str  # the law's title
    paper: bool  # the paper's core (its own descriptions)
    yaw_ff: bool  # the core reads rate_ff (or acc_ff) on yaw: yaw_sp_move_rate is fed forward
    yaw_acc_ff: bool  # ... and acc_ff on yaw, with acc_max its clamp
    acc_max: str  # C expression of the largest yaw acceleration fed forward ("" if none)
    reference_filter: bool  # the core filters the reference where nothing is fed forward
    applied: bool  # the core reads torque_applied/use_applied (the observer's input)
    inconsistent: bool  # the core has the status EINCONSISTENT
    status_lines: tuple[tuple[str, tuple[str, ...]], ...]  # status: (format, C arguments)


_ACC_MAX = "_params.torque_max[2] / _params.J[2]"  # what the yaw torque can give


def layer_features(features: CoreFeatures) -> LayerFeatures:
    """What the core's module layer (:mod:`designer.codegen.module_layer`) feeds it."""
    return LayerFeatures(features.yaw_ff, features.yaw_acc_ff, features.applied)


def _status_args(layout: Layout, fields: Sequence[str]) -> tuple[str, ...]:
    out: list[str] = []
    for name in fields:
        n = next(size for b, size, _ in layout.blocks if b == name)
        ref = [f"_output.{name}[{i}]" for i in range(n)] if n > 1 else [f"_output.{name}"]
        out += [f"static_cast<double>({r})" for r in ref]
    return tuple(out)


def paper_features() -> CoreFeatures:
    """The paper's core (designer.law): everything on."""
    lines = (("last torque [Nm]: [% .4f % .4f % .4f], demand [% .4f % .4f % .4f]",
              ("torque", "torque_cmd")),
             ("attitude error [rad]: [% .4f % .4f % .4f], d_hat [rad/s^2]: [% .4f % .4f % .4f]",
              ("e", "d_hat")))
    return CoreFeatures(PAPER_LAW, "CTSMBAADC", "CTSMBAADC", True, True, True, _ACC_MAX, True,
                        True, True,
                        tuple((fmt, _status_args(OUTPUTS, f)) for fmt, f in lines))


_UNIT_RE = re.compile(r"\(([A-Za-z0-9 /^*.-]+)\)$")


def _block_text(name: str, size: int, doc: str) -> str:
    """``name [unit]: [% .4f ...]``: one output block in a status line."""
    unit = _UNIT_RE.search(doc.strip())
    label = f"{name} [{unit.group(1)}]" if unit else name
    values = " ".join(["% .4f"] * size)
    return f"{label}: [{values}]" if size > 1 else f"{label}: {values}"


def _reads(step: ca.Function, name: str) -> set[int]:
    """The elements of the step graph's input ``name`` its outputs or next state depend on."""
    ins = step.sx_in()
    res = step.call(ins)
    jac = ca.jacobian(ca.vertcat(*res), ins[step.index_in(name)])
    return set(jac.sparsity().get_col())


def law_features(law: Law, design: Design) -> CoreFeatures:
    """What a law's generated core offers the module (read from its graphs and layouts)."""
    title = law.title
    if not isinstance(title, str) or not re.fullmatch(r"[ -~]{1,100}", title) or \
            "DESCR_STR" in title:
        raise ValueError(f"law {law.name!r}: title {title!r} must be one line of printable "
                         "ASCII, at most 100 characters (it goes into the module's texts)")
    g = core_graphs(law, law.options_for(design, "f32"))  # the core the module flies
    rows = {p.name: p.size for p in core_params(law)}
    yaw_rate = 2 in _reads(g.step, "rate_ff")
    yaw_acc = 2 in _reads(g.step, "acc_ff") and rows.get("J") == 3 and \
        rows.get("torque_max") == 3
    blocks = [b for b in g.outputs.blocks if b[0] != NORM_OUTPUT[0]]
    lines = []
    for i in range(0, len(blocks), 2):
        pair = blocks[i:i + 2]
        fmt = ", ".join(_block_text(*b) for b in pair)
        lines.append((fmt, _status_args(g.outputs, [b[0] for b in pair])))
    return CoreFeatures(law.name, law.name.upper(), title, False, yaw_rate or yaw_acc,
                        yaw_acc, _ACC_MAX if yaw_acc else "", False, False, False,
                        tuple(lines))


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
    math_mode: MathMode = "exact",
) -> dict[str, str]:
    """Files of the PX4 module, ``{"px4/<module.name>/<file>": text}``, byte-deterministic.

    ``api``: ``"main"`` (non-template ``ModuleBase`` with ``Descriptor``, current PX4) or
    ``"v1.16"`` (``ModuleBase<T>``, PX4 <= v1.16).  ``include_core``: also place the generated
    float32 core (``<prefix>_f32.{h,c}``, from :func:`designer.codegen.c_core.render_c`) in
    the module directory (its module layer ``<prefix>_f32_module.{h,c}``,
    :mod:`designer.codegen.module_layer`, is always there); RuntimeError if that generator
    is unavailable.  ``external``: mark
    the module ``EXTERNAL`` in ``px4_add_module`` (for ``EXTERNAL_MODULES_LOCATION`` builds);
    False is the in-tree layout (the directory goes into PX4's ``src/modules``) and adds
    ``px4/<module.name>.px4board`` (:func:`board_config`).
    """
    _check_api(api)
    m = design.module
    names = ModuleNames(PAPER_LAW, _check(_NAME_RE, m.name, "module.name"),
                        _check(_C_PREFIX_RE, m.c_prefix, "module.c_prefix"),
                        _check(_PARAM_PREFIX_RE, m.param_prefix, "module.param_prefix"))
    core = _core_files(design, math_mode) if include_core else {}
    return _render(design, api, names, px4_params(design), paper_features(),
                   _observer_motor_text(design), core, external)


def render_law_px4(
    law: Law,
    design: Design,
    given: Mapping[str, Sequence[float]] | None = None,
    api: str = DEFAULT_API,
    *,
    core_files: Mapping[str, str] | None = None,
    external: bool = True,
    math_mode: MathMode = "exact",
) -> dict[str, str]:
    """Files of ``law``'s PX4 module, ``{"px4/<module>/<file>": text}`` (as
    :func:`render_px4`; names :func:`law_module_names`).  The module carries the law's f32
    core: ``core_files`` (``{"c/<prefix>_f32.h": text, ...}``, e.g. what
    :func:`designer.codegen.law_core.render_law_c` returned), else rendered here in
    ``math_mode``.  ``given``: as for the core (the rivals' omega)."""
    _check_api(api)
    names = law_module_names(law, design)
    params = law_px4_params(law, design, given)
    files = core_files if core_files is not None else render_law_c(law, design, given,
                                                                   math=math_mode)
    base = f"{names.c_prefix}_f32"
    core = {PurePath(k).name: v for k, v in files.items()
            if PurePath(k).name in (f"{base}.h", f"{base}.c")}
    if len(core) != 2:
        raise RuntimeError(f"the core files given hold no {base}.h and {base}.c")
    if math_mode != "exact":
        exact = render_law_c(law, design, given, math="exact")[f"c/{base}.c"]
        core = _with_exact_fallback(core, base, exact)
    return _render(design, api, names, params, law_features(law, design), "", core, external)


def _check_api(api: str) -> None:
    if api not in APIS:
        raise ValueError(f"api = {api!r}: must be one of {', '.join(repr(a) for a in APIS)}")


def _render(design: Design, api: str, names: ModuleNames, params: list[Px4Param],
            features: CoreFeatures, observer_motor: str, core: Mapping[str, str],
            external: bool) -> dict[str, str]:
    """The module's files from the templates (one set for every core)."""
    name, param_prefix, cls = names.module, names.param_prefix, names.cls
    core_name = f"{names.c_prefix}_f32"
    source = source_name(design)
    digest = design.digest()

    ctx: dict[str, Any] = {
        "api": api,
        "name": name,
        "NAME": name.upper(),
        "cls": cls,
        "core": core_name,
        "CORE": core_name.upper(),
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
        "observer_motor": observer_motor,
        "external": external,
        "exact_fallback": f"{core_name}_exact.c" in core,
        "constrained": EXACT_FALLBACK,
        "generator_version": GENERATOR_VERSION,
        "digest": digest,
        "f": features,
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
        # on the SD card: the module in place of the stock controllers at boot
        "sd/etc/extras.txt": hash_comment + env.get_template("px4/extras.txt.j2").render(ctx),
    }
    files.update(core)
    # the module layer: every decision about the core's inputs (the .cpp only passes fields)
    files.update(render_module_layer(core_name, "f32", layer_features(features), source=source,
                                     digest=digest, module_name=name))
    out = {f"px4/{name}/{fname}": text for fname, text in sorted(files.items())}
    if not external:
        out[f"px4/{name}.px4board"] = hash_comment + _board_config(name)
    return out


def _c_float(value: float) -> str:
    """A C float literal (``f`` suffix) that round-trips the value's float32 rounding."""
    if not math.isfinite(value):
        raise ValueError(f"{value!r}: not a finite C literal")
    text = repr(float(value))
    if "." not in text and "e" not in text:
        text += ".0"
    return text + "f"
