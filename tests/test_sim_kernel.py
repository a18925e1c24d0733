"""The compiled closed loop (designer.sim.kernel) against the numpy path, flight by flight."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest

from designer.design import default_design
from designer.sim.controllers import RIVALS
from designer.sim.kernel import REC_FIELDS, simulate_compiled
from designer.sim.montecarlo import MonteCarloSpec, run_montecarlo, sample_parameters
from designer.sim.plants import PlantConfig
from designer.sim.rival_tuning import ideal_setup, make_controller, tuned_omega
from designer.sim.scenarios import Disturbance, Step, load_steps, stabilisation
from designer.sim.simulate import Accumulated, Unstable, simulate

D = default_design()
TOL = 1e-9  # absolute, on angles (rad), torques (N m), d_hat (rad/s^2) and every metric
METRICS = tuple(Accumulated.__dataclass_fields__)
RIVAL_SETUP = ideal_setup()


def _max_diffs(design, sc, cfg, n, seed, controller="ctsmbaadc", threads=1,
               precision="f64") -> dict[str, float]:
    """Max |compiled - numpy| per recorded signal and metric, same flights and seed (the
    controller's generated C core in ``precision`` -- the paper's core, or the law core of a
    rival or of PX4's cascade -- against its numpy oracle in double).
    The rivals fly the gains of the ideal-plant rule (``RIVAL_SETUP``): the judged rule's
    stiffer ANFTSMC (omega 13.5 / 24.8 rad/s on roll / yaw) amplifies the libm-vs-numpy
    rounding of the two paths to 1.1e-9 in 2 s, a conditioning effect, not a transcription
    one; both paths get the same gains either way."""
    rc = simulate_compiled(design, sc, cfg, n=n, seed=seed, record=True, controller=controller,
                           threads=threads, precision=precision,
                           rival_omega=tuned_omega(design, controller, RIVAL_SETUP))
    ctrl = make_controller(controller, design, n, RIVAL_SETUP)
    rn = simulate(design, sc, ctrl, cfg, n=n, seed=seed, record=True)
    numpy_rec = {"eta": rn.traj.eta, "torque": rn.traj.torque, "torque_cmd": rn.traj.torque_cmd,
                 "applied": rn.traj.applied, "d_hat": rn.traj.d_hat, "eta_dot": rn.traj.eta_dot}
    out = {f: float(np.max(np.abs(rc.extra["record"][f] - numpy_rec[f]))) for f in REC_FIELDS
           if numpy_rec[f] is not None}
    for m in METRICS:
        out[m] = float(np.max(np.abs(getattr(rc.acc, m) - getattr(rn.acc, m))))
    # the Trajectory the plots use, including the signals derived after the run
    for f in ("eta_dot", "d_ext", "eta_d", "eta_d_dot"):
        out[f"traj.{f}"] = float(np.max(np.abs(getattr(rc.traj, f) - getattr(rn.traj, f))))
    # d_true = (eta_dot[k+1] - eta_dot[k]) / h - f - torque / J: its difference is bounded by
    # that of eta_dot times 2 / h and that of the torque over J (not by TOL itself)
    dd = float(np.max(np.abs(rc.traj.d_true - rn.traj.d_true)))
    bound = (2.0 * out["traj.eta_dot"] / design.dt
             + out["torque"] / min(design.vehicle.inertia) + 1e-12)
    print(f"\n  d_true differs by {dd:.1e} (bound {bound:.1e})", end="")
    assert dd <= bound, (dd, bound)
    assert (rc.traj.d_hat is None) == (rn.traj.d_hat is None)
    np.testing.assert_array_equal(rc.traj.t, rn.traj.t)
    assert rc.acc.ise.shape == (n, 3) and np.all(rc.acc.ise > 0)
    return out


def _report(name: str, diffs: dict[str, float]) -> None:
    print(f"\n{name}: max |compiled - numpy| = {max(diffs.values()):.2e} (tolerance {TOL:g}); "
          + ", ".join(f"{k} {v:.1e}" for k, v in diffs.items()))


@pytest.mark.parametrize("controller", ["ctsmbaadc", "ctsmbaadc_ff", "px4", "bssmc",
                                        "bssmc_sign", "tc", "tc_explicit", "anftsmc"])
def test_kernel_matches_numpy_on_randomised_montecarlo_flights(controller):
    # 8 flights x 2 s of the Monte-Carlo plant (inertia error, motor lag, gyro and attitude
    # noise, the load in a random direction), with 10 deg roll and 20 deg yaw steps
    n = 8
    cfg = replace(PlantConfig(), **sample_parameters(D, MonteCarloSpec(), n, 3))
    sc = replace(load_steps(), duration=2.0,
                 steps=(Step(0.5, 0, np.deg2rad(10.0)), Step(1.0, 2, np.deg2rad(20.0))))
    diffs = _max_diffs(D, sc, cfg, n, seed=4, controller=controller)
    _report(f"montecarlo flights, {controller}", diffs)
    assert max(diffs.values()) < TOL, diffs


@pytest.mark.parametrize("variant", ["explicit_delay2_noalloc_dist", "gyro_noise_only_1sub",
                                     "noalloc_load_threads3", "sih_per_axis_noise"])
def test_kernel_matches_numpy_on_other_options(variant):
    n = 4
    sc = replace(stabilisation(), duration=1.0)
    if variant == "explicit_delay2_noalloc_dist":
        design = replace(D, controller=replace(D.controller, reaching_update="explicit"))
        cfg = PlantConfig(allocation=False, att_delay=2, inertia_scale=(1.2, 0.8, 1.1))
        sc = replace(sc, disturbances=(Disturbance(0.3, (0.1, -0.05, 0.02), 0.7),))
    elif variant == "gyro_noise_only_1sub":
        design = D
        cfg = PlantConfig(att_noise=0.0, substeps=1, motor_tau_down=0.0, load_mass=0.1)
    elif variant == "sih_per_axis_noise":  # the SIH preset: a gyro noise level per axis
        from designer.sim.run import SIH_PLANT

        design, cfg = D, SIH_PLANT
    else:  # the held-torque sub-step with a load, flights split over 3 threads
        design = D
        cfg = PlantConfig(allocation=False, load_mass=0.117, substeps=3)
    diffs = _max_diffs(design, sc, cfg, n, seed=7, threads=3 if "threads3" in variant else 1)
    _report(variant, diffs)
    assert max(diffs.values()) < TOL, diffs


def test_the_kernel_holds_no_controller_law():
    # every controller is a generated C core: the kernel imports no law, no oracle and no
    # numpy controller, and flies each through its C library
    import ast
    import inspect

    import designer.sim.kernel as kernel

    tree = ast.parse(inspect.getsource(kernel))
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    for banned in ("designer.sim.controllers", "designer.reference", "designer.law",
                   "designer.laws"):
        assert not any(m == banned or m.startswith(banned + ".") for m in imported), banned
    for gone in ("_rival_step", "_px4_step", "_rival_constants", "_sig", "_sign"):
        assert not hasattr(kernel, gone), gone
    sc = replace(stabilisation(), duration=0.05)
    for c in kernel.COMPILED_CONTROLLERS:
        r = simulate_compiled(D, sc, PlantConfig(), controller=c,
                              rival_omega=np.ones(3) if c in RIVALS else None)
        assert r.extra["c_library"].endswith(".so"), c


def test_parallel_kernel_equals_serial_bit_for_bit():
    n = 6
    cfg = replace(PlantConfig(), **sample_parameters(D, MonteCarloSpec(), n, 1))
    sc = replace(load_steps(), duration=0.5, steps=())
    a = simulate_compiled(D, sc, cfg, n=n, seed=2, record=True, threads=1)
    b = simulate_compiled(D, sc, cfg, n=n, seed=2, record=True, threads=2)
    for m in METRICS:
        np.testing.assert_array_equal(getattr(a.acc, m), getattr(b.acc, m))
    for f in REC_FIELDS:
        np.testing.assert_array_equal(a.extra["record"][f], b.extra["record"][f])


def test_kernel_raises_unstable_like_the_numpy_path():
    cfg = PlantConfig(inertia_scale=(-1.0, 1.0, 1.0))  # roll torque reversed: diverges
    sc = replace(stabilisation(), duration=2.0)
    with pytest.raises(Unstable, match="diverged"):
        simulate_compiled(D, sc, cfg, n=3)
    res = simulate_compiled(D, sc, cfg, n=3, check=False)
    assert res.extra["unstable"].tolist() == [0, 1, 2]


def test_kernel_rejects_unsupported_combinations():
    with pytest.raises(ValueError, match="no compiled path"):
        simulate_compiled(D, stabilisation(), PlantConfig(kind="euler"))
    with pytest.raises(ValueError, match="no compiled path"):
        simulate_compiled(D, stabilisation(), PlantConfig(), controller="lqr")


def test_montecarlo_backends_agree():
    # the generated C in double against the numpy oracle in double
    spec = MonteCarloSpec(scenario="load", controllers=("ctsmbaadc", "px4"), duration=1.0,
                          precision="f64")
    a = run_montecarlo(D, 5, 3, spec=spec, backend="compiled", workers=2)
    b = run_montecarlo(D, 5, 3, spec=spec, backend="numpy")
    for c in ("ctsmbaadc", "px4"):
        ca, cb = a["controllers"][c], b["controllers"][c]
        assert ca.keys() == cb.keys()
        for metric, axes in ca.items():
            for ax, stats in axes.items():
                for q, v in stats.items():
                    assert v == pytest.approx(cb[metric][ax][q], rel=1e-9, abs=1e-12), \
                        (c, metric, ax, q)
    # no compiled Euler plant: the compiled backend falls back to numpy, identical results
    euler = replace(spec, base=PlantConfig(kind="euler"), controllers=("ctsmbaadc",))
    assert run_montecarlo(D, 3, 1, spec=euler) == run_montecarlo(D, 3, 1, spec=euler,
                                                                 backend="numpy")
    with pytest.raises(ValueError, match="backend"):
        run_montecarlo(D, 2, 0, spec=spec, backend="cuda")


def test_numba_normal_draws_equal_numpy():
    from designer.sim.kernel import _draw

    a, b = np.random.default_rng(9), np.random.default_rng(9)
    out = np.empty((5, 2, 7, 3))  # (samples, kinds, flights, 3)
    _draw(a, out)
    np.testing.assert_array_equal(out, b.standard_normal((5, 2, 7, 3)))
    np.testing.assert_array_equal(a.standard_normal(4), b.standard_normal(4))  # same state


def test_series_quaternion_exponential_is_libm_to_rounding():
    # the kernel's _qexp_series replaces sin/cos below 0.5 rad: compare with the numpy plant's
    # quat_exp (libm sin/cos) over the whole range, in ulp of each component
    from designer.attitude import quat_exp
    from designer.sim.kernel import _QEXP_SERIES, _qexp_series

    rng = np.random.default_rng(3)
    ang = np.concatenate([np.geomspace(1e-12, _QEXP_SERIES * (1 - 1e-12), 4000),
                          rng.uniform(0.0, _QEXP_SERIES, 4000)])
    axis = rng.normal(size=(ang.size, 3))
    v = axis / np.linalg.norm(axis, axis=1, keepdims=True) * ang[:, None]
    ref = quat_exp(v)
    got = np.array([_qexp_series(x, y, z, float(np.sqrt(x * x + y * y + z * z)))
                    for x, y, z in v])
    ulp = np.abs(got - ref) / np.spacing(np.maximum(np.abs(ref), np.abs(got)))
    assert np.isfinite(got).all()
    assert ulp.max() <= 2.0, ulp.max()


def test_kernel_flags_a_rotation_beyond_the_series_range():
    # 2000 N m about x: > 800 rad/s, i.e. > 0.5 rad per sub-step at 400 Hz x 4, within a few
    # samples; flagged (and so no longer recorded) then, not at the 50-sample check
    sc = replace(stabilisation(), duration=0.2, initial_attitude=(0.0, 0.0, 0.0),
                 disturbances=(Disturbance(0.0, (2000.0, 0.0, 0.0), 0.2),))
    res = simulate_compiled(D, sc, PlantConfig(gyro_noise=0.0, att_noise=0.0), n=2,
                            check=False, record=True)
    assert res.extra["unstable"].tolist() == [0, 1]
    eta = res.extra["record"]["eta"]
    first_zero = int(np.argmax(np.all(eta[1:] == 0.0, axis=(1, 2)))) + 1
    assert 1 < first_zero < 10, first_zero
    assert np.all(eta[first_zero:] == 0.0)


def test_warm_up_notifies_only_when_slow():
    from designer.sim.kernel import warm_up

    msgs: list[str] = []
    warm_up(D, notify=msgs.append)  # compiled or loaded by now (the tests above ran it)
    took = warm_up(D, notify=msgs.append, after=60.0)
    assert took < 60.0 and msgs == []
    slow: list[str] = []
    # after = 0: the timer fires at once, while the flight runs (the kernel releases the GIL)
    warm_up(D, notify=slow.append, after=0.0)
    deadline = time.monotonic() + 5.0
    while not slow and time.monotonic() < deadline:
        time.sleep(0.01)
    assert slow and "compiling" in slow[0]
