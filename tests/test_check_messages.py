"""Check rows name the design key that makes them fail, and point their fix the right way.

Designs that load but are wrong at the extremes of their ranges (observer.L at 1e6, a linear
zone of 1e300, an output low-pass of 1e-300 Hz or 2 Hz): each failing row says which key and in
which direction to move it; "fix the failures above first" only under a FAIL row.
"""

from __future__ import annotations

import pytest
from conftest import with_section

from designer.analysis import Verdict, run_checks
from designer.analysis.deployed import check_deployed, float32_overflows
from designer.analysis.discrete import check_discrete
from designer.analysis.linear_zone import check_small_signal
from designer.analysis.observer import check_observer
from designer.design import default_design

D = default_design()


@pytest.mark.parametrize("L", [1e6, 100.0, (1e6, 1.2, 1.2)])
def test_ftdo_too_large_L_is_told_to_fall(L):
    r = check_observer(with_section(D, "observer", L=L))
    assert r.verdict is Verdict.FAIL
    assert r.fix.startswith("lower observer.L"), r.fix
    assert "raise observer.L" not in r.fix and "raise L" not in r.fix
    if isinstance(L, tuple):
        assert "on roll" in r.fix


@pytest.mark.parametrize("L", [1e-4, 0.1, (1.2, 0.01, 1.2)])
def test_ftdo_too_small_L_is_told_to_rise(L):
    r = check_observer(with_section(D, "observer", L=L))
    assert r.verdict is Verdict.FAIL
    assert r.fix.startswith("raise observer.L"), r.fix
    if isinstance(L, tuple):
        assert "on pitch" in r.fix


def test_discrete_names_a_chattering_observer():
    r = check_discrete(with_section(D, "observer", L=1e6))
    assert r.verdict is Verdict.FAIL
    assert "observer.L = 1e+06 is too large" in r.fix and "lower observer.L" in r.fix, r.fix
    assert "k1/k2" not in r.fix


@pytest.mark.parametrize(("section", "changes", "key"), [
    ("controller", {"linear_zone": (1e300, 1e300)}, "controller.linear_zone"),
    ("controller", {"linear_zone": (0.02, 1e300)}, "controller.linear_zone"),
    ("controller", {"torque_cutoff": (1e-300,) * 3}, "controller.torque_cutoff"),
    ("controller", {"torque_cutoff": (0.0, 0.0, 2.0)}, "controller.torque_cutoff"),
    ("controller", {"torque_cutoff": (0.01,) * 3}, "controller.torque_cutoff"),
])
def test_discrete_names_the_key_whose_removal_passes(section, changes, key):
    r = check_discrete(with_section(D, section, **changes))
    assert r.verdict is Verdict.FAIL
    assert "the same flight passes (settles in" in r.fix and f"without {key} =" in r.fix, r.fix
    assert "raise k1/k2" not in r.fix


def test_discrete_generic_fix_follows_the_failure():
    """Gains 10x: an oscillation, told to lower the gains (not to raise them)."""
    r = check_discrete(with_section(D, "controller", k1=(400.0, 300.0, 300.0)))
    assert r.verdict is Verdict.FAIL
    assert r.fix.startswith("the loop oscillates: lower k1/k2"), r.fix


@pytest.mark.parametrize(("changes", "key"), [
    ({"linear_zone": (1e300, 1e300)}, "controller.linear_zone = [1e+300, 1e+300]"),
    ({"linear_zone": (1e-300, 0.2)}, "controller.linear_zone = [1e-300, 0.2]"),
    ({"torque_cutoff": (1e-300, 0.0, 0.0)}, "controller.torque_cutoff = [1e-300, 0, 0]"),
])
def test_deployed_names_the_key_that_overflows_float(changes, key):
    design = with_section(D, "controller", **changes)
    assert [k for k, _ in float32_overflows(design)][0].startswith(key)
    r = check_deployed(design)
    assert r.verdict is Verdict.FAIL
    assert key in r.value and "overflows float32" in r.value, r.value
    assert "above" not in r.fix and r.fix, r.fix


def test_no_overflow_on_the_builtin_design():
    assert float32_overflows(D) == []


def test_small_signal_without_rate_lead_is_not_told_to_widen():
    r = check_small_signal(with_section(D, "controller", linear_zone=(0.02, 1e300)))
    assert r.verdict is Verdict.WARN
    assert "no phase lead" in r.fix and "narrow eps_r" in r.fix, r.fix
    assert "widen controller.linear_zone" not in r.fix


def test_small_signal_warns_on_a_zone_too_wide_to_settle():
    r = check_small_signal(with_section(D, "controller", linear_zone=(1e300, 1e300)))
    assert r.verdict is Verdict.WARN
    assert "narrow controller.linear_zone" in r.fix, r.fix
    assert check_small_signal(with_section(D, "controller",
                                           linear_zone=(0.02, 0.2))).verdict is Verdict.PASS


@pytest.mark.parametrize(("section", "changes"), [
    ("controller", {"linear_zone": (1e300, 1e300)}),
    ("controller", {"torque_cutoff": (1e-300,) * 3}),
    ("controller", {"k1": (-40.0, 30.0, 30.0)}),
])
def test_fix_the_failures_above_only_under_a_failure(section, changes):
    rows = run_checks(with_section(D, section, **changes))
    for k, r in enumerate(rows):
        if "failures above" in r.fix:
            assert any(p.verdict is Verdict.FAIL for p in rows[:k]), (r, rows[:k])
    assert any("failures above" in r.fix for r in rows) == (changes.get("k1") is not None)
