"""`designer check --plant NAME` (issue 26, item 3): the plant-dependent rows (Deployed closed
loop, Limit cycle) judge the design on that simulator preset; the built-in design's yaw cycle
on PX4's SIH quad (50 ms motors) is predicted at 4-5 Hz and fails the Limit cycle row, so
`generate --plant sih` refuses it; the check cache keeps each plant's rows apart."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from designer.analysis.runner import check_key
from designer.cli import main
from designer.design import default_design
from designer.sim.run import plant_config


def _rows(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, dict]:
    code = main(["check", "--json", *argv])
    doc = json.loads(capsys.readouterr().out)
    return code, doc


def test_check_on_the_sih_plant_predicts_the_yaw_cycle(capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    code, doc = _rows(capsys, "--plant", "sih")
    assert code == 1 and doc["plant"] == "sih" and not doc["ok"]
    rows = {r["check"]: r for r in doc["checks"]}
    lc = rows["Limit cycle"]
    assert lc["verdict"] == "FAIL"
    hz = float(re.search(r"yaw cycle ([0-9.]+) Hz", lc["value"]).group(1))
    assert 4.0 <= hz <= 5.0, lc["value"]
    dep = rows["Deployed closed loop"]
    assert "motors 50/50 ms" in dep["rule"], dep["rule"]  # SIH's motors, not the design's 20 ms
    assert dep["verdict"] in ("WARN", "FAIL")
    # the design's own plant: the cycle is the 9 Hz one at 20 ms motors, a WARN
    code, doc = _rows(capsys)
    own = {r["check"]: r for r in doc["checks"]}["Limit cycle"]
    assert code == 0 and own["verdict"] == "WARN" and "plant" not in doc
    assert "motors 20 ms" in {r["check"]: r for r in doc["checks"]}["Deployed closed loop"]["rule"]


def test_generate_on_the_sih_plant_refuses(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "g"
    assert main(["generate", "--plant", "sih", "-o", str(out)]) == 1
    assert "check failed: Limit cycle" in capsys.readouterr().err and not out.exists()
    assert main(["generate", "--plant", "sih", "-o", str(out), "--ignore-checks"]) == 0


def test_each_plant_has_its_own_cache_entry() -> None:
    d = default_design()
    keys = {check_key(d), check_key(d, plant_config("sih")), check_key(d, plant_config("rigid"))}
    assert len(keys) == 3
