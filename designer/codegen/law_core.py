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
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from designer.codegen.c_core import (
    PRECISIONS,
    _blocks,
    _fields,
    file_preamble,
    guard_context,
    param_fields,
    param_rules,
    printers,
)
from designer.codegen.config import MATH_MODES, CConfig, MathMode
from designer.codegen.render import environment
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
    doc = (mod.__doc__ or "").strip() if mod is not None else ""
    para = doc.split("\n\n")[0] if doc else law.title
    return textwrap.wrap(" ".join(para.split()).replace("*/", "* /"), 92)


def _options_doc(opts: Mapping[str, Any]) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in sorted(opts.items())) or "none"


@dataclass(frozen=True)
class LawCore:
    """What a generated core of a law is made of: the law, its graphs and its values."""

    law: Law
    options: dict[str, Any]
    graphs: CoreGraphs
    values: list[float]
    prefix: str

    @classmethod
    def of(cls, law: Law, design: Design,
           given: Mapping[str, Sequence[float]] | None = None,
           precision: str = "f64") -> LawCore:
        """The core of ``precision`` (its options: :meth:`Law.options_for`)."""
        opts = law.options_for(design, precision)
        return cls(law, opts, core_graphs(law, opts), core_param_vector(law, design, given),
                   law_prefix(law, design))


def render_context(design: Design, config: CConfig, core: LawCore) -> dict[str, Any]:
    """Template variables of ``templates/c/law.{h,c}.j2`` for one precision."""
    P = config.symbol_prefix
    g = core.graphs
    pr = printers(config)
    outputs = g.outputs
    return {
        **guard_context(config),
        "preamble": file_preamble(design).rstrip("\n"),
        "law_name": core.law.name, "title": core.law.title, "law_doc": _doc_lines(core.law),
        "options_doc": _options_doc(core.options),
        "design_hash": design.digest(),
        "rules": param_rules(core_params(core.law), config),
        "params": param_fields(g.params, core.values, config),
        "outputs": _fields(outputs, "out"),
        "state": _blocks(g.state), "derived": _blocks(g.derived),
        "state_doc": " ".join(f"{n}[{s}]" for n, s, _ in g.state.blocks),
        "params_size": g.params.size, "state_size": g.state.size,
        "derived_size": g.derived.size, "output_size": outputs.size,
        "torque_offsets": [outputs.offset(n) for n, _, _ in outputs.blocks
                           if n in TORQUE_BLOCKS],
        # derive (once per parameter set) always with libm, init and step as config says
        "graph_derive": pr.exact.function(g.derive, f"{P}_graph_derive"),
        "graph_init": pr.step.function(g.init, f"{P}_graph_init", inplace={}),
        "graph_step": pr.step.function(g.step, f"{P}_graph_step", inplace={"x_next": "x"}),
        "helpers": pr.helpers(),  # after the graphs: the helpers they called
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
    env = environment()
    header, source = env.get_template("c/law.h.j2"), env.get_template("c/law.c.j2")
    files: dict[str, str] = {}
    cores: dict[str, LawCore] = {}
    for precision in PRECISIONS:
        key = repr(sorted(law.options_for(design, precision).items()))
        if key not in cores:  # one graph build per distinct options
            cores[key] = LawCore.of(law, design, given, precision)
        core = cores[key]
        config = CConfig(precision, core.prefix, math)
        ctx = render_context(design, config, core)
        files[f"c/{config.basename}.h"] = header.render(ctx)
        files[f"c/{config.basename}.c"] = source.render(ctx)
    return dict(sorted(files.items()))
