"""The one parameter table (designer/parameters.py) is what the C core, module.yaml and the
design loader apply: for every parameter of the law, its range's ends are accepted and the
next representable value beyond either end is refused, in the float32 and float64 cores
alike; module.yaml declares the same ends; the loader refuses a design value above the range,
naming its key."""

from __future__ import annotations

import dataclasses
import re
import shutil

import numpy as np
import pytest
import yaml

from designer.build import CController, compile_shared
from designer.codegen.c_core import render_c
from designer.codegen.px4 import render_px4
from designer.design import DesignError, default_design, design_from_dict
from designer.law import PARAMS, params_vector
from designer.parameters import BY_NAME, CTSMBAADC_PARAMS, FRAME_BOUNDS, Param

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")

D = default_design()


@pytest.fixture(scope="module", params=["f32", "f64"])
def core(request, tmp_path_factory) -> tuple[CController, type]:
    precision = request.param
    out = tmp_path_factory.mktemp(f"core_{precision}")
    files = render_c(D)
    for rel, text in files.items():
        (out / rel.split("/")[-1]).write_text(text)
    lib = compile_shared(out / f"ctsm_{precision}.c", out / f"libctsm_{precision}.so")
    return CController(lib, precision, "ctsm"), np.float32 if precision == "f32" else np.float64


def _vector_with(p: Param, value: float) -> list[float]:
    """The default parameters with every element of ``p`` at ``value``, and the fields its
    cross-field condition ties it to moved so that only ``p``'s own range decides."""
    v = params_vector(D)
    put = {p.name: value}
    if p.name == "torque_authority":
        put["torque_max"] = BY_NAME["torque_max"].lo  # authority >= torque_max
    if p.name == "torque_max":
        put["torque_authority"] = BY_NAME["torque_authority"].hi
    if p.name == "dt_min":
        put["dt_max"] = BY_NAME["dt_max"].hi  # dt_max >= dt_min
    if p.name == "dt_max":
        put["dt_min"] = BY_NAME["dt_min"].lo
    for name, x in put.items():
        off, size = PARAMS.offset(name), BY_NAME[name].size
        v[off:off + size] = [x] * size
    return v


@pytest.mark.parametrize("p", CTSMBAADC_PARAMS, ids=lambda p: p.name)
def test_the_core_accepts_the_range_and_refuses_beyond_it(core, p: Param) -> None:
    ctrl, real = core
    lo, hi = real(p.lo), real(p.hi)
    assert float(lo) == pytest.approx(p.lo, rel=1e-7) and float(hi) == pytest.approx(p.hi)
    for value in (lo, hi):
        code = ctrl.init(_vector_with(p, float(value)))
        assert ctrl.status_name(code).endswith("_OK"), (p.name, float(value))
    for value in (np.nextafter(lo, real(-np.inf)), np.nextafter(hi, real(np.inf))):
        code = ctrl.init(_vector_with(p, float(value)))
        assert ctrl.status_name(code).endswith(f"_EPARAM_{p.name.upper()}"), (p.name,
                                                                             float(value))


def test_module_yaml_declares_the_table_s_ranges() -> None:
    files = render_px4(D, "main")
    (yaml_text,) = [t for rel, t in files.items() if rel.endswith("module.yaml")]
    defs = {name: d for group in yaml.safe_load(yaml_text)["parameters"]
            for name, d in group["definitions"].items()}
    prefix = D.module.param_prefix
    for p in CTSMBAADC_PARAMS:
        for suffix in p.suffixes:
            d = defs[f"{prefix}_{p.px4}{suffix}"]
            assert (d["min"], d["max"]) == (p.lo, p.hi), p.name
    assert len(defs) == PARAMS.size + 2  # and the enable and stale-timeout parameters


def _as_toml_dict(design) -> dict:
    def plain(x):
        if isinstance(x, tuple | list):
            return [plain(y) for y in x]
        if isinstance(x, dict):
            return {k: plain(y) for k, y in x.items()}
        return x

    return plain(design.to_dict())


@pytest.mark.parametrize("p", [p for p in CTSMBAADC_PARAMS if p.value is not None],
                         ids=lambda p: p.name)
def test_the_loader_refuses_a_value_above_the_range_naming_its_key(p: Param) -> None:
    section, key = p.design_key.split(".")
    doc = _as_toml_dict(D)
    n = len(doc[section][key]) if isinstance(doc[section][key], list) else 0
    above = float(np.nextafter(p.hi, np.inf))
    doc[section][key] = [p.hi] * n if n else p.hi
    if p.name != "dt_min":  # dt_min = 1 s: no loop rate >= 10 Hz has its period above it
        design_from_dict(doc, "t.toml")  # the top of the range loads
    bad = dict(doc[section])
    bad[key] = [p.hi, above, p.hi][:n] if n else above
    doc[section] = bad
    shown = re.escape(p.keys()[1] if n else p.design_key)
    hi = re.escape(f"{p.hi:g}")
    with pytest.raises(DesignError, match=rf"t\.toml: {shown} = .*must be <= {hi}.*{p.px4}"):
        design_from_dict(doc, "t.toml")


def test_a_stale_timeout_above_its_px4_range_is_refused_at_load() -> None:
    doc = _as_toml_dict(dataclasses.replace(D, loop=dataclasses.replace(D.loop,
                                                                        stale_timeout=1e300)))
    with pytest.raises(DesignError, match=r"loop\.stale_timeout = 1e\+300: must be <= 10 s"):
        design_from_dict(doc, "t.toml")


@pytest.mark.parametrize("key", sorted(FRAME_BOUNDS))
def test_a_frame_key_beyond_its_plausibility_bound_is_refused_at_load(key: str) -> None:
    section, name = key.split(".")
    hi, unit = FRAME_BOUNDS[key]
    doc = _as_toml_dict(D)
    doc[section][name] = hi
    design_from_dict(doc, "t.toml")  # the bound itself loads
    doc[section][name] = 1e308  # an arm of 1e308 m made the allocation's SVD fail (exit 3)
    with pytest.raises(DesignError, match=rf"t\.toml: {re.escape(key)} = 1e\+308: must be "
                       rf"<= {re.escape(f'{hi:g}')} {unit}"):
        design_from_dict(doc, "t.toml")
