"""The C99 core of any law written through :class:`designer.laws.base.Law`:
``<prefix>_f32.h/.c`` and ``<prefix>_f64.h/.c`` (docs/c_api.md, "Any law").

The maths is printed from the graphs of :func:`designer.laws.frontend.core_graphs` (the law
behind the front end every law shares) by the same :class:`~designer.codegen.printer.CPrinter`
and helpers as the paper's law; the input checks, failsafes and the rest of the API come from
the same template pieces (``templates/c/finite.c.j2``, ``guards.c.j2``), so every generated
law has the one input struct, the one set of status codes and the one parameter validation
(each row's range in the parameter table).
"""

from __future__ import annotations

import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from designer.codegen.c_core import (
    EPARAM_BASE,
    PRECISIONS,
    QUAT_TOL,
    FastPow,
    _blocks,
    _fields,
    fast_clamp,
    fast_sig_sqrt,
    fast_wrap,
    file_preamble,
    helper_names,
    render_helpers,
)
from designer.codegen.config import MATH_MODES, CConfig, MathMode
from designer.codegen.printer import CPrinter
from designer.codegen.render import GENERATOR_VERSION, environment
from designer.design import Design, Module
from designer.laws.base import Law
from designer.laws.frontend import CoreGraphs, core_graphs, core_param_vector, core_params

# The output blocks zeroed while landed (those of them the core has): every torque, the
# normalised one PX4's allocator takes included.
TORQUE_BLOCKS = ("torque", "torque_cmd", "torque_norm")
_DEFAULT_PREFIX = Module().c_prefix


def law_prefix(law: Law, design: Design) -> str:
    """The C prefix of a law's core: the design's ``module.c_prefix`` when it was set (not the
    paper's law's default), else the law's name (unique per law, so cores of several laws
    link into one program)."""
    p = design.module.c_prefix
    return law.name if p == _DEFAULT_PREFIX else p


def _doc_lines(law: Law) -> list[str]:
    """The first paragraph of the law module's docstring, wrapped for the header."""
    mod = sys.modules.get(law.step.__module__)
    doc = (mod.__doc__ or "") if mod is not None else ""
    para = doc.strip().split("\n\n")[0] if doc.strip() else law.title
    words = " ".join(para.split()).replace("*/", "* /")
    lines, line = [], ""
    for w in words.split(" "):
        if line and len(line) + 1 + len(w) > 92:
            lines.append(line)
            line = w
        else:
            line = f"{line} {w}" if line else w
    return lines + [line] if line else lines


def _options_doc(opts: Mapping[str, Any]) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in sorted(opts.items())) or "none"


@dataclass(frozen=True)
class LawCore:
    """What a generated core of a law is made of: the law, its graphs and its values."""

    law: Law
    graphs: CoreGraphs
    values: list[float]
    prefix: str

    @classmethod
    def of(cls, law: Law, design: Design,
           given: Mapping[str, Sequence[float]] | None = None) -> LawCore:
        return cls(law, core_graphs(law, law.options(design)),
                   core_param_vector(law, design, given), law_prefix(law, design))


