"""The noise-robust variant: sig^alpha with a linear zone (controller.linear_zone).

Properties relied on (docs/derivation.md, "Linear zone"): the zone function is odd,
continuous, equal to sig^alpha for |x| >= eps and linear (slope eps^(alpha-1), its largest)
inside; eps = 0 is the paper's law bit for bit; the casadi graph (hence the C) and the numpy
oracle agree with it on; the sliding dynamics e'' = -k1 sig_eps^a1(e) - k2 sig_eps^a2(e') are
globally asymptotically stable (V = k1 Phi1(e) + e'^2 / 2 decreases, mixed strips included),
the box |e| < eps_e, |e'| < eps_r is not invariant but the ellipse kp e^2 + e'^2 <= min(kp
eps_e^2, eps_r^2) is; a residual delta(t) bounded by delta_max gives |e| up to
kp ||g||_1 delta_max / kp (g the impulse response of 1 / (s^2 + kd s + kp)), delta_max / kp
only for a constant one or zeta >= 1; and in closed loop it removes the SIH yaw limit cycle and
lowers the torque variation of the load experiment at the same accuracy."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm
from test_law_reference import compare, sig_sensitivity
from test_sim_sih import sih_design

from designer import law
from designer.analysis.linear_zone import small_signal
from designer.backend import NumpyOps
from designer.design import default_design, load_design
from designer.reference import sig_linear
from designer.sim.kernel import simulate_compiled
from designer.sim.run import limit_cycles, plant_config
from designer.sim.scenarios import hover, load_steps

D = default_design()
ZONE = (0.02, 0.2)
DOCS = Path(__file__).resolve().parents[1] / "docs"
PX4MATCH = load_design(DOCS / "sih_px4match" / "design.toml")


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


# ---- the sliding dynamics e'' = -k1 sig_eps^a1(e) - k2 sig_eps^a2(e') (docs/derivation.md,
# "Linear zone", Guarantee): the disturbance compensated, the manifold reached


def _phi(x: np.ndarray, a: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """law.sig_zone's expression with per-flow a, eps (test_zone_function: the same numbers)."""
    ax = np.abs(x)
    return np.sign(x) * np.maximum(ax, eps) ** a * np.minimum(ax / eps, 1.0)


def _sliding(pairs) -> tuple:
    """(rhs, kp, kd, eps_e, eps_r) of the sliding dynamics of (design, axis) pairs, one flow
    each, vectorised (arrays of len(pairs))."""
    c = [d.controller for d, _ in pairs]
    k1 = np.array([ci.k1[i] for ci, (_, i) in zip(c, pairs, strict=True)])
    k2 = np.array([ci.k2[i] for ci, (_, i) in zip(c, pairs, strict=True)])
    a1, a2 = np.array([ci.alpha1 for ci in c]), np.array([ci.alpha2 for ci in c])
    eps_e, eps_r = np.array([ci.linear_zone for ci in c]).T

    def rhs(_t, y):
        return np.stack([y[1], -k1 * _phi(y[0], a1, eps_e) - k2 * _phi(y[1], a2, eps_r)])
    return rhs, k1 * eps_e ** (a1 - 1.0), k2 * eps_r ** (a2 - 1.0), eps_e, eps_r


def _flow(rhs, y0, t: float = 8.0, h: float = 2e-3) -> np.ndarray:
    """Classical Runge-Kutta from y0 (2, n): (2, n, steps + 1)."""
    y = np.array(y0, dtype=float)
    out = [y]
    for k in range(round(t / h)):
        tk = k * h
        a = rhs(tk, y)
        b = rhs(tk + h / 2, y + h / 2 * a)
        c = rhs(tk + h / 2, y + h / 2 * b)
        y = y + h / 6 * (a + 2 * b + 2 * c + rhs(tk + h, y + h * c))
        out.append(y)
    return np.stack(out, axis=-1)


def test_sliding_dynamics_are_globally_asymptotically_stable_through_the_strips():
    """V = k1 Phi1(e) + r^2 / 2 (Phi1 the integral of sig_eps^a1) has V' = -k2 r
    sig_eps^a2(r) <= 0, zero only on r = 0, where r' != 0 unless e = 0 (LaSalle): checked along
    flows that start in the paper's region, in both mixed strips (one coordinate in its zone,
    the other not) and in the box, for the SIH px4match design (yaw: kp 10, kd 3)."""
    c = PX4MATCH.controller
    eps_e, eps_r = c.linear_zone
    # the paper's region, a strip each (|e'| < eps_r; |e| < eps_e), the box
    y0 = np.array([[1.0, 1.0, 0.5 * eps_e, -0.5 * eps_e], [2.0, 0.5 * eps_r, 3.0, 0.5 * eps_r]])
    rhs = _sliding([(PX4MATCH, 2)] * 4)[0]
    y = _flow(rhs, y0)
    e_grid = np.linspace(0.0, 2.0, 20001)
    phi = law.sig_zone(NumpyOps, e_grid, c.alpha1, eps_e)
    big_phi = np.concatenate([[0.0], np.cumsum((phi[1:] + phi[:-1]) / 2 * np.diff(e_grid))])
    v = c.k1[2] * np.interp(np.abs(y[0]), e_grid, big_phi) + y[1] ** 2 / 2
    assert np.all(np.diff(v, axis=-1) <= 1e-7 * v[:, :1])  # non-increasing
    assert np.all(np.hypot(y[0, :, -1], y[1, :, -1]) < 1e-3 * np.hypot(*y0))  # converges


