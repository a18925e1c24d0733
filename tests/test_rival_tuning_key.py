"""The equal-effort rule's cache key (designer.sim.rival_tuning: ``_setup_key`` in this process,
``rival_key`` on disk) holds what the rule reads of a design and nothing else: two designs that
differ only in the law they name share one key and one tuning (``generate --law X`` for every
law of one design tunes once); a design differing in a field the rule flies (a gain, a law
section's row) does not.  The grid search is a counting stand-in: no flight is flown."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
from conftest import with_section

import designer.sim.controllers as ctl
import designer.sim.rival_tuning as rt
from designer.design import default_design


def _gains(setup: rt.TuningSetup) -> rt.RivalGains:
    per = {name: (1.0, 2.0, 3.0) for name in ctl.RIVALS}
    return rt.RivalGains(per, (0.1, 0.2, math.inf), dict(per), (1.0, 2.0, 3.0), dict(per),
                         setup=setup.label, scenario=setup.scenario.name,
                         plant=setup.plant.kind)


@pytest.fixture
def counted(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> list:
    """The grid search replaced by a stand-in that counts its calls; the cache in tmp_path;
    the in-process memo emptied."""
    monkeypatch.setenv("DESIGNER_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(rt, "_TUNED", {})
    calls: list = []

    def fake(design, setup):  # noqa: ANN001, ANN202 - _tune_rivals' signature
        calls.append(design.law)
        return _gains(setup)

    monkeypatch.setattr(rt, "_tune_rivals", fake)
    return calls


def _keys(design, setup: rt.TuningSetup) -> tuple:  # noqa: ANN001 - a Design
    k = rt._setup_key(design, setup)
    return k, rt.rival_key(design, repr(k[1:]))


def test_designs_differing_only_in_law_share_one_key() -> None:
    d, setup = default_design(), rt.judged_setup()
    base = _keys(d, setup)
    for law in ("bssmc", "tc_explicit", "px4_cascade", "laws/mine.py"):
        assert _keys(dataclasses.replace(d, law=law), setup) == base, law
    assert base[0][0] == d.digest()  # the paper's law's key is as before (its disk entries)


def test_a_field_the_rule_reads_is_in_the_key() -> None:
    d, setup = default_design(), rt.judged_setup()
    base = _keys(d, setup)
    others = [with_section(d, "controller", k1=(41.0, 30.0, 30.0)),
              with_section(d, "vehicle", torque_max=(0.5, 0.5, 0.2)),
              dataclasses.replace(d, law_values=(("bssmc.omega", (5.0, 5.0, 5.0)),))]
    for other in others:
        k = _keys(other, setup)
        assert k[0] != base[0] and k[1] != base[1]
    assert _keys(d, dataclasses.replace(setup, seed=7))[0] != base[0]


def test_one_tuning_for_every_law_of_a_design(counted: list) -> None:
    d, setup = default_design(), rt.judged_setup()
    first = rt.tune_rivals(d, setup)
    for law in ("bssmc", "bssmc_sign", "tc", "tc_explicit", "anftsmc"):
        assert rt.tune_rivals(dataclasses.replace(d, law=law), setup) is first
    rt._TUNED.clear()  # a new process: the disk entry serves another law's design too
    assert rt.tune_rivals(dataclasses.replace(d, law="tc"), setup) == first
    rt.tune_rivals(with_section(d, "controller", k1=(41.0, 30.0, 30.0)), setup)
    assert counted == ["ctsmbaadc", "ctsmbaadc"]
