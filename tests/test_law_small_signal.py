"""Any law's Small-signal gain row (designer/analysis/law_small_signal.py): its noise-level
model is the Jacobian of a linear law, and its phase margin's sign tells whether the sampled
loop it models (law core, zero-order hold, motors, gyro low-pass, attitude delay) is stable,
which a time-domain run of that loop shows independently."""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from designer.analysis import law_small_signal as ss
from designer.design import default_design
from designer.laws import get, loading
from designer.laws.frontend import core_graphs, core_param_vector

D = default_design()
EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "examples" / "pd_law.py"


def _core(law, given: dict | None = None):  # noqa: ANN001, ANN202 - Law -> (core, derived)
    core = core_graphs(law, law.options(D))
    vals = core_param_vector(law, D, given or {})
    return core, np.array(core.derive(ca.DM(vals))).ravel()


@pytest.mark.parametrize("axis", [0, 2])
def test_the_model_of_a_linear_law_is_its_jacobian(axis: int) -> None:
    core, der = _core(get("px4_cascade"))  # linear at rest (its clamps far away)
    A, B, C, Dm = ss.secant_model(core, D, der, axis)
    S, x0 = ss._step_function(core, der)
    x, eta, om = (ca.SX.sym(n, k) for n, k in (("x", x0.size), ("eta", 3), ("om", 3)))
    xn, u = S(x, eta, om, D.dt)
    w = ca.vertcat(eta[axis], om[axis])
    jac = ca.Function("j", [x, eta, om], [ca.jacobian(xn, x), ca.jacobian(xn, w),
                                          ca.jacobian(u[axis], x), ca.jacobian(u[axis], w)])
    # a hair off rest: the front end's Euler angles have no derivative by casadi's rules at
    # exactly 0 (NaN), and the law is linear there, so the Jacobian is the same
    exact = [np.array(m) for m in jac(x0, np.full(3, 1e-7), np.zeros(3))]
    for got, want in zip((A, B, C.reshape(1, -1), Dm.reshape(1, -1)), exact, strict=True):
        assert np.allclose(got, want, rtol=1e-5, atol=1e-9 * max(1.0, np.abs(want).max()))
    assert np.abs(exact[3]).max() > 0 and np.abs(exact[0]).max() > 0  # a law with dynamics


def _pd(w: float) -> tuple:
    """The example PD law's core and derived vector with kp = w^2, kd = 1.6 w on every axis."""
    core, der = _core(loading.resolve(str(EXAMPLE)))
    der = der.copy()
    der[core.derived.offset("kp"):core.derived.offset("kp") + 3] = w * w
    der[core.derived.offset("kd"):core.derived.offset("kd") + 3] = 1.6 * w
    return core, der


def _sampled_loop_grows(core, der, axis: int, seconds: float = 3.0) -> float:  # noqa: ANN001
    """max |eta| of the last half second over the first's, of the loop the row models, run in
    time: the law's step at the loop rate, its torque held through first-order motors onto the
    rigid axis, the attitude read one sample late and the rate through PX4's 40 Hz
    second-order Butterworth low-pass (20 sub-steps a sample; the motors' lag by its exact
    exponential, the filter's g'' = wg^2 (rate - g) - sqrt(2) wg g' by semi-implicit Euler)."""
    S, x0 = ss._step_function(core, der)
    h, n = D.dt, 20
    hs = h / n
    J = D.vehicle.inertia[axis]
    tau, wg = D.vehicle.motor_time_constant, 2 * math.pi * ss.GYRO_CUTOFF_HZ
    km = -math.expm1(-hs / tau)
    x, eta, rate, torque, eta_prev = x0.copy(), 1e-4, 0.0, 0.0, 1e-4
    gyro, gyro_dot = 0.0, 0.0  # g'' = wg^2 (rate - g) - sqrt(2) wg g
    trace = []
    for _ in range(int(seconds / h)):
        e3, w3 = np.zeros(3), np.zeros(3)
        e3[axis], w3[axis] = eta_prev, gyro
        xn, u = S(x, e3, w3, h)
        x, cmd = np.array(xn).ravel(), float(np.array(u).ravel()[axis])
        eta_prev = eta  # read at this sample, used at the next
        for _ in range(n):
            torque += km * (cmd - torque)
            rate += hs * torque / J
            eta += hs * rate
            gyro_dot += hs * (wg * wg * (rate - gyro) - math.sqrt(2.0) * wg * gyro_dot)
            gyro += hs * gyro_dot
        trace.append(abs(eta))
    k = int(0.5 / h)
    return max(trace[-k:]) / max(trace[:k])


def test_the_margin_s_sign_is_the_sampled_loop_s_stability() -> None:
    axis = 0
    ws = np.geomspace(8.0, 300.0, 40)
    pms = []
    for w in ws:
        core, der = _pd(w)
        pms.append(ss.margins(D, ss.secant_model(core, D, der, axis), axis)[1])
    assert pms[0] > 30.0 and pms[-1] < 0.0  # the gains span the margin's zero
    k = next(i for i, p in enumerate(pms) if p < 0.0)
    w0 = float(ws[k])  # the first bandwidth of negative margin
    assert _sampled_loop_grows(*_pd(0.8 * w0), axis) < 0.1  # positive margin: it decays
    assert _sampled_loop_grows(*_pd(1.25 * w0), axis) > 10.0  # negative: it grows


def test_a_sign_law_warns_and_a_smooth_one_passes_at_low_gain() -> None:
    core, der = _core(get("bssmc_sign"), {"omega": (12.0, 12.0, 6.0)})
    r = ss.check_law_small_signal(core, D, der)
    assert r.verdict.value == "WARN" and "unstable at noise level" in r.fix
    core, der = _pd(8.0)
    r = ss.check_law_small_signal(core, D, der)
    assert r.verdict.value == "PASS" and r.value.count("PM") == 3, r
