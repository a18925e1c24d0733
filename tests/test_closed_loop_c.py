"""Closed loop with the generated C in the loop against the numpy reference in the loop.

The paper's stabilisation (Section IV.B, [20, -20, 15] deg -> 0) and tracking (IV.C,
[-10 sin(0.1 pi t), 10 sin(0.1 pi t), 15 cos(0.1 pi t)] deg) experiments are flown on the
nominal model (eq. 2, RK4, zero-order hold) for 10 s at the loop rate, once with the compiled
step (float64 and float32) and once with designer.reference.Reference.step, from the same
quaternion / body-rate / setpoint inputs.

Bounds: float64 to rounding (1e-10 rad, 1e-9 N m).  float32: attitude 2e-5 rad; torque from
the conditioning of sig^alpha at zero error: a float32 angle is resolved to ~pi 2^-24 =
1.9e-7 rad, which k1 J sig^alpha1 turns into up to k1 J (1.9e-7)^alpha1 = 2.2e-4 N m (roll);
the bound is twice that.  Measured (default design, 400 Hz): float64 6e-17 rad / 4e-13 N m,
float32 1.1e-7 rad / 2.9e-4 N m (printed by the test).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from designer.attitude import body_from_euler_rates, quaternion_from_euler
from designer.build import OK, CController, compile_shared
from designer.codegen.c_core import render_c
from designer.codegen.output import write_tree
from designer.design import default_design
from designer.model import rk4_euler_model
from designer.reference import Reference

DURATION = 10.0


def _f32_torque_bound() -> float:
    d = default_design()
    res = np.pi * 2.0**-24
    return (
        2.0
        * max(k * j for k, j in zip(d.controller.k1, d.vehicle.inertia, strict=True))
        * res**d.controller.alpha1
    )


BOUNDS = {
    "f64": {"eta": 1e-10, "torque": 1e-9},
    "f32": {"eta": 2e-5, "torque": _f32_torque_bound()},
}


@pytest.fixture(scope="module")
def libs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("cl")
    write_tree(render_c(default_design()), root / "gen")
    return {
        p: compile_shared(root / "gen" / "c" / f"ctsm_{p}.c", root / f"lib{p}.so")
        for p in ("f32", "f64")
    }


def reference_of(scenario: str):
    if scenario == "stabilisation":
        return lambda t: np.zeros(3)
    w = 0.1 * np.pi
    return lambda t: np.radians([-10 * np.sin(w * t), 10 * np.sin(w * t), 15 * np.cos(w * t)])


def fly(step, scenario: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(eta, torque, error e) (each (n, 3)) of one flight with
    `step(q, omega, q_sp, dt) -> (torque, e)`."""
    d = default_design()
    h = d.dt
    J = np.array(d.vehicle.inertia)
    eta = np.radians([20.0, -20.0, 15.0]) if scenario == "stabilisation" else np.zeros(3)
    rate = np.zeros(3)
    target = reference_of(scenario)
    n = int(round(DURATION / h))
    etas, taus, errs = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    for k in range(n):
        tau, e = step(
            quaternion_from_euler(eta),
            body_from_euler_rates(eta, rate),
            quaternion_from_euler(target(k * h)),
            h,
        )
        etas[k], taus[k], errs[k] = eta, tau, e
        eta, rate = rk4_euler_model(J, eta, rate, tau, 0.0, h)
    return etas, taus, errs


def python_step():
    ref = Reference(default_design())
    state = [None]

    def step(q, omega, q_sp, dt):
        state[0], out = ref.step(state[0], q, omega, q_sp, dt)
        return out["torque"], out["e"]

    return step


def c_step(lib: Path, precision: str):
    c = CController(lib, precision)  # type: ignore[arg-type]
    assert c.init() == OK

    def step(q, omega, q_sp, dt):
        out = c.step(q, omega, q_sp, dt)
        assert c.last_status == OK
        return np.asarray(out["torque"], dtype=float), np.asarray(out["e"], dtype=float)

    return step


@pytest.mark.parametrize("scenario", ["stabilisation", "tracking"])
@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_c_in_the_loop_tracks_python(libs, scenario, precision):
    eta_py, tau_py, _ = fly(python_step(), scenario)
    eta_c, tau_c, e_c = fly(c_step(libs[precision], precision), scenario)
    d_eta = float(np.max(np.abs(eta_c - eta_py)))
    d_tau = float(np.max(np.abs(tau_c - tau_py)))
    print(
        f"{scenario} {precision}: max |eta_C - eta_py| = {d_eta:.3g} rad, "
        f"max |tau_C - tau_py| = {d_tau:.3g} N m"
    )
    assert d_eta < BOUNDS[precision]["eta"]
    assert d_tau < BOUNDS[precision]["torque"]
    # and the flight does what the paper shows: the error to the (filtered) reference vanishes
    t = np.arange(eta_c.shape[0]) * default_design().dt
    assert np.max(np.degrees(np.abs(e_c[t > 3.0]))) < 0.1
