"""Inputs that cannot poison the generated C core, in closed loop.

A rigid body (the design's inertia, ideal actuators, 400 Hz) flown by the float32 core from
[10, -10, 20] deg towards level; at t = 0.5 s a burst of bad input reaches the controller (the
plant itself is unaffected).  While bad, every step returns a status other than OK; within 2 s
after the burst the vehicle is within 1 deg of where a fresh controller, started from the
plant's state at the end of the burst, takes it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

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


def _plant_step(q: np.ndarray, w: np.ndarray, tau: np.ndarray, J: np.ndarray, n: int = 4):
    """RK4 of J w' = tau - w x J w and q' = q (0, w) / 2, torque held over the period."""
    hs = H / n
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


def _controller() -> CController:
    c = CController(library(D, "f32"), "f32")
    assert c.init(params_vector(D)) == 0
    return c


def _fly(c: CController, q, w, k0: int, k1: int, bad=None):
    """Samples k0..k1-1 from (q, w); ``bad(k, inputs) -> inputs`` corrupts what the controller
    sees.  Returns (q, w, attitudes (deg), statuses)."""
    J = np.array(D.vehicle.inertia)
    q_sp = quaternion_from_euler(np.zeros(3))
    att, status = [], []
    for k in range(k0, k1):
        inp = {"q": q.copy(), "omega": w.copy(), "q_sp": q_sp, "dt": H}
        if bad is not None:
            inp = bad(k, inp)
        out = c.step(inp["q"], inp["omega"], inp["q_sp"], inp["dt"])
        status.append(c.last_status)
        q, w = _plant_step(q, w, out["torque"], J)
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


def law_offset(name: str) -> int:
    from designer.law import DERIVED

    return DERIVED.offset(name)
