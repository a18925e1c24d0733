"""Physics of the simulation plants and their determinism."""

from __future__ import annotations

import numpy as np
import pytest

from designer.design import default_design
from designer.sim.plants import (
    Allocation,
    PlantConfig,
    RigidBodyPlant,
    ideal_config,
    make_plant,
)

D = default_design()


def _free_body(omega0, substeps=4) -> RigidBodyPlant:
    cfg = ideal_config("rigid").with_(substeps=substeps)
    p = RigidBodyPlant(D, cfg, 1, np.random.default_rng(0), np.zeros(3), np.array([omega0]))
    return p


def test_free_rigid_body_conserves_energy_and_momentum():
    p = _free_body([1.0, 0.5, 2.0])
    e0, l0 = p.kinetic_energy().copy(), p.angular_momentum_world().copy()
    for _ in range(int(2.0 / D.dt)):  # 2 s
        p.advance(np.zeros((1, 3)))
    assert abs(p.kinetic_energy()[0] / e0[0] - 1.0) < 1e-8
    assert np.max(np.abs(p.angular_momentum_world() - l0)) / np.linalg.norm(l0) < 1e-6
    assert abs(np.linalg.norm(p.q) - 1.0) < 1e-12


def test_free_body_precession_is_not_trivial():
    """Sanity: body rates actually change (omega x J omega is active)."""
    p = _free_body([1.0, 0.5, 2.0])
    w0 = p.omega.copy()
    for _ in range(200):
        p.advance(np.zeros((1, 3)))
    assert np.max(np.abs(p.omega - w0)) > 0.05


def test_allocation_round_trip():
    a = Allocation.of(D)
    tau = np.array([[0.3, -0.2, 0.05], [0.0, 0.0, 0.0]])
    hover = D.vehicle.mass * 9.81
    th = a.thrusts(hover, tau)
    assert np.all((th > 0) & (th < D.vehicle.max_motor_thrust))
    w = a.wrench(th)
    np.testing.assert_allclose(w[:, 0], hover, rtol=1e-12)
    np.testing.assert_allclose(w[:, 1:], tau, atol=1e-12)


def test_allocation_clips_each_motor():
    cfg = PlantConfig(gyro_noise=0, att_noise=0)
    p = make_plant(D, cfg, 1, np.random.default_rng(0), np.zeros(3))
    cmd = p.motor_commands(np.array([[5.0, 0.0, 0.0]]))  # far beyond the motors
    assert cmd.min() == 0.0 and cmd.max() == D.vehicle.max_motor_thrust


@pytest.mark.parametrize("direction, tau_name", [(+1, "motor_tau_up"), (-1, "motor_tau_down")])
def test_motor_lag_time_constant(direction, tau_name):
    cfg = PlantConfig(gyro_noise=0, att_noise=0, substeps=50)
    p = make_plant(D, cfg, 1, np.random.default_rng(0), np.zeros(3))
    tau = getattr(cfg, tau_name)
    t0 = p.thrust.copy()
    cmd_torque = np.array([[0.0, 0.0, direction * 0.05]])
    target = p.motor_commands(cmd_torque)
    steps = int(round(tau / D.dt * 4))  # whole periods covering 4 tau
    frac = []
    for _ in range(steps):
        p.advance(cmd_torque)
        frac.append((p.thrust - t0)[0, 0] / (target - t0)[0, 0])
    t = (np.arange(steps) + 1) * D.dt
    # motor 1 (CCW) moves in `direction`; its response is 1 - exp(-t / tau)
    np.testing.assert_allclose(frac, 1.0 - np.exp(-t / tau), atol=1e-9)


def test_euler_plant_constant_torque_is_a_parabola():
    p = make_plant(D, ideal_config("euler"), 1, np.random.default_rng(0), np.zeros(3))
    u = np.array([[0.1, 0.0, 0.0]])
    n = 400
    for _ in range(n):
        p.advance(u)
    t = n * D.dt
    assert p.eta[0, 0] == pytest.approx(0.5 * 0.1 / D.vehicle.inertia[0] * t * t, rel=1e-9)
    assert np.all(p.eta[0, 1:] == 0.0)


def test_load_torque_and_inertia():
    cfg = ideal_config("rigid").with_(load_mass=0.117, load_position=(0.0, 0.225, 0.0))
    p = make_plant(D, cfg, 1, np.random.default_rng(0), np.zeros(3))
    tau = p.load_torque(p.q)
    np.testing.assert_allclose(tau, [[0.117 * 9.81 * 0.225, 0.0, 0.0]], atol=1e-12)
    ml2 = 0.117 * 0.225**2
    np.testing.assert_allclose(p.J[0] - np.array(D.vehicle.inertia), [ml2, 0.0, ml2], atol=1e-15)


def test_measurements_are_seeded():
    cfg = PlantConfig()

    def run(seed):
        p = make_plant(D, cfg, 3, np.random.default_rng(seed), np.array([0.1, 0.2, 0.3]))
        out = []
        for _ in range(20):
            m = p.measure()
            out.append(np.concatenate([m.eta, m.omega], axis=-1))
            p.advance(np.full((3, 3), 0.01))
        return np.array(out)

    a, b, c = run(5), run(5), run(6)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_attitude_delay_is_one_sample():
    cfg = ideal_config("rigid").with_(att_delay=1)
    p = make_plant(D, cfg, 1, np.random.default_rng(0), np.zeros(3))
    m0 = p.measure()
    p.advance(np.array([[0.5, 0.0, 0.0]]))
    q_before = p.q.copy()
    p.measure()
    p.advance(np.array([[0.5, 0.0, 0.0]]))
    m2 = p.measure()
    np.testing.assert_allclose(m2.q, q_before)
    assert np.allclose(m0.q, [[1, 0, 0, 0]])
