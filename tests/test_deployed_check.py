"""`designer check`'s deployed closed loop: the generated C with its filter, the design's motor
lag, delay and loop rate; it predicts the SIH flight's yaw limit cycle."""

from __future__ import annotations

import re
from dataclasses import replace

from test_sim_sih import FLOWN_YAW_HZ, sih_design

from designer.analysis import Verdict, run_checks
from designer.analysis.deployed import check_deployed
from designer.design import default_design

FLOWN_YAW_DEG = 0.0975  # attitude-error oscillation of the flight (`designer log`)


def _yaw(value: str) -> tuple[float, float, float]:
    m = re.search(r"yaw ([\d.]+) Hz ([\d.e-]+) N m \(([\d.e-]+) deg\)", value)
    assert m, value
    return float(m.group(1)), float(m.group(2)), float(m.group(3))


def test_sih_design_with_its_motors_predicts_the_flight_s_cycle():
    d = sih_design()
    d = replace(d, vehicle=replace(d.vehicle, motor_time_constant=0.05))
    r = check_deployed(d)
    print(f"\n{r.verdict}: {r.value}")
    f, amp, deg = _yaw(r.value)
    assert r.verdict is Verdict.WARN and "yaw" in r.fix
    assert abs(f - FLOWN_YAW_HZ) <= 0.25 * FLOWN_YAW_HZ
    assert 0.5 * FLOWN_YAW_DEG <= deg <= 2.0 * FLOWN_YAW_DEG


def test_faster_motors_give_a_faster_smaller_cycle():
    d = sih_design()
    slow = _yaw(check_deployed(replace(d, vehicle=replace(d.vehicle, motor_time_constant=0.05)))
                .value)
    fast = _yaw(check_deployed(replace(d, vehicle=replace(d.vehicle,
                                                          motor_time_constant=0.0125))).value)
    assert fast[0] > 2 * slow[0] and fast[1] < 0.25 * slow[1]


def test_paper_design_settles_and_is_not_run_when_the_core_would_refuse():
    r = check_deployed(default_design())
    assert r.verdict in (Verdict.PASS, Verdict.WARN) and "settles to 1 deg in" in r.value
    d = default_design()
    bad = replace(d, vehicle=replace(d.vehicle, torque_max=(9.0, 1.2, 0.25)))
    rows = {x.check: x for x in run_checks(bad)}
    assert rows["Actuators"].verdict is Verdict.FAIL
    assert rows["Deployed closed loop"].verdict is Verdict.FAIL
    assert "not run: Actuators fails" in rows["Deployed closed loop"].value
