"""The rival-gain cache (rival_key, used by tune_rivals, on designer.cache): a second process (here:
the in-process memo cleared) reads the gains the first computed, equal field by field; another
design or tuning setup is a miss; a damaged entry is recomputed and rewritten; inf (a diverged
grid point) survives the round trip."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
from conftest import with_section

import designer.sim.controllers as ctl
import designer.sim.rival_tuning as rt
from designer.design import default_design


def _gains(design, setup) -> rt.RivalGains:
    k = float(design.controller.k1[0])
    per = {name: (k, 2.0, 3.0) for name in ctl.RIVALS}
    return rt.RivalGains(per, (0.1, 0.2, math.inf), {n: (0.1, 0.2, math.inf) for n in per},
                          (1.0, 2.0, 3.0), {n: (1.5, 2.5, 3.5) for n in per},
                          setup=setup.label, scenario=setup.scenario.name,
                          plant=setup.plant.kind)


@pytest.fixture
def counted(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> list:
    """The grid search replaced by a fast stand-in that counts its calls; the cache in
    tmp_path; the in-process memo emptied."""
    monkeypatch.setenv("DESIGNER_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(rt, "_TUNED", {})
    calls: list = []

    def fake(design, setup):
        calls.append((design.digest(), setup.label))
        return _gains(design, setup)

    monkeypatch.setattr(rt, "_tune_rivals", fake)
    return calls


def test_a_second_process_reads_the_gains_the_first_computed(counted, tmp_path):
    d, setup = default_design(), rt.ideal_setup()
    first = rt.tune_rivals(d, setup)
    rt._TUNED.clear()  # a new process: only the disk entry is left
    again = rt.tune_rivals(d, setup)
    assert len(counted) == 1 and again == first and again is not first
    assert math.isinf(again.target_ise[2])
    assert len(list((tmp_path / "cache" / "rivals").glob("*.json"))) == 1


def test_another_design_or_setup_is_a_miss(counted):
    d = default_design()
    rt.tune_rivals(d, rt.ideal_setup())
    rt.tune_rivals(with_section(d, "controller", k1=(41.0, 30.0, 30.0)), rt.ideal_setup())
    rt.tune_rivals(d, dataclasses.replace(rt.ideal_setup(), seed=7))
    assert len(counted) == 3


@pytest.mark.parametrize("damage", ["", "{", "[1, 2]", '{"omega": {}}'])
def test_a_damaged_entry_is_recomputed_and_rewritten(counted, tmp_path, damage):
    d, setup = default_design(), rt.ideal_setup()
    first = rt.tune_rivals(d, setup)
    (entry,) = (tmp_path / "cache" / "rivals").glob("*.json")
    entry.write_text(damage)
    rt._TUNED.clear()
    assert rt.tune_rivals(d, setup) == first and len(counted) == 2
    rt._TUNED.clear()
    assert rt.tune_rivals(d, setup) == first and len(counted) == 2  # rewritten, read again
