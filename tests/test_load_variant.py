"""The smooth variant of the load scenario (docs/load_variant.toml,
docs/results/load_variant.md "Load scenario: the smooth variant"), and the bound that says why
its yaw cannot also be as smooth as PX4's.

Properties claimed on the load scenario, realistic rigid plant, the generated f32 C flown, over
three noise realisations (one run of three flights, seed 0; the three controllers see the same
draws): against the paper's law, on every axis ISE <= 1.10x and IADU <= 1/3; against PX4's
cascade, roll and pitch motor IADU <= PX4's; the yaw motor IADU at most 2.9 N m (what it is
measured to cost, 2.59-2.63: a ceiling, so a smoother yaw passes).  The yaw bound: a rigid yaw
axis with no noise, lag or delay needs more yaw torque variation than PX4's cascade spends for
an ISE within 10 % of the paper's law, and no flight beats the bound (its yaw ISE is at least
the least ISE the bound certifies for the yaw torque variation it spent).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from designer.analysis import has_failure, run_checks
from designer.design import default_design, load_design
from designer.sim.kernel import simulate_compiled
from designer.sim.run import plant_config
from designer.sim.scenarios import load_steps

ROOT = Path(__file__).resolve().parents[1]
VARIANT = ROOT / "docs" / "load_variant.toml"


def _search() -> ModuleType:
    path = ROOT / "benchmarks" / "load_variant_search.py"
    spec = importlib.util.spec_from_file_location("load_variant_search", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


FLIGHTS = 3  # noise realisations, flown as one run (the cost of about one flight)


def _fly(design, controller: str = "ctsmbaadc") -> dict[str, np.ndarray]:
    """(FLIGHTS, 3) ISE, IADU and motor IADU per flight and axis."""
    a = simulate_compiled(design, load_steps(), plant_config("rigid"), n=FLIGHTS, seed=0,
                          controller=controller).acc
    return {"ise": a.ise, "iadu": a.iadu, "mot": a.iadu_applied}


@pytest.fixture(scope="module")
def flights() -> dict[str, dict[str, np.ndarray]]:
    return {"variant": _fly(load_design(VARIANT)), "paper": _fly(default_design()),
            "px4": _fly(default_design(), "px4")}


def test_variant_keeps_the_accuracy_at_a_third_of_the_iadu(flights) -> None:
    v, p = flights["variant"], flights["paper"]
    assert np.all(v["ise"] <= 1.10 * p["ise"]), v["ise"] / p["ise"]
    assert np.all(v["iadu"] <= p["iadu"] / 3.0), v["iadu"] / p["iadu"]


def test_variant_motors_roll_pitch_within_px4_yaw_within_its_cost(flights) -> None:
    v, x = flights["variant"], flights["px4"]
    assert v["ise"].shape == (FLIGHTS, 3) and np.ptp(v["ise"][:, 2]) > 0.0  # distinct draws
    assert np.all(v["mot"][:, :2] <= x["mot"][:, :2]), v["mot"] / x["mot"]
    # yaw: at most what it is measured to cost (2.62 N m, docs/results/load_variant.md)
    assert np.all(v["mot"][:, 2] <= 2.9), v["mot"]


def test_variant_passes_the_checks() -> None:
    assert not has_failure(run_checks(load_design(VARIANT)))


def test_yaw_bound_needs_more_torque_variation_than_px4_spends(flights) -> None:
    lvs = _search()
    p, x, v = flights["paper"], flights["px4"], flights["variant"]
    spent = x["mot"][:, 2]  # the bound falls with the budget: the largest is the weakest
    achieved, certified = lvs.yaw_bound(float(spent.max()))
    assert certified <= achieved <= certified * (1 + 1e-3)  # the dual closes the gap
    assert np.all(certified > 1.10 * p["ise"][:, 2])
    # and a budget 1.3x PX4's is enough for the ideal axis: the bound is not vacuous
    assert np.all(lvs.yaw_bound(1.3 * float(spent.min()))[1] < 1.10 * p["ise"][:, 2])
    # no flight beats the bound: the least certified ISE at the smallest yaw torque variation
    # any variant flight spent (the bound falls with the budget) is at most every one's ISE
    assert lvs.yaw_bound(float(v["mot"][:, 2].min()))[1] <= v["ise"][:, 2].min()
