"""The rivals' discretisations and the equal-effort tuning on the judged plant."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from designer.design import default_design
from designer.sim import controllers as ctl
from designer.sim import rival_tuning as rt
from designer.sim.controllers import tc_implicit
from designer.sim.kernel import simulate_compiled
from designer.sim.metrics import table2_rows
from designer.sim.plants import PlantConfig, ideal_config
from designer.sim.rival_tuning import ideal_setup, judged_setup, tune_rivals
from designer.sim.run import DEFAULT_CONTROLLERS, SIH_PLANT
from designer.sim.scenarios import load_steps, stabilisation

D = default_design()
H = D.dt
OMEGA = np.array([[1.17, 1.17, 0.915]])  # the former rule's TC bandwidths


def _phi(y: float, x1: float, x2: float, v: float, k: np.ndarray, s1: float,
         s2: float) -> float:
    """Phi(y) - (x2 + h v) of the implicit TC step at fixed Sign values."""
    z1 = x1 + H * y
    return (y + H * k[0] * np.sign(z1) * abs(z1) ** (1 / 3) + H * k[1] * np.sign(y) * abs(y) ** 0.5
            + H * H * (k[2] * s1 + k[3] * s2) - (x2 + H * v))


def test_implicit_tc_step_solves_its_equation():
    rng = np.random.default_rng(5)
    at_breakpoint = 0
    for j in range(3000):
        x1, x2, v = rng.normal(size=3) * 10.0 ** rng.uniform(-9, 0, 3)
        if j % 5 == 0:
            x1 = 0.0
        k = 10.0 ** rng.uniform(-1, 3, 4)
        a, w, y1, y2, s1, s2 = tc_implicit(x1, x2, v, H, *k)
        # the three equations of the step; the first to the rounding of its terms (a few ulp
        # of the largest) plus its conditioning (what one ulp of y2 changes in it)
        terms = (abs(x2) + H * abs(v) + abs(y2) + H * k[0] * abs(y1) ** (1 / 3)
                 + H * k[1] * abs(y2) ** 0.5 + H * H * (k[2] + k[3]))
        tol = 8 * np.finfo(float).eps * terms
        lo, hi = np.nextafter(y2, -np.inf), np.nextafter(y2, np.inf)
        on_break = y1 == 0.0 or y2 == 0.0
        ulp_step = 0.0 if on_break else abs(_phi(hi, x1, x2, v, k, s1, s2)
                                            - _phi(lo, x1, x2, v, k, s1, s2))
        assert abs(y2 - x2 - H * a) <= tol + ulp_step
        assert w == pytest.approx(v - H * (k[2] * s1 + k[3] * s2), rel=1e-15, abs=1e-300)
        assert y1 == 0.0 or y1 == x1 + H * y2
        # the Sign values: the sign off the breakpoints, in [-1, 1] on them
        assert (y1 != 0.0 and s1 == np.sign(y1)) or (y1 == 0.0 and abs(s1) <= 1.0)
        assert (y2 != 0.0 and s2 == np.sign(y2)) or (y2 == 0.0 and abs(s2) <= 1.0)
        if on_break:
            at_breakpoint += 1
        else:  # y2 is the root to one ulp: the residual changes sign across it
            assert _phi(lo, x1, x2, v, k, s1, s2) <= tol
            assert _phi(hi, x1, x2, v, k, s1, s2) >= -tol
    assert at_breakpoint > 50  # the set-valued branch is exercised


def test_implicit_tc_is_smooth_where_explicit_tc_chatters():
    """Noise-free rigid body, no lag: the explicit sign integrator and sig^(1/2) chatter at
    the loop rate near the origin; the backward-Euler step does not."""
    sc = replace(stabilisation(), duration=4.0)
    out = {}
    for c in ("tc", "tc_explicit"):
        r = simulate_compiled(D, sc, ideal_config("rigid"), controller=c, rival_omega=OMEGA,
                              record=True)
        u = r.extra["record"]["torque"][:, 0, :]
        late = r.extra["t"][1:] > 3.0
        out[c] = (r.acc.iadu[0], np.abs(np.diff(u, axis=0))[late].max(axis=0),
                  np.rad2deg(r.acc.max_error_late[0]))
    (iadu_i, du_i, err_i), (iadu_e, du_e, err_e) = out["tc"], out["tc_explicit"]
    print(f"\nIADU implicit {iadu_i}, explicit {iadu_e}; late max |du| {du_i} vs {du_e}")
    assert np.all(err_i < 0.01) and np.all(err_e < 0.01)  # both converge
    assert np.all(iadu_i < 0.15 * iadu_e)  # measured 1.9 / 1.8 / 1.2 vs 31 / 33 / 21 N m
    assert np.all(du_i < 0.1 * du_e)  # measured 1e-3 vs 3e-2 N m per sample


def test_implicit_tc_numpy_equals_the_flown_c():
    # the kernel flies TC's generated core (a fixed 7-step Newton root); in double it is
    # the numpy oracle's tc_implicit (Newton and bisection) to rounding
    sc = replace(load_steps(), duration=1.0)
    from designer.sim.simulate import simulate

    rc = simulate_compiled(D, sc, PlantConfig(), n=2, seed=3, controller="tc",
                           rival_omega=OMEGA, record=True, precision="f64")
    rn = simulate(D, sc, ctl.build_rival("tc", D, 2, OMEGA), PlantConfig(), n=2, seed=3,
                  record=True)
    assert np.max(np.abs(rc.extra["record"]["torque"] - rn.traj.torque)) < 1e-9


@pytest.mark.parametrize("controller", ["bssmc_sign", "tc", "anftsmc"])
def test_per_flight_gains_fly_as_each_flight_alone(controller):
    # per-flight gains (the equal-effort grid): one C context per flight from its own vector;
    # noise-free, each flight of the batch is the flight flown alone, bit for bit
    sc = replace(load_steps(), duration=0.5)  # the load's torque from the start
    cfg = replace(ideal_config("rigid"), load_mass=0.117, load_position=(0.2, 0.0, 0.0))
    omega = OMEGA * np.array([[1.0], [2.0], [0.5]])
    batch = simulate_compiled(D, sc, cfg, n=3, controller=controller, rival_omega=omega,
                              record=True)
    for f in range(3):
        alone = simulate_compiled(D, sc, cfg, n=1, controller=controller,
                                  rival_omega=omega[f:f + 1], record=True)
        np.testing.assert_array_equal(batch.extra["record"]["torque"][:, f],
                                      alone.extra["record"]["torque"][:, 0])
        np.testing.assert_array_equal(batch.acc.ise[f], alone.acc.ise[0])
    assert not np.array_equal(batch.acc.ise[0], batch.acc.ise[1])
    with pytest.raises(ValueError, match="2 rows for 3 flights"):
        simulate_compiled(D, sc, cfg, n=3, controller=controller, rival_omega=omega[:2])


def test_both_bssmc_and_tc_rows_in_the_default_table():
    for c in ("bssmc", "bssmc_sign", "tc", "tc_explicit"):
        assert c in DEFAULT_CONTROLLERS
    res = {c: {m: np.ones(3) for m in ("ise", "iadu", "iadu_applied")}
           for c in ("bssmc", "bssmc_sign", "tc", "tc_explicit")}
    rows = {r["controller"]: r for r in table2_rows(res)}
    # each variant is compared with the paper's row of its law
    assert rows["bssmc_sign"]["iadu_roll_paper"] == rows["bssmc"]["iadu_roll_paper"] == 7.921
    assert rows["tc_explicit"]["ise_roll_paper"] == rows["tc"]["ise_roll_paper"] == 0.089
    assert rows["bssmc"]["label"] != rows["bssmc_sign"]["label"]


def test_tuning_on_the_judged_plant_changes_the_gains_deterministically(tmp_path, monkeypatch):
    sc = replace(load_steps(), duration=2.0, steps=())
    monkeypatch.setenv("DESIGNER_CACHE", str(tmp_path / "first"))
    rt._TUNED.clear()  # from nothing: neither the memo nor the disk cache holds this setup
    a = tune_rivals(D, judged_setup(PlantConfig(), sc))
    assert list((tmp_path / "first").rglob("*.json")), "the tuning was not computed here"
    monkeypatch.setenv("DESIGNER_CACHE", str(tmp_path / "second"))
    rt._TUNED.clear()  # tune again from nothing (an empty cache): the same gains
    b = tune_rivals(D, judged_setup(PlantConfig(), sc))
    assert list((tmp_path / "second").rglob("*.json"))
    assert a == b
    # another judged plant, or a noise-free one, gives other gains
    sih = tune_rivals(D, judged_setup(SIH_PLANT, sc))
    quiet = tune_rivals(D, judged_setup(ideal_config("rigid"), sc))
    for other in (sih, quiet):
        assert sum(other.omega[n] != a.omega[n] for n in ctl.RIVALS) >= 3
    assert a.setup == "judged" and ideal_setup().label == "ideal" and a.scenario == "load"
    # the achieved ISE is the ISE of the chosen gains flown alone (the same noise)
    r = simulate_compiled(D, sc, PlantConfig(), controller="bssmc",
                          rival_omega=np.array([a.omega["bssmc"]]), check=False)
    np.testing.assert_array_equal(r.acc.ise[0], a.achieved_ise["bssmc"])


def test_run_simulation_rejects_an_unknown_rival_tuning(tmp_path):
    from designer.sim.run import run_simulation

    with pytest.raises(ValueError, match="rival_tuning"):
        run_simulation(D, ["stabilisation"], ["tc"], tmp_path / "out", rival_tuning="fair")
    assert not (tmp_path / "out").exists()  # nothing written


def test_the_kernel_flies_a_rival_only_with_the_gains_it_is_given():
    sc = replace(load_steps(), duration=0.1)
    with pytest.raises(ValueError, match="rival_omega"):
        simulate_compiled(D, sc, PlantConfig(), controller="bssmc")
    assert rt.tuned_omega(D, "px4") is None and rt.tuned_omega(D, "ctsmbaadc") is None