def render_context(design: Design, config: CConfig, core: LawCore) -> dict[str, Any]:
    """Template variables of ``templates/c/law.{h,c}.j2`` for one precision."""
    P, M = config.symbol_prefix, config.macro_prefix
    g = core.graphs
    helpers = helper_names(config)
    exponents: dict[str, float] = {}
    fast_pow = FastPow(P, exponents)
    printer = CPrinter(config, real=f"{P}_real",
                       pow_hooks=[fast_pow] if config.fast else [], helpers=helpers,
                       sig_hooks=[fast_pow.sig, fast_sig_sqrt] if config.fast else [],
                       wrap_hooks=[fast_wrap] if config.fast else [], schedule=config.fast,
                       clamp_hooks=[fast_clamp] if config.fast else [])
    exact = CPrinter(config, real=f"{P}_real",
                     helpers={k: v for k, v in helpers.items()
                              if k in ("fmin", "fmax", "sign", "floor")})
    graph_derive = exact.function(g.derive, f"{P}_graph_derive")
    graph_init = printer.function(g.init, f"{P}_graph_init", inplace={})
    graph_step = printer.function(g.step, f"{P}_graph_step", inplace={"x_next": "x"})
    params = _fields(g.params, "p")
    for f in params:
        off, n = f["offset"], f["size"]
        f["assign"] = [{"lhs": f"{f['name']}[{i}]" if n > 1 else f["name"], "flat": off + i,
                        "value": config.literal(core.values[off + i])} for i in range(n)]
    rules = []
    for i, row in enumerate(core_params(core.law)):
        ref = f"p->{row.name}" if row.size > 1 else f"&p->{row.name}"
        check = (f"{P}_all_within({ref}, {row.size}, {config.literal(row.lo)}, "
                 f"{config.literal(row.hi)})")
        if row.extra:
            check += f" && {row.extra}"
        rules.append({"name": row.name, "upper": row.name.upper(), "code": EPARAM_BASE + i,
                      "text": row.rule, "check": check})
    f32 = config.precision == "f32"
    outputs = g.outputs
    return {
        "preamble": file_preamble(design).rstrip("\n"),
        "P": P, "M": M, "real": config.ctype, "zero": config.literal(0.0),
        "one": config.literal(1.0),
        "law_name": core.law.name, "title": core.law.title, "law_doc": _doc_lines(core.law),
        "options_doc": _options_doc(core.law.options(design)),
        "bits_type": "uint32_t" if f32 else "uint64_t",
        "exp_mask": "0x7f800000u" if f32 else "0x7ff0000000000000u",
        "abs_mask": "0x7fffffffu" if f32 else "0x7fffffffffffffffu",
        "sign_shift": 31 if f32 else 63,
        "fabs_fn": config.math("fabs"),
        "design_hash": design.digest(), "generator_version": GENERATOR_VERSION,
        "rules": rules, "params": params, "outputs": _fields(outputs, "out"),
        "state": _blocks(g.state), "derived": _blocks(g.derived),
        "state_doc": " ".join(f"{n}[{s}]" for n, s, _ in g.state.blocks),
        "params_size": g.params.size, "state_size": g.state.size,
        "derived_size": g.derived.size, "output_size": outputs.size,
        "quat_tol": f"{QUAT_TOL:g}", "quat_tol_lit": config.literal(QUAT_TOL),
        "torque_offsets": [outputs.offset(n) for n, _, _ in outputs.blocks
                           if n in TORQUE_BLOCKS],
        "input_reals": [*(f"q[{i}]" for i in range(4)), *(f"omega[{i}]" for i in range(3)),
                        *(f"q_sp[{i}]" for i in range(4)), "dt"],
        "fma_fn": "fmaf" if f32 else "fma",
        "fast_fma_macro": "__FP_FAST_FMAF" if f32 else "__FP_FAST_FMA",
        "math_mode": config.math_mode if f32 else "exact",
        "helpers": render_helpers(config, printer.used | exact.used, exponents),
        "graph_derive": graph_derive, "graph_init": graph_init, "graph_step": graph_step,
    }


_NAME_RE = re.compile(r"[a-z][a-z0-9_]{0,15}")


def render_law_c(law: Law, design: Design, given: Mapping[str, Sequence[float]] | None = None,
                 math: MathMode = "exact") -> dict[str, str]:
    """Generated C files of ``law`` for a design: ``{"c/<prefix>_f32.h": text, ...}``.

    ``given`` holds the values a rule outside the law computes (the rivals' bandwidth omega,
    :func:`designer.laws.base.omega_of`)."""
    if math not in MATH_MODES:
        raise ValueError(f"math = {math!r}: must be 'exact' or 'fast'")
    if not _NAME_RE.fullmatch(law.name):
        raise ValueError(f"law name {law.name!r}: must match [a-z][a-z0-9_]{{0,15}} "
                         "(it prefixes the C symbols)")
    core = LawCore.of(law, design, given)
    env = environment()
    header, source = env.get_template("c/law.h.j2"), env.get_template("c/law.c.j2")
    files: dict[str, str] = {}
    for precision in PRECISIONS:
        config = CConfig(precision, core.prefix, math)
        ctx = render_context(design, config, core)
        files[f"c/{config.basename}.h"] = header.render(ctx)
        files[f"c/{config.basename}.c"] = source.render(ctx)
    return dict(sorted(files.items()))
