"""observer.L per axis: one number (every axis, the paper) or [roll, pitch, yaw].

Properties relied on (docs/derivation.md, "L per axis"): a number and the same number three
times are the same law (bit for bit in the generated step); each axis's observer runs with
its own gains rho1 L_i^(1/3), rho2 L_i^(1/2), rho3 L_i, in the C and in the independent numpy
reference alike; the FTDO row checks every distinct L and names the axis of the worst; the
key's rules name it; the file round-trips, writing a number when it was one; and on the SIH
preset a larger roll/pitch L learns the 117 g load faster without bringing back the yaw peak
a larger L on yaw does.
"""

from __future__ import annotations

import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from designer import law
from designer.analysis.observer import check_observer
from designer.attitude import quaternion_from_euler
from designer.build import CController
from designer.design import (
    DesignError,
    default_design,
    design_from_dict,
    design_to_toml,
    load_design,
)
from designer.reference import Reference
from designer.sim.cstep import library

D = default_design()
SMOOTH = Path(__file__).resolve().parents[1] / "docs" / "sih_smooth" / "design.toml"


def _L(d, L):
    return replace(d, observer=replace(d.observer, L=L))


def test_a_number_is_every_axis_and_the_file_round_trips():
    assert D.observer.L == 1.2 and D.observer.L_axes == (1.2, 1.2, 1.2)
    assert law.params_vector(_L(D, (1.2, 1.2, 1.2))) == law.params_vector(D)
    text = design_to_toml(D)
    assert "\nL = 1.2  #" in text  # still written as one number
    d = _L(D, (3.0, 3.0, 0.5))
    back = design_from_dict(tomllib.loads(design_to_toml(d)))
    assert back.observer.L == (3.0, 3.0, 0.5) and back == d
    assert D.digest() == design_from_dict(tomllib.loads(text)).digest()


@pytest.mark.parametrize("value, words", [
    ("big", "must be a number or an array of 3 numbers [roll, pitch, yaw]"),
    (True, "must be a number or an array of 3 numbers"),
    ([1.0, 2.0], "must be an array of 3 numbers"),
    ([1.0, "x", 2.0], "observer.L[1] = \"x\": must be a number"),
    ([1.0, float("nan"), 2.0], "observer.L[1] = nan: must be finite"),
])
def test_bad_values_are_refused_naming_the_key(value, words):
    data = tomllib.loads(design_to_toml(D))
    data["observer"]["L"] = value
    with pytest.raises(DesignError) as exc:
        design_from_dict(data)
    assert "observer.L" in str(exc.value) and words in str(exc.value)


def test_each_axis_runs_its_own_gains_in_the_c_and_the_reference():
    """The compiled f64 step against the numpy reference, per-axis L, 300 random samples;
    and the same number three times gives the scalar design's outputs bit for bit."""
    d = _L(D, (4.0, 1.2, 0.3))
    rng = np.random.default_rng(1)
    c = CController(library(d, "f64"), "f64")
    ref = Reference(d)
    assert c.init() == 0
    st = None
    worst = 0.0
    for _ in range(300):
        eta = rng.uniform(-0.3, 0.3, 3)
        q, om = quaternion_from_euler(eta), rng.normal(size=3)
        q_sp = quaternion_from_euler(eta + rng.normal(size=3) * 0.1)
        out = c.step(q, om, q_sp, d.dt)
        st, want = ref.step(st if st is not None else ref.init(q, om), q, om, q_sp, d.dt)
        worst = max(worst, float(np.max(np.abs(out["d_hat"] - want["d_hat"]))))
    assert worst < 1e-9
    lam = np.array(law.build_graphs(d).derive(law.params_vector(d))).ravel()
    off = law.DERIVED.offset("lam")
    for i, Li in enumerate((4.0, 1.2, 0.3)):
        rho = d.observer.rho
        want = [rho[0] * Li ** (1 / 3), rho[1] * Li ** 0.5, rho[2] * Li]
        assert lam[off + 3 * i:off + 3 * i + 3] == pytest.approx(want, rel=1e-15)
    a = CController(library(D, "f64"), "f64")
    b = CController(library(_L(D, (1.2, 1.2, 1.2)), "f64"), "f64")
    assert a.init() == 0 and b.init() == 0
    for _ in range(50):
        q = quaternion_from_euler(rng.uniform(-0.3, 0.3, 3))
        om, q_sp = rng.normal(size=3), quaternion_from_euler(rng.uniform(-0.3, 0.3, 3))
        oa, ob = a.step(q, om, q_sp, D.dt), b.step(q, om, q_sp, D.dt)
        assert all(np.array_equal(oa[k], ob[k]) for k in oa)