def test_the_box_is_not_invariant_the_ellipse_is():
    """From e = 0, e' = 0.99 eps_r (inside the box) the SIH px4match yaw axis (zeta 0.47)
    leaves the box, to |e| = 3.2 eps_e; from the boundary of the ellipse kp e^2 + e'^2 =
    min(kp eps_e^2, eps_r^2) (a sublevel set of V inside the box, where V = (kp e^2 + e'^2) /
    2) no flow leaves the box, on any axis of the shipped zone designs."""
    rhs, kp, kd, eps_e, eps_r = _sliding([(PX4MATCH, 2)])
    y = _flow(rhs, [[0.0], [0.99 * eps_r[0]]], 3.0)
    out = np.abs(y[0]).max() / eps_e[0]
    print(f"\npx4match yaw, kp {kp[0]:.3g} kd {kd[0]:.3g}: max |e| / eps_e {out:.3f}")
    assert out > 3.0
    th = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    designs = (PX4MATCH, load_design(DOCS / "sih_smooth" / "design.toml"), _zone(D))
    pairs = [(d, i) for d in designs for i in range(3) for _ in th]
    rhs, kp, _, eps_e, eps_r = _sliding(pairs)
    c2 = np.minimum(kp * eps_e ** 2, eps_r ** 2)
    ang = np.tile(th, 3 * len(designs))
    y = _flow(rhs, [np.sqrt(c2 / kp) * np.cos(ang), np.sqrt(c2) * np.sin(ang)], 3.0)
    assert np.all(np.abs(y[0]) <= eps_e[:, None] * (1 + 1e-9))
    assert np.all(np.abs(y[1]) <= eps_r[:, None] * (1 + 1e-9))
    assert np.all(kp[:, None] * y[0] ** 2 + y[1] ** 2 <= c2[:, None] * (1 + 1e-9))


def _l1(kp: float, kd: float) -> float:
    """kp ||g||_1, g the impulse response of 1 / (s^2 + kd s + kp) (1 when g >= 0)."""
    r = np.roots([1.0, kd, kp])
    t = np.linspace(0.0, 30.0 / min(-r.real), 300001)
    g = ((np.exp(r[0] * t) - np.exp(r[1] * t)) / (r[0] - r[1])).real
    return float(kp * np.sum((np.abs(g[1:]) + np.abs(g[:-1])) / 2 * np.diff(t)))


def test_a_varying_residual_exceeds_delta_over_kp_unless_the_zone_loop_is_overdamped():
    """In the box, e'' + kd e' + kp e = delta(t): a constant delta settles at delta / kp; a
    varying one bounded by delta_max reaches ||g||_1 delta_max, which the worst delta (delta_max
    sign g(T - t)) attains: 1.11 delta / kp on px4match roll and pitch (zeta 0.69), 1.45 on yaw
    (zeta 0.47), exactly 1 for zeta >= 1 (the paper's gains with the zone [0.02, 0.2] on roll,
    zeta 1.2)."""
    ratios = [_l1(r["kp"], r["kd"]) for r in small_signal(PX4MATCH)]
    print(f"\npx4match kp ||g||_1: {np.round(ratios, 3)}")
    assert ratios[0] == pytest.approx(1.110, abs=2e-3)
    assert ratios[2] == pytest.approx(1.451, abs=2e-3)
    rows = small_signal(_zone(D))
    kp, kd = rows[0]["kp"], rows[0]["kd"]
    assert kd / (2 * np.sqrt(kp)) > 1.0 and _l1(kp, kd) == pytest.approx(1.0, abs=1e-6)
    # the worst residual attains it: flown on the linear loop (exact for a held input), e(T)
    # against delta_max / kp; a constant one settles at delta / kp
    kp, kd = small_signal(PX4MATCH)[2]["kp"], small_signal(PX4MATCH)[2]["kd"]
    r = np.roots([1.0, kd, kp])
    h, big_t = 1e-3, 12.0
    a = np.array([[0.0, 1.0], [-kp, -kd]])
    ad = expm(a * h)
    bd = np.linalg.solve(a, (ad - np.eye(2)) @ np.array([0.0, 1.0]))
    t = (np.arange(round(big_t / h)) + 0.5) * h
    worst = np.sign(((np.exp(r[0] * (big_t - t)) - np.exp(r[1] * (big_t - t)))
                     / (r[0] - r[1])).real)
    for u in (worst, np.ones_like(t)):
        x = np.zeros(2)
        for uk in u:
            x = ad @ x + bd * uk
        print(f"kp e(T) {kp * x[0]:.4f}")
        assert kp * x[0] == pytest.approx(ratios[2] if u is worst else 1.0, rel=2e-3)
