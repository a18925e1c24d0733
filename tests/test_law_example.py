"""docs/laws.md's worked example, run exactly as documented: the commands of its `sh` block,
in a folder holding docs/examples/pd_law.py as pd_law.py, each exiting 0, and what the text
says of their results; no file of the package is touched to add the law."""

from __future__ import annotations

import json
import re
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest
from test_px4_law_modules import _fields, _run_harness, _syntax_check

from designer import laws
from designer.cli import main
from designer.codegen import generate_law_files
from designer.codegen.law_core import render_law_c
from designer.codegen.px4 import APIS, law_module_names
from designer.design import default_design
from designer.laws.loading import load, resolve
from designer.sim.cstep import BUILD_OMEGA

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "laws.md"
EXAMPLE = ROOT / "docs" / "examples" / "pd_law.py"


def documented_commands() -> list[str]:
    """The designer commands of the worked example's sh block, in order."""
    text = DOC.read_text()
    part = text.split("## Worked example", 1)[1]
    block = re.search(r"```sh\n(.*?)```", part, re.S)
    assert block, "docs/laws.md: the worked example has no sh block"
    lines = [ln.strip() for ln in block.group(1).splitlines() if ln.strip()]
    assert lines and all(ln.startswith("designer ") for ln in lines), lines
    return lines


def test_the_worked_example_runs_as_documented(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    shutil.copy(EXAMPLE, tmp_path / "pd_law.py")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(laws, "USER_LAWS", {})  # what `simulate` registers stays here
    outputs = {}
    for line in documented_commands():
        argv = shlex.split(line)[1:]
        code = main(argv)
        out = capsys.readouterr()
        assert code == 0, (line, out.err[-2000:])
        outputs[argv[0]] = out.out
    assert "pd: PD attitude law" in outputs["laws"]
    design = (tmp_path / "design.toml").read_text()
    assert 'law = "pd_law.py"' in design and "[pd]" in design and "# kp = ..." in design
    check = outputs["check"]
    rho = re.search(r"Linear closed loop\s+PASS\s+spectral radius ([0-9.]+)", check)
    assert rho and round(float(rho.group(1)), 2) == 0.98, check  # the doc's figure
    assert re.search(r"Discrete closed loop\s+PASS.*settled at 0\.73 s", check), check
    pm = re.findall(r"PM (\d+) deg at ([0-9.]+) Hz", " ".join(check.split()))  # wrapped
    assert [(int(a), round(float(f), 1)) for a, f in pm] == [(45, 2.6)] * 3, check  # the doc's
    assert re.search(r"Deployed closed loop\s+PASS\s+settles to 1 deg in 0\.53 s", check), check
    assert re.search(r"PX4 names\s+PASS\s+module pd_att_control", check), check
    assert "0 FAIL" in check and "0 WARN" in check
    for rel in ("c/pd_f32.c", "c/pd_f64.c", "px4/pd_att_control/pd_f32.c",
                "px4/pd_att_control/module.yaml"):
        assert (tmp_path / "out" / rel).is_file(), rel
    assert "PDL_KP_R" in (tmp_path / "out" / "px4" / "pd_att_control" / "module.yaml").read_text()
    ver = outputs["verify"]
    assert "verify: PASSED" in ver
    for rel in ("c/pd_f32.c (f32)", "c/pd_f64.c (f64)", "px4/pd_att_control/pd_f32.c (f32)"):
        for ref in ("casadi graph", "numpy oracle"):
            assert f"{rel} vs {ref}: PASS" in ver, (rel, ref)
    # simulate: the law's row beside the paper's, its error settled as the doc says
    sim = outputs["simulate"]
    label = "PD attitude law with model feed-forward (pd)"
    row = re.search(rf"^\| {re.escape(label)} \| ([0-9.e-]+) \(\d\) \| ([0-9.e-]+) \(\d\) "
                    rf"\| ([0-9.e-]+) \(\d\) \|", sim, re.M)
    assert row and "| CTSMBAADC | " in sim, sim
    assert [round(float(x), 3) for x in row.groups()] == [0.018, 0.017, 0.015]  # the doc's ISE
    rms = re.search(rf"^\| stabilisation \| {re.escape(label)} \| ([0-9.e-]+) / ([0-9.e-]+) / "
                    r"([0-9.e-]+) \|", sim, re.M)
    assert rms and all(float(x) < 0.01 for x in rms.groups()), sim  # after 2 s, the doc's
    flown = json.loads((tmp_path / "sim" / "results.json").read_text())["metrics"]
    settled = flown["stabilisation"]["pd"]["settling_time"]  # last time outside 0.1 deg
    assert list(flown["stabilisation"]) == ["ctsmbaadc", "pd"]
    assert max(settled) < 1.0 and round(max(settled), 1) == 0.7, settled
    # what it flew is the float core `generate` wrote (the simulator's source of its library)
    d, law = load(tmp_path / "design.toml")
    flown_c = render_law_c(law, d, {"omega": BUILD_OMEGA})
    for rel in ("c/pd_f32.c", "c/pd_f32.h"):
        assert flown_c[rel] == (tmp_path / "out" / rel).read_text(), rel


def test_adding_the_law_touches_no_file_of_the_package() -> None:
    """The example is not registered anywhere in the package: no module names it."""
    git = shutil.which("git")
    if git is None or not (ROOT / ".git").exists():
        pytest.skip("needs the git checkout to list the package's files")
    files = subprocess.run([git, "ls-files", "designer", "templates"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.split()
    for rel in files:
        text = (ROOT / rel).read_text(errors="replace")
        assert "pd_law" not in text and '"pd"' not in text, rel


def test_the_examples_px4_module_builds_and_runs_in_the_mock_px4(tmp_path: Path) -> None:
    """The worked example's module, as `designer generate` writes it, compiled with PX4's
    warnings as errors against tests/px4_mock (both PX4 APIs) and flown through the mock
    scenario of every law's module: a roll set-point gives roll torque only, stale and
    non-finite inputs and landing give zero torque, parameters are bounded by the table."""
    law = resolve(str(EXAMPLE))
    assert law is not None and law.name == "pd"
    d = default_design()
    n = law_module_names(law, d)
    assert (n.module, n.param_prefix) == ("pd_att_control", "PDL")
    for api in APIS:
        files = generate_law_files(law, d, {}, px4_api=api)
        _syntax_check(files, n.module, n.cls, f"{n.c_prefix}_f32", api, tmp_path / api)
    out = _run_harness(law, tmp_path)
    tx, ty, tz = _fields(out["ACTIVE"])["torque"]
    assert 0.0 < tx <= 1.0 and ty == 0.0 and tz == 0.0
    for key in ("STALE_ATTITUDE", "NONFINITE", "LANDED"):
        assert _fields(out[key])["torque"] == [0.0, 0.0, 0.0], key
    assert "ERROR PDL_TQ_MAX_R = -1 is below its minimum 0.0001" in out["_log"]
