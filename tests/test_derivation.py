"""The properties of the paper that docs/derivation.md relies on, checked symbolically."""

from __future__ import annotations

import numpy as np
import sympy as sp

from designer import law
from designer.attitude import euler_from_quaternion, quaternion_from_euler
from designer.backend import NumpyOps, SympyOps
from designer.model import symbolic_model

B = SympyOps


def _law_symbols():
    e, r, k1, k2, dhat, accd, un = sp.symbols("e r k1 k2 dhat accd u_n", real=True)
    a1, a2 = sp.Rational(7, 13), sp.Rational(7, 10)
    return e, r, k1, k2, dhat, accd, un, a1, a2


def test_eq14_sliding_variable_under_the_control():
    """Substituting u (eqs. 9, 11 with eta_d'') into the model: s = u_n + d - d_hat."""
    m = symbolic_model()
    e, r, k1, k2, dhat, accd, un, a1, a2 = _law_symbols()
    for i in range(3):
        gu = law.control_acceleration(B, m.f[i], e, r, k1, k2, a1, a2, dhat, accd, un)
        u = gu / m.g[i]
        acc = m.acceleration[i].subs(m.u[i], u)
        s = law.manifold(B, acc - accd, e, r, k1, k2, a1, a2)
        assert sp.simplify(s - (un + m.d[i] - dhat)) == 0


def test_s_hat_from_the_observer_acceleration():
    """eta'' replaced by gamma0' = Lambda0 + f + g u gives s_hat = u_n + Lambda0 - gamma1."""
    m = symbolic_model()
    e, r, k1, k2, _, accd, un, a1, a2 = _law_symbols()
    g0, g1, g2, y = sp.symbols("gamma0 gamma1 gamma2 y", real=True)
    lam = sp.symbols("l0:3", positive=True)
    lam0, _, _ = law.observer_terms(B, g0, g1, g2, y, list(lam))
    for i in range(3):
        gu = law.control_acceleration(B, m.f[i], e, r, k1, k2, a1, a2, g1, accd, un)
        gamma0_dot = lam0 + m.f[i] + gu
        s = law.manifold(B, gamma0_dot - accd, e, r, k1, k2, a1, a2)
        assert sp.simplify(s - (un + lam0 - g1)) == 0


def test_observer_error_dynamics():
    """With e0 = gamma0 - eta', e0' = Lambda0 - d: gamma1 estimates d (an acceleration)."""
    m = symbolic_model()
    g0, g1, g2, y = sp.symbols("gamma0 gamma1 gamma2 y", real=True)
    lam = sp.symbols("l0:3", positive=True)
    lam0, _, _ = law.observer_terms(B, g0, g1, g2, y, list(lam))
    gu = sp.Symbol("gu", real=True)
    gamma0_dot = lam0 + m.f[0] + gu
    eta_ddot = m.f[0] + gu + m.d[0]
    e0_dot = sp.simplify(gamma0_dot - eta_ddot)
    assert sp.simplify(e0_dot - (lam0 - m.d[0])) == 0
    # at e0 = 0 (y = gamma0), Lambda0 = gamma1: so e0 = 0 held forces gamma1 = d
    assert sp.simplify(lam0.subs(y, g0) - g1) == 0


def test_implicit_reaching_update_solves_the_inclusion():
    """(1 + h mu) u+ = u - h K sigma with sigma in Sgn(u+ + c), K = nu + mu |u|."""
    rng = np.random.default_rng(0)
    for _ in range(5000):
        un, c = rng.normal() * rng.choice([1e-6, 1.0, 10.0]), rng.normal() * rng.choice([1e-6, 1.0])
        h, nu, mu = 0.0025, rng.uniform(1e-3, 5.0), rng.uniform(0.01, 2.0)
        up = law.reaching_update(NumpyOps, un, c, h, nu, mu, implicit=True)
        K = nu + mu * abs(un)
        sigma = (un - (1 + h * mu) * up) / (h * K)
        s_next = up + c
        assert -1 - 1e-9 <= sigma <= 1 + 1e-9
        if abs(s_next) > 1e-9 * max(1.0, abs(c)):
            assert np.sign(s_next) == np.sign(sigma) and abs(abs(sigma) - 1) < 1e-9


def test_euler_rates_match_quaternion_kinematics():
    """eta' = W(eta) omega agrees with the finite difference of q' = q (x) [0, omega] / 2."""
    rng = np.random.default_rng(1)
    for _ in range(200):
        eta = rng.uniform([-1.0, -1.0, -3.0], [1.0, 1.0, 3.0])
        omega = rng.normal(size=3)
        q = quaternion_from_euler(eta)
        w, x, y, z = q
        p, qq, r = omega
        qdot = 0.5 * np.array(
            [
                -x * p - y * qq - z * r,
                w * p + y * r - z * qq,
                w * qq + z * p - x * r,
                w * r + x * qq - y * p,
            ]
        )
        eps = 1e-6
        fd = (euler_from_quaternion(q + eps * qdot) - euler_from_quaternion(q - eps * qdot)) / (
            2 * eps
        )
        rates = np.array(law.euler_rates(NumpyOps, list(eta), list(omega)))
        assert np.allclose(rates, fd, atol=1e-6)


