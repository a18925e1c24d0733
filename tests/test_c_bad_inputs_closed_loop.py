"""Inputs that cannot poison the generated C core, in closed loop.

A rigid body (the design's inertia, ideal actuators, 400 Hz) flown by the float32 core from
[10, -10, 20] deg towards level; at t = 0.5 s a burst of bad input reaches the controller (the
plant itself is unaffected).  While bad, every step returns a status other than OK; within 2 s
after the burst the vehicle is within 1 deg of where a fresh controller, started from the
plant's state at the end of the burst, takes it.

Then a wrong but plausible gyro (in range, finite: a bias or a sign error) for 1 s, flown by a
design tuned for PX4's SIH quad whose observer and reaching law remember what they learn for
seconds: the sensor-consistency check says EINCONSISTENT during the fault and restarts the
state, so that 3 s after it the vehicle is within 1 deg of where a fresh controller takes it.
Measured before the check existed (the same flights): 4.3 deg (roll bias 2 rad/s), 1.3 deg
(yaw bias 1 rad/s), 16 deg (yaw bias 3 rad/s), 30 deg (yaw sign) off the fresh controller 3 s
after the fault; with it 0.002, 0.04, 0.3 and 0.03 deg.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import with_section

from designer.attitude import euler_from_quaternion, quaternion_from_euler
from designer.build import EDT, ESTATE, REJECTING, CController
from designer.design import default_design
from designer.law import params_vector
from designer.sim.cstep import library

D = default_design()
H = D.dt
T_BURST = 0.5
RECOVER = 2.0  # s after the burst
TOL_DEG = 1.0


def _derivative(w: np.ndarray, tau: np.ndarray, J: np.ndarray) -> np.ndarray:
    return (tau - np.cross(w, J * w)) / J


def _plant_step(q: np.ndarray, w: np.ndarray, tau: np.ndarray, J: np.ndarray, n: int = 4,
                h: float = H):
    """RK4 of J w' = tau - w x J w and q' = q (0, w) / 2, torque held over the period."""
    hs = h / n
    for _ in range(n):
        k1 = _derivative(w, tau, J)
        k2 = _derivative(w + 0.5 * hs * k1, tau, J)
        k3 = _derivative(w + 0.5 * hs * k2, tau, J)
        k4 = _derivative(w + hs * k3, tau, J)
        w_new = w + hs / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        wm = 0.5 * (w + w_new)
        ang = np.linalg.norm(wm) * hs
        ax = wm / np.linalg.norm(wm) if ang > 0 else np.zeros(3)
        dq = np.concatenate([[math.cos(ang / 2)], math.sin(ang / 2) * ax])
        qw, qv = q[0], q[1:]
        q = np.concatenate([[qw * dq[0] - qv @ dq[1:]],
                            qw * dq[1:] + dq[0] * qv + np.cross(qv, dq[1:])])
        q /= np.linalg.norm(q)
        w = w_new
    return q, w


def _controller(design=D) -> CController:
    c = CController(library(design, "f32"), "f32")
    assert c.init(params_vector(design)) == 0
    return c


def _fly(c: CController, q, w, k0: int, k1: int, bad=None, design=D):
    """Samples k0..k1-1 from (q, w); ``bad(k, inputs) -> inputs`` corrupts what the controller
    sees.  Returns (q, w, attitudes (deg), statuses)."""
    J = np.array(design.vehicle.inertia)
    q_sp = quaternion_from_euler(np.zeros(3))
    att, status = [], []
    for k in range(k0, k1):
        inp = {"q": q.copy(), "omega": w.copy(), "q_sp": q_sp, "dt": design.dt}
        if bad is not None:
            inp = bad(k, inp)
        out = c.step(inp["q"], inp["omega"], inp["q_sp"], inp["dt"])
        status.append(c.last_status)
        q, w = _plant_step(q, w, out["torque"], J, h=design.dt)
        att.append(np.degrees(euler_from_quaternion(q)))
    return q, w, np.array(att), np.array(status)


def _set(field: str, value, index=None):
    def corrupt(inp: dict) -> dict:
        v = np.array(inp[field], dtype=float, copy=True) if np.ndim(inp[field]) else inp[field]
        if index is None:
            v = value if not np.ndim(v) else np.full_like(v, value)
        else:
            v[index] = value
        inp[field] = v
        return inp
    return corrupt


def _scale_q(f: float):
    def corrupt(inp: dict) -> dict:
        inp["q"] = inp["q"] * f
        return inp
    return corrupt


CASES = {
    "nan_gyro": (_set("omega", float("nan"), 1), 5),
    "inf_quat": (_set("q", float("inf"), 2), 5),
    "minus_inf_gyro": (_set("omega", -float("inf"), 0), 5),
    "nan_setpoint": (_set("q_sp", float("nan"), 0), 5),
    "gyro_1e30": (_set("omega", 1e30), 5),
    "gyro_100_x20": (_set("omega", 100.0, 2), 20),
    "gyro_1000_x1": (_set("omega", 1000.0, 0), 1),
    "zero_quat": (_set("q", 0.0), 5),
    "non_unit_quat": (_scale_q(1.5), 5),
    "dt_0": (_set("dt", 0.0), 5),
    "dt_minus_1": (_set("dt", -1.0), 5),
    "dt_1s": (_set("dt", 1.0), 1),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_burst_then_recovery(case: str) -> None:
    corrupt, length = CASES[case]
    k_b = int(round(T_BURST / H))
    k_e = k_b + length
    k_end = k_e + int(round((RECOVER + 1.0) / H))
    q0 = quaternion_from_euler(np.radians([10.0, -10.0, 20.0]))
    c = _controller()
    q, w, _, st0 = _fly(c, q0, np.zeros(3), 0, k_b)
    assert (st0 == 0).all()
    q, w, _, st = _fly(c, q, w, k_b, k_e, bad=lambda k, inp: corrupt(inp))
    if case.startswith("dt_"):
        assert (st == EDT).all(), st  # a fresh controller's output, said so
    else:
        assert np.isin(st, REJECTING).all(), st
    _, _, att, st_after = _fly(c, q, w, k_e, k_end)
    _, _, att_fresh, _ = _fly(_controller(), q, w, k_e, k_end)
    assert (st_after == 0).all()
    late = slice(int(round(RECOVER / H)), None)
    diff = np.abs(att[late] - att_fresh[late]).max()
    print(f"\n{case}: statuses {sorted(set(st.tolist()))}, max |diff| {diff:.2e} deg after "
          f"{RECOVER:g} s")
    assert diff < TOL_DEG
    assert np.abs(att[-1]).max() < 1.0  # and it levels


def test_landed_gives_zero_torque() -> None:
    c = _controller()
    q = quaternion_from_euler(np.radians([0.0, 0.0, 10.0]))  # 10 deg off in yaw, on the ground
    for _ in range(100):
        out = c.step(q, [0.0, 0.0, 0.0], quaternion_from_euler(np.zeros(3)), H, landed=True)
        assert c.last_status == 0
        assert not out["torque"].any() and not out["torque_norm"].any()
        assert not out["torque_cmd"].any()
    assert abs(out["e"][2]) < 1e-6  # the filter is held at the measured attitude


@pytest.mark.parametrize("precision", ["f32", "f64"])
def test_observer_state_beyond_its_bound_is_reset(precision: str) -> None:
    c = CController(library(D, precision), precision)
    assert c.init(params_vector(D)) == 0
    q, q_sp = quaternion_from_euler(np.zeros(3)), quaternion_from_euler(np.zeros(3))
    c.step(q, [0.0, 0.0, 0.0], q_sp, H)
    bound = c.derived[law_offset("x_bound"):law_offset("x_bound") + 9]
    x = c.x
    x[3] = 1.01 * bound[3]  # gamma1 roll: a disturbance 4x beyond what the torque can oppose
    c.x = x
    out = c.step(q, [0.0, 0.0, 0.0], q_sp, H)
    assert c.last_status == ESTATE and not out["torque"].any() and not c.initialized
    out = c.step(q, [0.0, 0.0, 0.0], q_sp, H)
    assert c.last_status == 0 and abs(c.x[3]) < 1e-6  # started afresh


# docs/tune_sih_pass/tuned.toml (a tune for PX4's SIH quad at 250 Hz): an active reaching law
# (nu 1.6), the observer fed through a motor model, a yaw torque low-pass
SIH_TUNED = with_section(with_section(with_section(with_section(
    D, "vehicle", mass=1.0, arm_length=0.2828, inertia=(0.025, 0.025, 0.03),
    max_motor_thrust=5.0, yaw_moment_coefficient=0.02, torque_max=(1.961, 1.961, 0.1961),
    motor_time_constant=0.05),
    "controller", k1=(12.38, 13.75, 3.553), k2=(18.33, 18.53, 7.484), nu=1.585,
    linear_zone=(0.0472, 0.7752), torque_cutoff=(0.0, 0.0, 4.314)),
    "observer", rho=(3.959, 3.998, 3.442), L=5.887, torque_input="motors"),
    "loop", rate_hz=250.0)
WRONG_FOR = 1.0  # s
RECOVER_WRONG = 3.0  # s after the fault


def _biased(axis: int, bias: float):
    def corrupt(inp: dict) -> dict:
        inp["omega"] = inp["omega"] + bias * np.eye(3)[axis]
        return inp
    return corrupt


def _sign_flipped(axis: int):
    def corrupt(inp: dict) -> dict:
        inp["omega"] = inp["omega"] * (1.0 - 2.0 * np.eye(3)[axis])
        return inp
    return corrupt


WRONG_GYRO = {"roll_bias_2": _biased(0, 2.0), "yaw_bias_3": _biased(2, 3.0),
              "yaw_bias_1": _biased(2, 1.0), "yaw_sign": _sign_flipped(2)}


@pytest.mark.parametrize("case", list(WRONG_GYRO))
def test_plausible_wrong_gyro_then_recovery_within_3s(case: str) -> None:
    d, h = SIH_TUNED, SIH_TUNED.dt
    corrupt = WRONG_GYRO[case]
    k_b = int(round(T_BURST / h))
    k_e = k_b + int(round(WRONG_FOR / h))
    k_end = k_e + int(round((RECOVER_WRONG + 1.0) / h))
    q0 = quaternion_from_euler(np.radians([10.0, -10.0, 20.0]))
    c = _controller(d)
    q, w, _, st0 = _fly(c, q0, np.zeros(3), 0, k_b, design=d)
    assert (st0 == 0).all()
    q, w, _, st = _fly(c, q, w, k_b, k_e, bad=lambda k, inp: corrupt(inp), design=d)
    inconsistent = c.status_name(7)
    assert inconsistent.endswith("_EINCONSISTENT")
    assert set(st.tolist()) == {0, 7}, st  # flown on, restarted where detected, never rejected
    _, _, att, st_after = _fly(c, q, w, k_e, k_end, design=d)
    _, _, att_fresh, _ = _fly(_controller(d), q, w, k_e, k_end, design=d)
    assert (st_after == 0).all()
    late = slice(int(round(RECOVER_WRONG / h)), None)
    diff = np.abs((att[late] - att_fresh[late] + 180.0) % 360.0 - 180.0).max()
    print(f"\n{case}: {int((st == 7).sum())} {inconsistent} in {WRONG_FOR:g} s; max |diff| "
          f"{diff:.2e} deg from a fresh controller after {RECOVER_WRONG:g} s")
    assert diff < TOL_DEG
    assert np.abs(att[-1]).max() < 1.0  # and it levels


def test_a_wrong_gyro_below_the_bound_is_not_detected() -> None:
    """0.5 rad/s of roll bias (below ATT_GAP_BOUND / ATT_GAP_WINDOW = 0.6 rad/s) for 1 s: no
    EINCONSISTENT (what the check cannot see, docs/c_api.md), the flight is flown on it."""
    d, h = SIH_TUNED, SIH_TUNED.dt
    c = _controller(d)
    q0 = quaternion_from_euler(np.radians([10.0, -10.0, 20.0]))
    q, w, _, _ = _fly(c, q0, np.zeros(3), 0, int(round(T_BURST / h)), design=d)
    _, _, _, st = _fly(c, q, w, 0, int(round(WRONG_FOR / h)),
                       bad=lambda k, inp: _biased(0, 0.5)(inp), design=d)
    assert (st == 0).all()


def law_offset(name: str) -> int:
    from designer.law import DERIVED

    return DERIVED.offset(name)
