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
