"""The module layer (<core>_module.{h,c}): every decision the PX4 module makes about the core's
inputs is generated C, checked here against the rules docs/px4.md states (an oracle written
from those rules, not from the C), and the module's .cpp only passes uORB fields to it."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from designer.codegen.output import MANIFEST, manifest_text
from designer.design import default_design
from designer.layer_build import CModule, layer_library
from designer.layer_verify import check_layer, rules_of, samples

ROOT = Path(__file__).resolve().parents[1]
GEN = ROOT / "generated"
D = default_design()
DT = D.dt
STALE = 0.1  # s
CORE = "ctsm_f32"

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory) -> Path:
    files = {p.name: p.read_text() for p in (GEN / "c").glob(f"{CORE}*")}
    return layer_library(files, CORE, tmp_path_factory.mktemp("layer"))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_inputs_follow_the_documented_rules(lib: Path, seed: int) -> None:
    """designer.layer_verify's oracle (written from the rules, not from the C) against the
    layer, sample by sample, over a sequence with every case the rules name."""
    m = CModule(lib, "f32", CORE, DT, STALE)
    assert m.last_status == 0
    rules = rules_of((GEN / "c" / f"{CORE}_module.h").read_text(), DT, STALE)
    assert (rules.yaw_ff, rules.yaw_acc_ff, rules.applied) == (True, True, True)
    found = check_layer(m, rules, seeds=(seed,))
    assert found.ok, found.mismatches[:5]
    assert all(v > 0 for v in found.seen.values()), found.seen  # every rule exercised


@pytest.mark.parametrize("mutation", [("2U * ", "4U * "), ("1e-06f", "1e-03f"),
                                      ("m->last_sample = in->timestamp_sample;", ""),
                                      ("x->landed = in->landed ? 1 : 0;", "")])
def test_verify_fails_a_layer_that_breaks_a_rule(tmp_path: Path, mutation: tuple[str, str],
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """designer verify compiles every module layer with its core and holds it to the rules."""
    out = tmp_path / "gen"
    shutil.copytree(GEN, out)
    layer = out / "px4" / D.module.name / f"{CORE}_module.c"
    text = layer.read_text()
    assert mutation[0] in text
    layer.write_text(text.replace(mutation[0], mutation[1], 1))
    files = {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*")
             if p.is_file() and p.name != MANIFEST}
    (out / MANIFEST).write_text(manifest_text(files))
    from designer.cli import main
    assert main(["verify", str(out), "--cases", "200"]) == 1
    err = capsys.readouterr()
    assert f"px4/{D.module.name}/{CORE}_module.c: module layer breaks its rules" in \
        err.out + err.err


def test_settings_are_checked(lib: Path) -> None:
    for dt, stale in ((0.0, STALE), (float("nan"), STALE), (DT, 0.0), (DT, float("inf"))):
        m = CModule(lib, "f32", CORE, dt, stale)
        assert m.last_status == 2 and m.m.core.configured == 0, (dt, stale)
    m = CModule(lib, "f32", CORE, DT, STALE)
    assert m.set_params(list(_params(m)), float("nan")) == 2
    assert m.m.stale_timeout == int(STALE * 1e6)
    assert m.set_params(list(_params(m)), 0.25) == 0 and m.m.stale_timeout == 250_000


def _params(m: CModule) -> list[float]:
    from designer.build import _get_struct
    return _get_struct(m.params, m.layouts.params)


def test_reset_forgets_the_history(lib: Path) -> None:
    m = CModule(lib, "f32", CORE, DT, STALE)
    s = samples(np.random.default_rng(0), 20, DT)
    for x in s[:15]:
        m.step(m.sample(**x))
    assert m.m.last_sample != 0 and m.m.published == 1
    m.reset()
    assert (m.m.last_sample, m.m.published, m.m.yaw_change_time, m.m.core.initialized) == \
        (0, 0, 0, 0)
    assert list(m.m.last_torque_norm) == [0.0, 0.0, 0.0]
    assert m.prepare(m.sample(**s[15])).dt == pytest.approx(DT)


# ----------------------------------------------------------------------------- the .cpp


def _function(cpp: str, name: str) -> str:
    start = cpp.index(f"::{name}(")
    return cpp[start:cpp.index("\n}\n", start)]


def test_the_module_does_no_control_arithmetic() -> None:
    """control_step() of the committed module passes fields to the layer: no arithmetic
    operator (beyond a loop counter) and none of the old decisions' names."""
    cpp = (GEN / "px4" / D.module.name / "CtsmAttControl.cpp").read_text()
    body = re.sub(r"//[^\n]*", "", _function(cpp, "control_step"))
    body = body.replace("i++", "")
    ops = re.findall(r"\s[-+*/]\s|\w\s*[*/]\s*\w|\s[-+*/]=", body)
    assert ops == [], ops
    code = re.sub(r"//[^\n]*", "", cpp)
    for word in ("yaw_acc", "1e-6f", "_last_timestamp_sample", "achieved =", "fminf", "fmaxf"):
        assert word not in code, word
    for word in ("torque_authority", "fabsf", "NOMINAL_DT", "ff_mask", "dt"):
        assert not re.search(rf"\b{word}\b", body), word
    assert f"{CORE}_module_step(&_module, &input, &_output)" in body
    assert f'#include "{CORE}_module.h"' in (GEN / "px4" / D.module.name /
                                               "CtsmAttControl.hpp").read_text()
