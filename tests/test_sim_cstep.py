"""The simulation flies the generated C core itself (designer.sim.cstep): the kernel's
CTSMBAADC torques are those of the C library called directly, bit for bit, and the float32
core stays within the float32 bound of the numpy oracle along closed-loop flights."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from designer.build import CController
from designer.design import default_design
from designer.law import params_vector
from designer.sim.cstep import CStep, library
from designer.sim.kernel import simulate_compiled
from designer.sim.montecarlo import MonteCarloSpec, sample_parameters
from designer.sim.plants import PlantConfig
from designer.sim.rival_tuning import make_controller
from designer.sim.scenarios import Step, load_steps, tracking
from designer.sim.simulate import simulate

D = default_design()
# float32 core against the double oracle in closed loop: torque within 1e-4 of torque_max,
# the table metrics within 1e-4 relative (measured: 1.6e-5 N m and 2e-7)
F32_TORQUE = 1e-4
F32_METRIC = 1e-4


def _flights(n: int = 4):
    cfg = replace(PlantConfig(), **sample_parameters(D, MonteCarloSpec(), n, 5))
    sc = replace(load_steps(), duration=2.0,
                 steps=(Step(0.5, 0, np.deg2rad(10.0)), Step(1.0, 2, np.deg2rad(20.0))))
    return cfg, sc


@pytest.mark.parametrize("precision", ["f32", "f64"])
@pytest.mark.parametrize("controller", ["ctsmbaadc", "ctsmbaadc_ff"])
def test_kernel_torques_are_the_c_library_s(precision, controller):
    cfg, sc = _flights()
    res = simulate_compiled(D, sc, cfg, n=4, seed=2, record=True, controller=controller,
                            precision=precision)
    cin, torque = res.extra["c_inputs"], res.extra["record"]["torque"]
    assert res.extra["c_library"] == str(library(D, precision))
    ff = 7 if controller == "ctsmbaadc_ff" else 0
    eta_d, eta_d_dot, eta_d_ddot = sc.reference(D)
    for f in range(4):
        c = CController(library(D, precision), precision)
        c.init(params_vector(D))
        for k in range(torque.shape[0]):
            out = c.step(cin["q"][k, f], cin["omega"][k, f], cin["q_sp"][k], cin["dt"],
                         ff_mask=ff, rate_ff=eta_d_dot[k], acc_ff=eta_d_ddot[k])
            assert c.last_status == 0
            np.testing.assert_array_equal(out["torque"], torque[k, f], err_msg=f"{f} {k}")
    assert not res.extra["c_status_samples"].any()


def test_float32_core_within_its_bound_of_the_oracle():
    cfg, sc = _flights(8)
    rc = simulate_compiled(D, sc, cfg, n=8, seed=4, record=True, precision="f32")
    rn = simulate(D, sc, make_controller("ctsmbaadc", D, 8), cfg, n=8, seed=4, record=True)
    dtorque = np.abs(rc.extra["record"]["torque"] - rn.traj.torque).max(axis=(0, 1))
    print(f"\nf32 core vs double oracle: max |torque diff| {dtorque} N m")
    assert np.all(dtorque <= F32_TORQUE * np.array(D.vehicle.torque_max)), dtorque
    for m in ("ise", "iadu"):
        a, b = getattr(rc.acc, m), getattr(rn.acc, m)
        rel = np.abs(a - b) / np.abs(b)
        print(f"{m}: max relative diff {rel.max():.2e}")
        assert rel.max() <= F32_METRIC, (m, rel.max())
    assert np.abs(rc.extra["record"]["torque"]).max() > 0.1  # the flights do move


def test_the_tracking_scenario_runs_the_filter_unless_fed_forward():
    # the deployed filter lags the sinusoid: the filtered run tracks worse than the
    # feed-forward one, and both are the generated C
    cfg = PlantConfig(gyro_noise=0.0, att_noise=0.0)
    a = simulate_compiled(D, tracking(), cfg, controller="ctsmbaadc")
    b = simulate_compiled(D, tracking(), cfg, controller="ctsmbaadc_ff")
    print(f"\ntracking ISE filter {a.acc.ise[0]}, feed-forward {b.acc.ise[0]}")
    assert np.all(a.acc.ise[0] > 3 * b.acc.ise[0])


def test_cstep_refuses_parameters_the_core_refuses():
    bad = replace(D, vehicle=replace(D.vehicle, torque_max=(9.0, 1.2, 0.25)))  # > authority
    with pytest.raises(ValueError, match="EPARAM_TORQUE_AUTHORITY"):
        CStep.of(bad)


def test_euler_plant_flies_the_c_core_too(tmp_path):
    from designer.sim.cstep import CCoreController
    from designer.sim.plants import ideal_config
    from designer.sim.run import run_simulation
    from designer.sim.scenarios import stabilisation

    sc = replace(stabilisation(), duration=1.0)
    c = CCoreController(D, 2, precision="f64")
    rc = simulate(D, sc, c, ideal_config("euler"), n=2, record=True)
    rn = simulate(D, sc, make_controller("ctsmbaadc", D, 2), ideal_config("euler"), n=2,
                  record=True)
    np.testing.assert_allclose(rc.traj.torque, rn.traj.torque, rtol=0, atol=1e-9)
    toml = tmp_path / "s.toml"
    toml.write_text('[scenario]\nname = "s"\nduration = 0.5\n'
                    'initial_attitude = [10.0, -5.0, 8.0]\n')
    res = run_simulation(D, [str(toml)], ["ctsmbaadc"], tmp_path / "o", plant="euler",
                         plots=False)
    # the numpy path (Euler plant) with the generated C as the controller
    assert res.runs["s"]["ctsmbaadc"].extra["c_library"] == str(library(D, "f32"))
    assert res.runs["s"]["ctsmbaadc"].config.kind == "euler"
    assert res.metrics["s"]["ctsmbaadc"]["ise"][0] > 0
