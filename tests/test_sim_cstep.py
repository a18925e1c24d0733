"""The simulation flies the generated C cores themselves (designer.sim.cstep): the kernel's
torques are those of the C libraries called directly, bit for bit -- the paper's core, and each
law's core as ``designer generate`` writes it with the gains flown -- and the float32 cores stay
within their float32 bounds of the numpy oracles along closed-loop flights."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from designer import laws
from designer.build import CController, CoreLayouts, compile_shared
from designer.codegen.config import CConfig
from designer.codegen.law_core import law_prefix, render_law_c
from designer.design import default_design
from designer.law import params_vector
from designer.laws.frontend import core_graphs
from designer.sim.cstep import LAW_OF, SIM_OPT, CCoreController, CStep, law_library, library
from designer.sim.kernel import COMPILED_CONTROLLERS, simulate_compiled
from designer.sim.montecarlo import MonteCarloSpec, sample_parameters
from designer.sim.plants import PlantConfig
from designer.sim.rival_tuning import ideal_setup, make_controller, tuned_omega
from designer.sim.scenarios import Step, load_steps, tracking
from designer.sim.simulate import simulate

D = default_design()
# float32 core against the double oracle in closed loop: torque within 1e-4 of torque_max,
# the table metrics within 1e-4 relative (measured: 1.6e-5 N m and 2e-7)
F32_TORQUE = 1e-4
F32_METRIC = 1e-4
# the rivals' bandwidths in these tests (rad/s; of the order the equal-effort rule gives)
OMEGA = np.array([4.0, 3.0, 6.0])


def _flights(n: int = 4):
    cfg = replace(PlantConfig(), **sample_parameters(D, MonteCarloSpec(), n, 5))
    sc = replace(load_steps(), duration=2.0,
                 steps=(Step(0.5, 0, np.deg2rad(10.0)), Step(1.0, 2, np.deg2rad(20.0))))
    return cfg, sc


# one xdist worker for the flights of the float64 cores: the first compiles the kernel's
# float64 specialisation (numba, ~10 s; then on disk), which both workers otherwise
# compiled at the same time
F64_FLIGHTS = pytest.mark.xdist_group("sim_cstep_f64")


@F64_FLIGHTS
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


def _generated(tmp_path, controller: str, precision: str, omega) -> CController:
    """The law core of ``controller`` as ``designer generate`` writes it with the gains of
    bandwidth ``omega`` (its P_params_default), compiled here with the simulator's flags and
    initialised with its own defaults: no code of designer.sim.cstep involved."""
    law = laws.get(LAW_OF[controller])
    files = render_law_c(law, D, {"omega": tuple(omega)})
    base = CConfig(precision, law_prefix(law, D)).basename
    folder = tmp_path / f"{controller}_{precision}_{abs(hash(tuple(omega)))}"
    folder.mkdir()
    for ext in ("h", "c"):
        (folder / f"{base}.{ext}").write_text(files[f"c/{base}.{ext}"])
    opt, *extra = SIM_OPT.split()
    lib = compile_shared(folder / f"{base}.c", folder / f"lib{base}.so", opt=opt, extra=extra)
    g = core_graphs(law, law.options(D))
    c = CController(lib, precision, law_prefix(law, D),
                    CoreLayouts.of(g))
    assert c.init(None) == 0
    return c


def _replay(res, sc, c: CController, f: int, ff: int) -> None:
    """Step ``c`` with the inputs the kernel gave flight ``f``'s C step: the same torques,
    bit for bit."""
    cin, torque = res.extra["c_inputs"], res.extra["record"]["torque"]
    assert cin["ff_mask"] == ff
    _, eta_d_dot, eta_d_ddot = sc.reference(D)
    for k in range(torque.shape[0]):
        out = c.step(cin["q"][k, f], cin["omega"][k, f], cin["q_sp"][k], cin["dt"],
                     ff_mask=ff, rate_ff=eta_d_dot[k], acc_ff=eta_d_ddot[k])
        assert c.last_status == 0
        np.testing.assert_array_equal(out["torque"], torque[k, f], err_msg=f"{f} {k}")


@F64_FLIGHTS
@pytest.mark.parametrize("precision", ["f32", "f64"])
@pytest.mark.parametrize("controller", sorted(LAW_OF))
def test_kernel_torques_are_the_generated_law_core_s(tmp_path, precision, controller):
    # the rivals and PX4's cascade: what flies is the law's generated core with the flown
    # gains (the kernel's library is built once with other defaults and every context set
    # by P_init: the same numbers), its inputs the PX4 module's, the reference fed forward
    cfg, sc = _flights(3)
    omega = OMEGA if controller != "px4" else None
    res = simulate_compiled(D, sc, cfg, n=3, seed=2, record=True, controller=controller,
                            precision=precision, rival_omega=omega)
    assert res.extra["c_library"] == str(law_library(LAW_OF[controller], D, precision))
    assert res.traj.d_hat is None  # no observer output: recorded as for the numpy rivals
    c = _generated(tmp_path, controller, precision, OMEGA)
    for f in range(3):
        c.reset()
        _replay(res, sc, c, f, 7)
    assert not res.extra["c_status_samples"].any()


@pytest.mark.parametrize("controller", ["bssmc", "anftsmc"])
def test_per_flight_gains_are_each_flight_s_generated_core(tmp_path, controller):
    # per-flight gains: one context per flight, initialised with that flight's vector
    cfg, sc = _flights(3)
    omega = OMEGA[None, :] * np.array([[1.0], [1.7], [0.6]])
    res = simulate_compiled(D, sc, cfg, n=3, seed=2, record=True, controller=controller,
                            rival_omega=omega)
    for f in range(3):
        _replay(res, sc, _generated(tmp_path, controller, "f32", omega[f]), f, 7)
    torque = res.extra["record"]["torque"]
    assert np.abs(torque[:, 1] - torque[:, 0]).max() > 1e-3  # the gains do differ


# float32 cores against the double oracles along the flights below (8 Monte-Carlo plants,
# 2 s of load steps): the table metrics within F32_METRIC relative for every controller; the
# torque within F32_TORQUE of torque_max where the law is continuous in its state, within
# F32_TORQUE_SWITCHING for the laws that integrate a discontinuous term (TC's v' = -k3 sign(e)
# - k4 sign(r), ANFTSMC's K' = beta |s|): there a float32 rounding of e or r near 0 moves a
# sign by a sample, v or K by h k3 .. (measured 8.3e-4, 5.5e-4 and 1.7e-4 of torque_max for tc,
# tc_explicit and anftsmc; 7e-5 at most for the others)
F32_TORQUE_SWITCHING = 2e-3
SWITCHING = ("tc", "tc_explicit", "anftsmc")


@pytest.mark.parametrize("controller", COMPILED_CONTROLLERS)
def test_float32_cores_within_their_bounds_of_the_oracles(controller):
    cfg, sc = _flights(8)
    setup = ideal_setup()
    rc = simulate_compiled(D, sc, cfg, n=8, seed=4, record=True, precision="f32",
                           controller=controller, rival_omega=tuned_omega(D, controller, setup))
    rn = simulate(D, sc, make_controller(controller, D, 8, setup), cfg, n=8, seed=4,
                  record=True)
    tmax = np.array(D.vehicle.torque_max)
    dtorque = np.abs(rc.extra["record"]["torque"] - rn.traj.torque).max(axis=(0, 1)) / tmax
    bound = F32_TORQUE_SWITCHING if controller in SWITCHING else F32_TORQUE
    print(f"\n{controller}: f32 core vs double oracle, max |torque diff| / torque_max "
          f"{dtorque} (bound {bound:g})")
    assert np.all(dtorque <= bound), dtorque
    for m in ("ise", "iadu", "iadu_applied"):
        a, b = getattr(rc.acc, m), getattr(rn.acc, m)
        rel = np.abs(a - b) / np.abs(b)
        print(f"  {m}: max relative diff {rel.max():.2e}")
        assert rel.max() <= F32_METRIC, (m, rel.max())
    assert np.abs(rc.extra["record"]["torque"]).max() > 0.1  # the flights do move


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
    # a law core's own parameter rules: a bandwidth beyond omega's range (0.01 .. 1e3 rad/s)
    with pytest.raises(ValueError, match="bssmc refuses .*EPARAM_OMEGA"):
        CStep.of(D, "f32", "bssmc", (2e3, 1.0, 1.0))
    with pytest.raises(ValueError, match="EPARAM_OMEGA"):  # one flight's, of per-flight gains
        simulate_compiled(D, replace(load_steps(), duration=0.1), PlantConfig(), n=2,
                          controller="tc_explicit", rival_omega=np.array([[1.0] * 3, [0.001] * 3]))
    with pytest.raises(KeyError, match="no generated core"):
        CStep.of(D, "f32", "lqr")


@pytest.mark.parametrize("controller", COMPILED_CONTROLLERS)
def test_euler_plant_flies_the_c_cores_too(controller):
    # the numpy path (the paper's Euler plant) with the generated C through ctypes: in double
    # the numpy oracle's torques to 1e-9 N m, as the kernel's
    from designer.sim.plants import ideal_config
    from designer.sim.scenarios import stabilisation

    sc = replace(stabilisation(), duration=1.0)
    setup = ideal_setup()
    omega = tuned_omega(D, controller, setup)
    c = CCoreController(D, 2, precision="f64", controller=controller, omega=omega)
    assert c.name == controller and c.ff_mask == (0 if controller == "ctsmbaadc" else 7)
    rc = simulate(D, sc, c, ideal_config("euler"), n=2, record=True)
    rn = simulate(D, sc, make_controller(controller, D, 2, setup), ideal_config("euler"), n=2,
                  record=True)
    np.testing.assert_allclose(rc.traj.torque, rn.traj.torque, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rc.traj.torque_cmd, rn.traj.torque_cmd, rtol=0, atol=1e-9)
    assert (rc.traj.d_hat is None) == (rn.traj.d_hat is None)


def test_run_simulation_flies_the_c_on_the_euler_plant(tmp_path):
    from designer.sim.run import run_simulation

    toml = tmp_path / "s.toml"
    toml.write_text('[scenario]\nname = "s"\nduration = 0.5\n'
                    'initial_attitude = [10.0, -5.0, 8.0]\n')
    res = run_simulation(D, [str(toml)], ["ctsmbaadc", "bssmc", "px4"], tmp_path / "o",
                         plant="euler", plots=False)
    # the numpy path (Euler plant) with the generated C as every controller
    runs = res.runs["s"]
    assert runs["ctsmbaadc"].extra["c_library"] == str(library(D, "f32"))
    assert runs["bssmc"].extra["c_library"] == str(law_library("bssmc", D, "f32"))
    assert runs["px4"].extra["c_library"] == str(law_library("px4_cascade", D, "f32"))
    for c in runs:
        assert runs[c].config.kind == "euler"
        assert res.metrics["s"][c]["ise"][0] > 0
