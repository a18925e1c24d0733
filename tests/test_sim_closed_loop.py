"""Closed-loop properties on the nominal Euler model, rivals, Monte-Carlo failure."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from designer.design import default_design
from designer.sim.controllers import CTSMBAADC, NAMES
from designer.sim.montecarlo import MonteCarloSpec, run_montecarlo
from designer.sim.plants import PlantConfig, ideal_config
from designer.sim.rival_tuning import ideal_setup, make_controller, tune_rivals
from designer.sim.scenarios import load_steps, stabilisation
from designer.sim.simulate import Unstable, simulate

D = default_design()
# Measured: 0.98 s (roll), 0.86 s (pitch), 0.79 s (yaw) at 400 Hz; the test allows 1.2 s.
CTSM_SETTLING_LIMIT = 1.2  # s, |e| < 0.1 deg on every axis from [20, -20, 15] deg


def test_ctsmbaadc_reaches_0p1_deg_on_nominal_euler_model():
    res = simulate(D, replace(stabilisation(), duration=4.0), CTSMBAADC(D, 1),
                   ideal_config("euler"), record=True)
    e = np.abs(np.rad2deg(res.traj.error[:, 0, :]))
    t = res.traj.t
    ts = res.acc.last_outside[0]
    assert np.all(ts < CTSM_SETTLING_LIMIT), ts
    assert np.all(e[t >= CTSM_SETTLING_LIMIT] < 0.1)


def test_closed_loop_is_seeded():
    sc = replace(stabilisation(), duration=0.5)
    a = simulate(D, sc, CTSMBAADC(D, 2), PlantConfig(), n=2, seed=3, record=True)
    b = simulate(D, sc, CTSMBAADC(D, 2), PlantConfig(), n=2, seed=3, record=True)
    c = simulate(D, sc, CTSMBAADC(D, 2), PlantConfig(), n=2, seed=4, record=True)
    assert np.array_equal(a.traj.torque, b.traj.torque)
    assert np.array_equal(a.acc.iadu, b.acc.iadu)
    assert not np.array_equal(a.traj.torque, c.traj.torque)


def test_batch_equals_single_flights():
    """Vectorisation: flight i of a noise-free batch equals the same flight alone."""
    sc = replace(stabilisation(), duration=0.5)
    cfg = ideal_config("rigid").with_(inertia_scale=np.array([[1.0, 1.0, 1.0], [1.2, 0.8, 1.1]]))
    both = simulate(D, sc, CTSMBAADC(D, 2), cfg, n=2, record=True)
    one = simulate(D, sc, CTSMBAADC(D, 1), cfg.with_(inertia_scale=(1.2, 0.8, 1.1)), n=1,
                   record=True)
    np.testing.assert_allclose(both.traj.eta[:, 1], one.traj.eta[:, 0], atol=1e-12)


# one xdist worker: every rival is tuned by the equal-effort rule on the judged setup (~15 s,
# then cached in the process), once rather than on both workers at the same time
@pytest.mark.xdist_group("rivals_judged")
@pytest.mark.parametrize("name", [n for n in NAMES if n != "ctsmbaadc"])
def test_each_rival_stabilises_the_nominal_plant(name):
    # stock PX4 yaw is slow on this vehicle (within 0.1 deg after 13.4 s with its 2 Hz yaw
    # torque filter, 9.6 s without): give it 15 s
    duration = 15.0 if name == "px4" else 6.0
    res = simulate(D, replace(stabilisation(), duration=duration), make_controller(name, D, 1),
                   ideal_config("euler"), record=False)
    assert np.all(np.rad2deg(res.acc.max_error_late[0]) < 0.5), (name, res.acc.max_error_late)


def test_ideal_tuning_matches_ctsmbaadc_ise():
    g = tune_rivals(D, ideal_setup())
    for name, ise in g.achieved_ise.items():
        assert np.all(np.array(ise) <= np.array(g.target_ise) * 1.0 + 1e-12), name
        assert np.all(np.array(ise) >= 0.8 * np.array(g.target_ise)), name


def test_ctsmbaadc_rejects_the_load_on_the_realistic_plant():
    sc = replace(load_steps(), duration=5.0, steps=())
    res = simulate(D, sc, CTSMBAADC(D, 1), PlantConfig(), record=True)
    late = np.abs(np.rad2deg(res.traj.error[res.traj.t > 3.0, 0, :]))
    assert late.max() < 0.5
    d_hat = res.traj.d_hat[res.traj.t > 3.0, 0, 0].mean()
    d_ext = res.traj.d_ext[res.traj.t > 3.0, 0, 0].mean()
    assert d_hat == pytest.approx(d_ext, rel=0.15)


def test_montecarlo_raises_on_an_unstable_configuration():
    # roll torque reversed (a mis-wired vehicle): every flight must diverge and be reported
    spec = MonteCarloSpec(scenario="stabilisation", controllers=("ctsmbaadc",),
                          base=PlantConfig(inertia_scale=(-1.0, 1.0, 1.0)), duration=2.0)
    with pytest.raises(Unstable, match="diverged"):
        run_montecarlo(D, 4, 0, spec=spec)


def test_montecarlo_can_count_the_diverged_flights_and_leave_them_out(tmp_path):
    # flights 0 and 2 mis-wired (roll torque reversed), 1 and 3 not
    bad = np.array([[-1.0, 1.0, 1.0], [1.0, 1.0, 1.0]] * 2)
    spec = MonteCarloSpec(scenario="stabilisation", controllers=("ctsmbaadc",),
                          base=PlantConfig(inertia_scale=bad), duration=2.0)
    s = run_montecarlo(D, 4, 0, spec=spec, drop_diverged=True, out_dir=tmp_path)
    assert s["diverged"] == {"ctsmbaadc": [0, 2]}
    good = run_montecarlo(D, 4, 0, spec=replace(spec, base=PlantConfig(
        inertia_scale=np.abs(bad))))["controllers"]["ctsmbaadc"]["ise"]["roll"]
    assert s["controllers"]["ctsmbaadc"]["ise"]["roll"]["max"] <= good["max"] * 1.01
    assert "CTSMBAADC 2 of 4 (flights 0, 2)" in (tmp_path / "montecarlo.md").read_text()
    every = replace(spec, base=PlantConfig(inertia_scale=(-1.0, 1.0, 1.0)))
    assert run_montecarlo(D, 4, 0, spec=every, drop_diverged=True)["controllers"] == {
        "ctsmbaadc": {}}


def test_montecarlo_is_deterministic_and_worker_independent(tmp_path):
    spec = MonteCarloSpec(scenario="stabilisation", controllers=("ctsmbaadc", "px4"),
                          duration=1.0)
    a = run_montecarlo(D, 6, 11, spec=spec, workers=1, out_dir=tmp_path)
    b = run_montecarlo(D, 6, 11, spec=spec, workers=2)
    assert a == b
    assert (tmp_path / "montecarlo.md").exists() and (tmp_path / "montecarlo.csv").exists()
    assert set(a["controllers"]) == {"ctsmbaadc", "px4"}


@pytest.mark.slow
def test_montecarlo_load_1000_flights_all_controllers(tmp_path):
    s = run_montecarlo(D, 1000, 0, out_dir=tmp_path, workers=2)
    assert s["n"] == 1000