def test_the_ftdo_row_checks_every_distinct_L_and_names_the_worst():
    one = check_observer(D)
    assert "(roll" not in one.value and one.verdict.name == "PASS"
    slow = check_observer(_L(D, (0.05, 1.2, 1.2)))
    assert slow.verdict.name == "FAIL" and "(roll, L 0.05)" in slow.value
    # yaw's step is the load's share of the yaw authority (1.57 rad/s^2 here, not 11.1):
    # L 0.05 learns it within 10 s, L 0.02 does not
    assert check_observer(_L(D, (1.2, 1.2, 0.05))).verdict.name == "PASS"
    slow_yaw = check_observer(_L(D, (1.2, 1.2, 0.02)))
    assert slow_yaw.verdict.name == "FAIL" and "(yaw, L 0.02)" in slow_yaw.value
    same = check_observer(_L(D, (1.2, 1.2, 1.2)))
    assert same.value == one.value  # one distinct L: the scalar design's row


def test_on_the_sih_preset_a_larger_roll_pitch_L_learns_the_load_faster():
    """The smooth SIH variant (L 0.5) against the same with L [3, 3, 0.5]: the roll ISE of
    the 117 g load scenario falls by more than 3x (measured 0.274 -> 0.060), and the hover
    keeps no torque peak above 1 Hz at seed 0 (L 3 on yaw too brings one back, measured
    1.56 Hz)."""
    from designer.sim.kernel import simulate_compiled
    from designer.sim.run import flight_metrics, limit_cycles, plant_config
    from designer.sim.scenarios import get_scenario

    base = load_design(SMOOTH)
    cfg = plant_config("sih")
    ise = {}
    for name, L in (("scalar", base.observer.L), ("axes", (3.0, 3.0, base.observer.L))):
        d = _L(base, L)
        ise[name] = flight_metrics(simulate_compiled(d, get_scenario("load"), cfg, n=1,
                                                     seed=0, record=True))["ise"]
        if name == "axes":
            hover = simulate_compiled(d, get_scenario("hover"), cfg, n=1, seed=0, record=True)
            assert limit_cycles(hover) == [None, None, None]
    print(f"roll ISE {ise['scalar'][0]:.4g} -> {ise['axes'][0]:.4g}")
    assert ise["axes"][0] < ise["scalar"][0] / 3.0


def test_the_load_step_is_m_g_arm_over_j_and_on_yaw_its_share_of_the_authority():
    """Roll and pitch: the 117 g load's torque over Jxx, Jyy.  Yaw, where a hanging load has
    no torque: the load's fraction of the roll authority times the yaw authority, so within
    what yaw can oppose (m g arm / Jzz is 1.5x the default frame's yaw authority)."""
    from designer.analysis.observer import load_disturbance

    v = D.vehicle
    torque = 0.117 * 9.80665 * v.arm_length
    assert load_disturbance(D, 0) == pytest.approx(torque / v.inertia[0], rel=1e-12)
    assert load_disturbance(D, 1) == pytest.approx(torque / v.inertia[1], rel=1e-12)
    yaw = load_disturbance(D, 2)
    share = torque / v.torque_max[0]
    assert yaw == pytest.approx(share * v.torque_max[2] / v.inertia[2], rel=1e-12)
    assert yaw < v.torque_max[2] / v.inertia[2] < torque / v.inertia[2]
