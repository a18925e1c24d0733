"""Every built-in law as a generated C core (designer/codegen/law_core.py behind
designer/laws/frontend.py): `designer generate --law NAME -o DIR` then `designer verify DIR`
exits 0 for each; the f32 cores compile under the strict and PX4 warning flags with no
double-precision maths; verify fails on a core that is not its law's."""

from __future__ import annotations

import dataclasses
import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from designer.build import CC, CController, CoreLayouts, compile_shared, undefined_symbols
from designer.cli import main
from designer.codegen import generate_law_files
from designer.codegen.output import write_tree
from designer.design import default_design
from designer.law_verify import law_of_core, verify_law
from designer.laws import LAWS, get
from designer.laws.frontend import core_graphs

NAMES = tuple(LAWS)
# one worker: the module fixture (every law generated, the rivals' bandwidths tuned) is paid once
pytestmark = pytest.mark.xdist_group("law_cores")
STRICT = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion",
          "-Wfloat-equal", "-Wshadow", "-Wconversion", "-Wcast-align", "-Wundef", "-O2", "-c"]
# math.h functions of double precision: none may be called by a float32 core
DOUBLE_MATH = {"pow", "sqrt", "sin", "cos", "sincos", "atan2", "asin", "acos", "exp", "log",
               "floor", "fabs", "fmin", "fmax", "copysign", "tan", "atan"}


@pytest.fixture(scope="module")
def trees(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Each law generated through the CLI, as a user runs it."""
    root = tmp_path_factory.mktemp("law_cores")
    out = {}
    for name in NAMES:
        d = root / name
        assert main(["generate", "--law", name, "-o", str(d)]) == 0, name
        out[name] = d
    return out


def test_laws_lists_every_built_in_law(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["laws"]) == 0
    text = capsys.readouterr().out
    for name in ("ctsmbaadc", *NAMES):
        assert re.search(rf"^{name}: ", text, re.M), name


@pytest.mark.parametrize("name", NAMES)
def test_generate_then_verify_exits_0(name: str, trees: dict[str, Path],
                                      capsys: pytest.CaptureFixture[str]) -> None:
    d = trees[name]
    prefix = name  # law_prefix: the law's name for the built-in design
    assert sorted(p.name for p in (d / "c").iterdir()) == sorted(
        f"{prefix}_{p}{m}.{e}" for p in ("f32", "f64") for m in ("", "_module")
        for e in ("c", "h"))
    assert law_of_core(d / "c" / f"{prefix}_f32.h") == name
    capsys.readouterr()
    assert main(["verify", str(d), "--cases", "1000"]) == 0
    out = capsys.readouterr().out
    assert "verify: PASSED" in out
    # both precisions against the graph and the numpy oracle (every built-in law has one)
    for prec in ("f32", "f64"):
        for ref in ("casadi graph", "numpy oracle"):
            assert f"c/{prefix}_{prec}.c ({prec}) vs {ref}: PASS" in out, (prec, ref)


@pytest.mark.parametrize("name", NAMES)
def test_f32_core_is_single_precision_under_strict_flags(name: str, trees: dict[str, Path],
                                                          tmp_path: Path) -> None:
    src = trees[name] / "c" / f"{name}_f32.c"
    obj = tmp_path / "core.o"
    r = subprocess.run([CC, *STRICT, str(src), "-o", str(obj)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    called = set(undefined_symbols(obj))
    assert not called & DOUBLE_MATH, sorted(called & DOUBLE_MATH)
    text = src.read_text()
    assert "double" not in text, "a float32 core names double"


def test_verify_fails_on_a_core_that_is_not_its_law(tmp_path: Path) -> None:
    """A core printed from a mutated law (torque 0.1 % high) fails against the true law's
    graph and oracle: the comparison can fail."""
    law = get("bssmc")

    def step(B, opts, x, sig, h, p):  # noqa: ANN001, ANN202
        nxt, out = law.step(B, opts, x, sig, h, p)
        return nxt, {**out, "torque": [1.001 * t for t in out["torque"]]}

    d = default_design()
    mutant = dataclasses.replace(law, step=step)
    write_tree(generate_law_files(mutant, d, {"omega": (10.0, 10.0, 5.0)}), tmp_path / "m")
    report = verify_law(d, law, tmp_path / "m", n=500)
    assert not report.ok
    bad = {(c.precision, c.reference) for c in report.comparisons if not c.ok}
    assert bad == {(p, r) for p in ("f32", "f64") for r in ("casadi graph", "numpy oracle")}


@pytest.mark.parametrize("name", NAMES)
def test_landed_core_commands_no_torque(name: str, trees: dict[str, Path]) -> None:
    """Landed at rest with a 0.1 rad roll set-point: every torque output is zero, the
    normalised torque PX4's allocator takes included (and not before landing)."""
    law = get(name)
    g = core_graphs(law, law.options(default_design()))
    lib = compile_shared(trees[name] / "c" / f"{name}_f64.c", trees[name] / f"lib{name}.so")
    c = CController(lib, "f64", name, CoreLayouts.of(g))
    assert c.init(None) == 0
    q, q_sp = (1.0, 0.0, 0.0, 0.0), (math.cos(0.05), math.sin(0.05), 0.0, 0.0)
    flying = c.step(q, (0.0, 0.0, 0.0), q_sp, 0.0025)
    assert abs(flying["torque_norm"][0]) > 1e-3  # the set-point asks for roll torque
    out = c.step(q, (0.0, 0.0, 0.0), q_sp, 0.0025, landed=True)
    assert c.last_status == 0
    for block in ("torque", "torque_cmd", "torque_norm"):
        assert np.all(out[block] == 0.0), (block, out[block])
