"""The noise-robust variant: sig^alpha with a linear zone (controller.linear_zone).

Properties relied on (docs/derivation.md, "Linear zone"): the zone function is odd,
continuous, equal to sig^alpha for |x| >= eps and linear (slope eps^(alpha-1), its largest)
inside; eps = 0 is the paper's law bit for bit; the casadi graph (hence the C) and the numpy
oracle agree with it on; and in closed loop it removes the SIH yaw limit cycle and lowers the
torque variation of the load experiment at the same accuracy."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_law_reference import compare, sig_sensitivity
from test_sim_sih import sih_design

from designer import law
from designer.backend import NumpyOps
from designer.design import default_design
from designer.reference import sig_linear
from designer.sim.kernel import simulate_compiled
from designer.sim.run import limit_cycles, plant_config
from designer.sim.scenarios import hover, load_steps

D = default_design()
ZONE = (0.02, 0.2)


def _zone(d, z=ZONE):
    return replace(d, controller=replace(d.controller, linear_zone=z))


@pytest.mark.parametrize("a, eps", [(0.5385, 0.02), (0.7, 0.2), (0.7, 1e-4)])
def test_zone_function(a, eps):
    x = np.concatenate([np.linspace(-3 * eps, 3 * eps, 6001), [-eps, eps, 0.0]])
    y = law.sig_zone(NumpyOps, x, a, eps)
    np.testing.assert_allclose(y, sig_linear(x, a, eps), rtol=1e-15, atol=1e-300)
    out = np.abs(x) >= eps
    np.testing.assert_allclose(y[out], np.sign(x[out]) * np.abs(x[out]) ** a, rtol=1e-15)
    np.testing.assert_allclose(y[~out], eps ** (a - 1) * x[~out], rtol=1e-15)
    np.testing.assert_allclose(law.sig_zone(NumpyOps, -x, a, eps), -y, rtol=0)  # odd
    slope = np.diff(y) / np.diff(x)
    assert np.all(slope <= eps ** (a - 1) * (1 + 1e-9))  # bounded slope, largest in the zone
    # eps = 0: the paper's sig^a, identically
    np.testing.assert_array_equal(law.sig_zone(NumpyOps, x, a, 0.0), NumpyOps.sig(x, a))


def test_graph_and_oracle_agree_with_the_zone_on():
    d = _zone(D)
    excess = compare(d, np.random.default_rng(11))
    assert excess < 2.0 * sig_sensitivity(d)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_zone_removes_the_sih_yaw_limit_cycle(seed):
    d = sih_design()
    d = replace(d, vehicle=replace(d.vehicle, motor_time_constant=0.05))
    cfg = plant_config("sih")
    before = limit_cycles(simulate_compiled(d, hover(), cfg, seed=seed, record=True))
    after = limit_cycles(simulate_compiled(_zone(d), hover(), cfg, seed=seed, record=True))
    print(f"\nSIH hover, seed {seed}, paper's law {before}\nwith linear zone {ZONE}: {after}")
    assert before[2] is not None and after == [None, None, None]


def test_zone_lowers_load_iadu_3x_at_the_same_accuracy():
    """Three noise realisations (one run of three flights, the same draws for both laws):
    measured IADU / 3.35 / 3.55-3.58 / 3.97-4.04, ISE x 1.05 / 1.02 / 0.99-1.00."""
    base = simulate_compiled(D, load_steps(), plant_config("rigid"), n=3)
    zone = simulate_compiled(_zone(D), load_steps(), plant_config("rigid"), n=3)
    ratio = base.acc.iadu / zone.acc.iadu
    ise = zone.acc.ise / base.acc.ise
    print(f"\nload, rigid plant, 3 flights: IADU / {ratio.round(2)}, ISE x {ise.round(3)}")
    assert ratio.shape == (3, 3) and np.all(ratio >= 3.0) and np.all(ise <= 1.10)


def test_small_signal_check():
    from designer.analysis import Verdict
    from designer.analysis.linear_zone import check_small_signal, small_signal

    # the paper's law: the rate gain at the gyro noise level, k2 alpha2 sigma^(alpha2 - 1)
    rows = small_signal(D)
    assert rows[0]["kd"] == pytest.approx(23.0 * 0.7 * 0.007 ** -0.3)
    off = check_small_signal(D)
    assert off.verdict is Verdict.WARN and "set controller.linear_zone" in off.fix
    on = check_small_signal(_zone(D))
    assert on.verdict is Verdict.PASS and "finite time to it, then exponential" in on.value
    assert small_signal(_zone(D))[0]["kd"] == pytest.approx(23.0 * 0.2 ** -0.3)
    slow = _zone(replace(D, vehicle=replace(D.vehicle, motor_time_constant=0.05)))
    assert "widen controller.linear_zone" in check_small_signal(slow).fix