def test_wrap_range():
    x = np.linspace(-20, 20, 10001)
    from designer.backend import wrap

    w = wrap(NumpyOps, x)
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    assert np.allclose(np.sin(w), np.sin(x)) and np.allclose(np.cos(w), np.cos(x))


def test_gamma1_estimates_d_and_gamma2_its_derivative():
    """Numerically: with |d''| <= L, gamma1 -> d (rad/s^2) and gamma2 -> d' (not 'd_hat')."""
    h, L = 1e-4, 1.2
    lam = [2.0 * L ** (1 / 3), 4.5 * L**0.5, 2.0 * L]
    t = np.arange(0.0, 12.0, h)
    d, d_dot = np.sin(t), np.cos(t)  # |d''| = |sin| <= 1 < L
    y = 1.0 - np.cos(t)  # eta' with eta'' = d (known part f + g u = 0)
    g0, g1, g2 = 0.0, 0.0, 0.0
    e1, e2 = [], []
    for k in range(t.size):
        e1.append(g1 - d[k])
        e2.append(g2 - d_dot[k])
        l0, l1, l2 = law.observer_terms(NumpyOps, g0, g1, g2, y[k], lam)
        g0, g1, g2 = g0 + h * l0, g1 + h * l1, g2 + h * l2
    late = t > 8.0
    assert np.max(np.abs(np.array(e1)[late])) < 1e-3
    assert np.max(np.abs(np.array(e2)[late])) < 2e-2


def test_d_term_manifold_and_its_tau_d_to_0_limit():
    """With the D term (docs/derivation.md, "Rate-error derivative feedback") the control
    substituted into the model gives r' + k_dd z + k1 sig^a1(e) + k2 sig^a2(r) = u_n + d -
    d_hat exactly, z = (r - r_f) / (h + tau_d) the filtered derivative (any tau_d); with z = r'
    (tau_d -> 0) that is (1 + k_dd) r' + ... , the paper's manifold with the gains over
    (1 + k_dd)."""
    m = symbolic_model()
    e, r, k1, k2, dhat, accd, un, a1, a2 = _law_symbols()
    kdd, r_f, h, tau_d = sp.symbols("k_dd r_f h tau_d", positive=True)
    z = law.rate_derivative(r, r_f, h, tau_d)
    for i in range(3):
        gu = law.control_acceleration(B, m.f[i], e, r, k1, k2, a1, a2, dhat, accd, un) - kdd * z
        r_dot = m.acceleration[i].subs(m.u[i], gu / m.g[i]) - accd
        s_d = law.manifold(B, r_dot, e, r, k1, k2, a1, a2) + kdd * z
        assert sp.simplify(s_d - (un + m.d[i] - dhat)) == 0
    # tau_d -> 0: z = r', s_D = (1 + k_dd) r' + k1 sig^a1(e) + k2 sig^a2(r), so s_D = 0 is
    # r' = -(k1 sig^a1(e) + k2 sig^a2(r)) / (1 + k_dd)
    rd = sp.Symbol("rdot", real=True)
    s_d = law.manifold(B, rd, e, r, k1, k2, a1, a2) + kdd * rd
    assert sp.diff(s_d, rd) == 1 + kdd
    assert sp.simplify(s_d.subs(rd, 0) - (k1 * B.sig(e, a1) + k2 * B.sig(r, a2))) == 0


def test_d_term_sliding_dynamics_with_the_filter_are_hurwitz_for_all_gains():
    """tau_d > 0, in the linear zone: e' = r, r' = -kp e - kd r - k_dd z, tau_d z' = r' - z
    (z the low-passed r') has the characteristic polynomial tau_d p^3 + (1 + k_dd + tau_d kd)
    p^2 + (kd + tau_d kp) p + kp, Hurwitz for all kp, kd, tau_d > 0, k_dd >= 0 (Routh: positive
    coefficients and a2 a1 - a3 a0 = (1 + k_dd) kd + tau_d kd^2 + k_dd tau_d kp + tau_d^2 kd kp
    > 0)."""
    kp, kd, tau_d = sp.symbols("k_p k_d tau_d", positive=True)
    kdd = sp.Symbol("k_dd", nonnegative=True)
    p = sp.Symbol("p")
    # states (e, r, z): r' = -kp e - kd r - kdd z, z' = (r' - z) / tau_d
    rdot = [-kp, -kd, -kdd]
    a = sp.Matrix([[0, 1, 0], rdot,
                   [rdot[0] / tau_d, rdot[1] / tau_d, (rdot[2] - 1) / tau_d]])
    char = sp.expand(a.charpoly(p).as_expr() * tau_d)
    want = tau_d * p**3 + (1 + kdd + tau_d * kd) * p**2 + (kd + tau_d * kp) * p + kp
    assert sp.simplify(char - want) == 0
    c3, c2, c1, c0 = (want.coeff(p, k) for k in (3, 2, 1, 0))
    routh = sp.expand(c2 * c1 - c3 * c0)
    assert sp.simplify(routh - ((1 + kdd) * kd + tau_d * kd**2 + kdd * tau_d * kp
                                + tau_d**2 * kd * kp)) == 0
    assert all(t.is_positive or t.is_nonnegative for t in sp.Add.make_args(routh))
    assert routh.subs(kdd, 0).is_positive
