"""Code generators: the C99 core (:mod:`.c_core`, any law's :mod:`.law_core`) and the PX4
module (:mod:`.px4`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from designer.codegen.c_core import render_c
from designer.codegen.config import MathMode
from designer.codegen.law_core import render_law_c
from designer.codegen.module_layer import with_layers
from designer.codegen.px4 import (
    law_features,
    law_module_names,
    layer_features,
    paper_features,
    render_law_px4,
    render_px4,
    source_name,
)
from designer.codegen.sih import render_sih
from designer.design import Design
from designer.laws.base import Law


def generate_files(
    design: Design, px4_api: str = "main", math: MathMode = "exact",
    px4_layout: str = "external",
) -> dict[str, str]:
    """Every generated file of a design, ``{relative path: text}`` (sorted, deterministic).

    ``c/<prefix>_f32.{h,c}``, ``c/<prefix>_f64.{h,c}``, each core's module layer
    ``c/<prefix>_<precision>_module.{h,c}`` (:mod:`designer.codegen.module_layer`) and the PX4
    module ``px4/<module>/...``
    (API ``px4_api``, layout ``px4_layout`` ``"external"`` or ``"in-tree"``, see
    :func:`designer.codegen.px4.render_px4`).  ``math``: ``"exact"``
    (libm) or ``"fast"`` (polynomial helpers in the float32 core, also in the PX4 module's
    copy of it; see :class:`designer.codegen.config.CConfig`).
    """
    if px4_layout not in ("external", "in-tree"):
        raise ValueError(f"px4_layout = {px4_layout!r}: must be 'external' or 'in-tree'")
    files = with_layers(render_c(design, math=math), layer_features(paper_features()),
                        source=source_name(design), digest=design.digest(),
                        module_name=design.module.name)
    px4 = render_px4(design, px4_api, external=px4_layout == "external", math_mode=math)
    for path, text in px4.items():
        if path in files and files[path] != text:  # pragma: no cover - disjoint by design
            raise RuntimeError(f"two generators disagree on {path}")
        files[path] = text
    files.update(render_sih(design))  # px4/<module>/sih/: the design's vehicle in PX4's SIH
    return dict(sorted(files.items()))


def generate_law_files(
    law: Law, design: Design, given: Mapping[str, Sequence[float]] | None = None,
    math: MathMode = "exact", px4_api: str = "main", px4_layout: str = "external",
) -> dict[str, str]:
    """Every generated file of a law written through :class:`designer.laws.base.Law`:
    ``c/<prefix>_f32.{h,c}`` and ``c/<prefix>_f64.{h,c}`` (:mod:`designer.codegen.law_core`;
    ``given``: the values a rule outside the law computes, e.g. the rivals' omega) and its
    PX4 module ``px4/<module>/...`` with a copy of the f32 core
    (:func:`designer.codegen.px4.render_law_px4`; ``px4_api`` and ``px4_layout`` as for
    :func:`generate_files`, names unique per law: :func:`designer.codegen.px4.law_module_names`)."""
    if px4_layout not in ("external", "in-tree"):
        raise ValueError(f"px4_layout = {px4_layout!r}: must be 'external' or 'in-tree'")
    core = render_law_c(law, design, given, math=math)
    files = with_layers(core, layer_features(law_features(law, design)),
                        source=source_name(design), digest=design.digest(),
                        module_name=law_module_names(law, design).module)
    px4 = render_law_px4(law, design, given, px4_api, core_files=core,
                         external=px4_layout == "external", math_mode=math)
    px4.update(render_sih(design, law))  # px4/<module>/sih/: the design's vehicle in SIH
    clash = sorted(set(files) & set(px4))
    if clash:  # pragma: no cover - disjoint by design
        raise RuntimeError(f"two generators write {', '.join(clash)}")
    return dict(sorted({**files, **px4}.items()))
