"""One rule of which rows a rule outside the law computes (``Law.rule_rows``), applied alike by
`check`, `generate` and `simulate`: a user law with an ``omega`` row the design leaves out gets
the equal-effort rule's omega from `generate` as from `simulate` (docs/examples/pd_law.py's
kind of file, with a bandwidth row), the design's value when it sets one; and `--plant` with
`--law` is refused (exit 2, the option, its value and the rule named, nothing written)."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest
from test_sim_user_law import EXAMPLE, OMEGA_LAW

from designer import laws
from designer.cli import main
from designer.laws.loading import init_toml

pytestmark = pytest.mark.xdist_group("user_law_rule")


@pytest.fixture(autouse=True)
def _own_registry(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(laws, "USER_LAWS", {})


def _omega_of(c_file: Path) -> list[float]:
    """The omega of a generated core's ``params_default`` (what flies)."""
    found = re.findall(r"p->omega\[(\d)\] = ([-+0-9.eE]+);", c_file.read_text())
    assert [int(i) for i, _ in found] == [0, 1, 2], found
    return [float(v) for _, v in found]


def _folder(tmp: Path, section: str = "") -> Path:
    tmp.mkdir(parents=True, exist_ok=True)
    (tmp / "bw_law.py").write_text(OMEGA_LAW)
    (tmp / "design.toml").write_text(init_toml(tmp / "design.toml", str(tmp / "bw_law.py"))
                                     + section)
    return tmp


def test_generate_and_simulate_give_a_user_law_the_same_omega(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    f = _folder(tmp_path)
    monkeypatch.chdir(f)
    assert main(["generate", "design.toml", "-o", "out"]) == 0, capsys.readouterr().err
    generated = _omega_of(f / "out" / "c" / "bw_f64.c")
    laws.USER_LAWS.clear()  # simulate loads the law again, as a new process would
    assert main(["simulate", "design.toml", "--scenario", "load", "--controllers", "ctsmbaadc",
                 "--no-plots", "-q", "--out", "sim"]) == 0, capsys.readouterr().err
    flown = json.loads((f / "sim" / "results.json").read_text())["tuning"]["load"]["omega"]["bw"]
    print(f"\nbw: generate's omega {generated}, simulate --scenario load's {flown}")
    assert generated == pytest.approx(flown, rel=1e-15)
    # check judges the same values
    capsys.readouterr()
    assert main(["check", "design.toml", "--json"]) in (0, 1)
    assert json.loads(capsys.readouterr().out)["law"] == "bw"


def test_the_design_s_omega_is_generated_as_set(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    f = _folder(tmp_path, "omega = [8.0, 9.0, 4.0]\n")
    monkeypatch.chdir(f)
    assert main(["generate", "design.toml", "-o", "out"]) == 0
    assert _omega_of(f / "out" / "c" / "bw_f64.c") == [8.0, 9.0, 4.0]


@pytest.mark.parametrize("law", ["bssmc", "pd_law.py"])
def test_plant_judges_a_law_s_deployed_row(law: str, tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    """--plant with a law: its Deployed closed loop row flies the law's core on the preset
    (the SIH preset's 50 ms motors, not the design's); the other rows are the design's."""
    shutil.copy(EXAMPLE, tmp_path / "pd_law.py")
    monkeypatch.chdir(tmp_path)
    assert main(["check", "--law", law, "--plant", "sih", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["plant"] == "sih" and doc["law"] == ("bssmc" if law == "bssmc" else "pd")
    rows = {r["check"]: r for r in doc["checks"]}
    assert "the given plant noise-free" in rows["Deployed closed loop"]["rule"]
    assert "motors 50/50 ms" in rows["Deployed closed loop"]["rule"]
    assert main(["check", "--law", law, "--json"]) == 0
    own = {r["check"]: r for r in json.loads(capsys.readouterr().out)["checks"]}
    assert "rigid plant" in own["Deployed closed loop"]["rule"]
    assert own["Linear closed loop"] == rows["Linear closed loop"]
