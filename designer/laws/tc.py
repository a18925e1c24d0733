"""TC: the continuous twisting algorithm (paper ref. [14]; Torres-Gonzalez, Sanchez, Fridman,
Moreno, "Design of continuous twisting algorithm", Automatica 2017).

Per axis, with e = wrap(eta - eta_d), r = eta' - eta_d':

    a = -k1 sig^(1/3)(e) - k2 sig^(1/2)(r) + v,   v' = -k3 sign(e) - k4 sign(r),

k = (c1 L^(2/3), c2 L^(1/2), c3 L, c4 L), L = omega^3 (c = 25, 15, 2.3, 1.1 by default),
applied as u = J (a - f(eta') + eta_d''), saturated at torque_max; conditional integration: v
is not moved when the move would push u further into saturation.

``tc_explicit``: forward Euler, the control at the measured state, v += -h (k3 sign(e) +
k4 sign(r)).  ``tc``: the backward-Euler step of the whole loop on the nominal double
integrator (docs/simulation.md, "Implicit TC"), :func:`implicit_step`, a fixed number of
operations (no data-dependent loop): see its docstring for the iteration count and the bound.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from designer.design import Design
from designer.law import Layout, gyroscopic_coefficients
from designer.laws.base import (
    INERTIA,
    TORQUE_MAX,
    TORQUE_OUTPUTS,
    Blocks,
    Law,
    eq,
    model_torque,
    omega_of,
    omega_param,
    select,
    sign_sqrt,
    tracking_errors,
)
from designer.parameters import Param

COEF = (25.0, 15.0, 2.3, 1.1)  # c1..c4 (designer.sim.controllers.TC_COEF)

# implicit_step's root search: ITERATIONS Newton steps in t, d = t^3 / hz, from an upper bound
# within a factor 1.97 of the root (see implicit_step's docstring for the proof and the bound)
ITERATIONS = 7

_STATE = Layout((("v", 3, "integrator v of the twisting term (rad/s^2)"),))
_OUTPUTS = Layout(TORQUE_OUTPUTS)
_DERIVED = Layout((("k1", 3, ""), ("k2", 3, ""), ("k3", 3, ""), ("k4", 3, ""), ("J", 3, ""),
                   ("a", 3, "gyroscopic coefficients of f"), ("torque_max", 3, "")))


def _params(section: str) -> tuple[Param, ...]:
    return (
        omega_param(section, "Bandwidth of the continuous twisting law: L = omega^3, "
                    "k = (c1 L^(2/3), c2 L^(1/2), c3 L, c4 L)."),
        Param("coef", 4, "gain coefficients c1..c4 of k = (c1 L^(2/3), c2 L^(1/2), c3 L, c4 L)",
              f"{section}.coef", None, 1e-3, 1e3, "COEF", ("1", "2", "3", "4"),
              "Twisting gain coefficient c{i}",
              "Coefficient of the continuous twisting gains k = (c1 L^(2/3), c2 L^(1/2), "
              "c3 L, c4 L), L = omega^3.", None, 3),
        INERTIA,
        TORQUE_MAX,
    )


def _derive(B: Any, p: Blocks) -> Blocks:
    c1, c2, c3, c4 = p["coef"]
    L = [w**3 for w in p["omega"]]
    return {"k1": [c1 * x ** (2 / 3) for x in L], "k2": [c2 * B.sqrt(x) for x in L],
            "k3": [c3 * x for x in L], "k4": [c4 * x for x in L], "J": p["J"],
            "a": gyroscopic_coefficients(p["J"]), "torque_max": p["torque_max"]}


def _values(section: str) -> Any:
    def values(design: Design, given: Mapping[str, Sequence[float]]) -> dict[str, Sequence[float]]:
        return {"omega": tuple(omega_of(section, given)),
                "coef": tuple(given.get("coef", COEF))}
    return values


def _init(B: Any, opts: dict[str, Any], sig: Blocks) -> Blocks:
    return {"v": [0.0 * w for w in sig["omega"]]}


def _step(B: Any, opts: dict[str, Any], x: Blocks, sig: Blocks, h: Any,
          p: Blocks) -> tuple[Blocks, Blocks]:
    e, r = tracking_errors(B, sig)
    acc, dv = [], []
    for i in range(3):
        v = x["v"][i]
        k1, k2, k3, k4 = p["k1"][i], p["k2"][i], p["k3"][i], p["k4"][i]
        if opts["implicit"]:
            a, w, *_ = implicit_step(B, e[i], r[i], v, h, k1, k2, k3, k4, opts["iterations"])
            acc.append(a)
            dv.append(w - v)
        else:
            acc.append(-k1 * B.sig(e[i], 1 / 3) - k2 * sign_sqrt(B, r[i]) + v)
            dv.append(-h * (k3 * B.sign(e[i]) + k4 * B.sign(r[i])))
    u, u_sat = model_torque(B, acc, sig, p)
    # conditional integration: do not push the integrator further into saturation
    v_next = [x["v"][i] + (1 - B.gt((u[i] - u_sat[i]) * dv[i], 0.0)) * dv[i] for i in range(3)]
    return {"v": v_next}, {"torque": u_sat, "torque_cmd": u}


# ----------------------------------------------------------------------------- implicit step


def _cbrt_sig(B: Any, z: Any) -> Any:
    """sig^(1/3)(z) as |z| ** (1/3) with z's sign (the numpy step's power)."""
    return B.sign(z) * B.fabs(z) ** (1.0 / 3.0)


def _phi(B: Any, y2: Any, y1: Any, h: Any, k1: Any, k2: Any) -> Any:
    """Phi's continuous part y2 + h k1 sig^(1/3)(y1) + h k2 sig^(1/2)(y2), y1 = x1 + h y2."""
    return y2 + h * k1 * _cbrt_sig(B, y1) + h * k2 * sign_sqrt(B, y2)


def _pm(B: Any, m: Any) -> Any:
    """+1 where the 0/1 number m is 1, -1 where it is 0."""
    return 2 * m - 1


def implicit_step(B: Any, x1: Any, x2: Any, v: Any, h: Any, k1: Any, k2: Any, k3: Any,
                  k4: Any, iterations: int = ITERATIONS) -> tuple[Any, ...]:
    """One backward-Euler step of the continuous twisting loop on the nominal double
    integrator x1' = x2, x2' = a (designer.sim.controllers.tc_implicit, same cases):

        y2 = x2 + h a,  y1 = x1 + h y2,  a = -k1 sig^(1/3)(y1) - k2 sig^(1/2)(y2) + w,
        w = v - h k3 s1 - h k4 s2,  s1 in Sign(y1),  s2 in Sign(y2)

    i.e. G(y2) = Phi(y2) + h^2 (k3 Sign(y1) + k4 Sign(y2)) contains c = x2 + h v, Phi(y) =
    y + h k1 sig^(1/3)(x1 + h y) + h k2 sig^(1/2)(y) strictly increasing with slope >= 1.
    The breakpoints are y2 = b1 = -x1/h (y1 = 0) and y2 = 0; the one-sided limits of G there
    and the case they select are computed exactly as tc_implicit does: left of both (A),
    right of both (B), between them (C), or on a breakpoint (D, where the Sign values are the
    residual's projection onto [-1, 1], closed form).

    **Root (A, B, C)**: y2 = bp + sigma d, d in (0, W], from a breakpoint bp (A: the lower
    one, B: the upper one, C: the nearer one, told by G at the midpoint, W half their
    distance; in A and B, W = R) where F(d) = sigma (G(bp + sigma d) - c) rises from -R < 0
    with slope >= 1.  d = t^3 / hz (hz = h where bp = b1, so y1 = sigma t^3 and the cube
    root is t itself; hz = 1 where bp = 0): in t the term singular at bp becomes h k1 t or
    h k2 t^1.5, and F(t) is **convex** on [0, W^(1/3)]: each term f has f(0) = 0 and
    t f''/f' <= C, C = 2 in A and B (t^3: 2, t: 0, t^1.5: 1/2, the other breakpoint's term
    (e + q d)^p: 2 + 3(p - 1) q d / (e + q d) <= 2), C = 2 + 3(1 - p) d / (2W - d) <= 4 in C
    (that term is then (e - q d)^p, p = 1/2 or 1/3, its breakpoint at d = 2W).  Each term's
    elasticity t f'/f is >= 1 (t), 3/2 (t^1.5), 3 p (away from its breakpoint), 3 (t^3; the
    term toward its breakpoint), so t0 = min over the terms of where that term alone reaches
    R (and W^(1/3)), closed forms under one cube root, is >= t* and <= t* / lam, lam the root
    of sum lam^p_i = 1: lam = 0.5076 (p = 1, 3/2, 3: ratio 1.97), 0.590 (1, 3, 3), 0.630
    (3/2, 3, 3).  Newton from t0 then stays in [t*, t0] (convex: never passes the root, the
    step clamped to [0, t0] all the same) and, as F'(s) / F'(t) >= (s / t)^C for s <= t,
    eps = t / t* - 1 obeys eps' <= phi_C(eps) = eps - ((1 + eps)^(C+1) - 1) /
    ((C + 1)(1 + eps)^C) (about C/2 eps^2): from 0.97 (C = 2): 0.40, 0.10, 9.3e-3, 8.6e-5,
    7.4e-9, 5.5e-17, 3.0e-33; from 0.70 (C = 3.5): ..., 4.3e-12, 3.2e-23; from 0.59 (C = 4):
    ..., 2.8e-12, 1.6e-23.  Where bp = b1, y1 = sigma t^3 is computed from t itself, not as
    x1 + h y2 (which cancels).

    **Error bound** (7 iterations, ITERATIONS): before rounding t is within 3.2e-23 of t*
    relative, so d (y1, and y2 near 0) within 1e-22 relative: the returned root is limited
    by the rounding of F alone (as a bisection to the last bit is), and each term of a is
    within a few rounding errors of its size.  Cases and breakpoint values (R) are
    tc_implicit's, operation for operation, hence s1, s2 and w exactly.  tc_implicit forms
    y1 = x1 + h y2 after its root, which cancels near y1 = 0: its a is off the exact solution
    by up to a few k1 (eps |x1|)^(1/3) there (measured: 1e-6 of |a|), this step's by a few
    rounding errors of its terms (tests/test_laws_symbolic.py, against 60-digit solutions).

    Returns (a, w, y1, y2, s1, s2).  Every branch is computed and selected (``select``), all
    of them finite for finite inputs with h, k1, k2, k3, k4 > 0.  Libm calls per axis:
    3 + iterations cube roots (powers 1/3), 4 + iterations square roots.
    """
    c = x2 + h * v
    a3, a4 = h * h * k3, h * h * k4
    b1 = -x1 / h
    neg = B.gt(0.0, b1)  # b1 < 0: the breakpoints are (b1, 0), else (0, b1)
    lo_b, hi_b = select(neg, b1, 0.0), select(neg, 0.0, b1)
    # Phi at the breakpoints, tc_implicit's operations: at b1 the cube root term is 0, at 0
    # the square root term is
    u1 = _cbrt_sig(B, x1)
    rb1 = B.sqrt(B.fabs(b1))
    phi_b1 = b1 + h * k2 * (B.sign(b1) * rb1)
    phi_0 = h * k1 * u1

    def side_values(yb: Any, side: float) -> tuple[Any, Any, Any]:
        """Sign values just beside breakpoint yb (side -1 left, +1 right) and whether yb is
        b1 (then y1 = 0 there)."""
        at1, at0 = eq(B, yb, b1), eq(B, yb, 0.0)
        s1 = select(at1, side, _pm(B, B.gt(yb, b1)))
        s2 = select(at0, side, _pm(B, B.gt(yb, 0.0)))
        return s1, s2, at1

    def phi_at(at1: Any) -> Any:
        return select(at1, phi_b1, phi_0)

    lim = []
    for yb, side in ((lo_b, -1.0), (lo_b, 1.0), (hi_b, -1.0), (hi_b, 1.0)):
        s1, s2, at1 = side_values(yb, side)
        lim.append(phi_at(at1) + a3 * s1 + a4 * s2)

    m_a = B.gt(lim[0], c)  # left of both: s1 = s2 = -1
    m_b = B.gt(c, lim[3])  # right of both: s1 = s2 = 1
    m_c = ((1 - m_a) * (1 - m_b) * B.gt(hi_b, lo_b) * B.gt(c, lim[1]) * B.gt(lim[2], c))
    m_d = 1 - m_a - m_b - m_c  # on a breakpoint
    lo_is_b1 = eq(B, lo_b, b1)
    s1_c, s2_c = _pm(B, lo_is_b1), _pm(B, eq(B, lo_b, 0.0))
    jump_c = a3 * s1_c + a4 * s2_c

    # C: the half that holds the root, told by G at the midpoint
    mid = 0.5 * (lo_b + hi_b)
    below = B.gt(_phi(B, mid, x1 + h * mid, h, k1, k2) + jump_c - c, 0.0)
    bp_c, sg_c = select(below, lo_b, hi_b), _pm(B, below)
    width_c = select(below, mid - lo_b, hi_b - mid)
    r_c = select(below, c - lim[1], lim[2] - c)
    bp = m_a * lo_b + m_b * hi_b + m_c * bp_c + m_d * lo_b
    sg = -m_a + m_b + m_c * sg_c + m_d
    res0 = m_a * (lim[0] - c) + m_b * (c - lim[3]) + m_c * r_c + m_d  # R = -F(0+) > 0
    width = select(m_c, width_c, res0)  # W: d* <= W
    jump = m_a * (-a3 - a4) + m_b * (a3 + a4) + m_c * jump_c
    z1, z2 = eq(B, bp, b1), eq(B, bp, 0.0)  # the cube root / the square root vanishes at bp
    iz = select(z1, 1.0 / h, 1.0)  # d = t^3 iz
    ish = select(z1, 1.0 / B.sqrt(h), 1.0)  # sqrt(iz)

    # t0: where each term alone reaches R (d-units, the singular cube root in t), and W
    rho1, rho2 = res0 / (h * k1), res0 / (h * k2)
    ub = B.fabs(u1)  # |x1|^(1/3): the cube root term's argument at bp = 0
    sb = select(z2, 0.0, rb1)  # |y2|^(1/2) at bp
    d2 = select(m_c * (1 - z2),
                select(B.gt(sb, rho2), rho2 * (2.0 * sb - rho2), width),
                rho2 * (rho2 + 2.0 * sb))
    d1 = select(z1, width,
                select(m_c, select(B.gt(ub, rho1),
                                   rho1 * (3.0 * ub * ub - 3.0 * ub * rho1 + rho1 * rho1) / h,
                                   width),
                       rho1 * (3.0 * ub * ub + 3.0 * ub * rho1 + rho1 * rho1) / h))
    t_cube = (B.fmin(B.fmin(B.fmin(res0, width), d1), d2) / iz) ** (1.0 / 3.0)
    t0 = B.fmin(select(z1, rho1, t_cube), t_cube)

    def evaluate(t: Any) -> tuple[Any, Any, Any, Any, Any]:
        """y1, y2, sig^(1/3)(y1), sig^(1/2)(y2) and F'(t) at t."""
        t3 = t * t * t
        y2 = bp + sg * (t3 * iz)
        y1 = select(z1, sg * t3, x1 + h * y2)
        r1 = select(z1, t, B.fabs(y1) ** (1.0 / 3.0))
        q1 = select(z1, sg, B.sign(y1)) * r1
        s = B.sqrt(select(z2, t, B.fabs(y2)))
        q2 = select(z2, sg, B.sign(y2)) * select(z2, t * s * ish, s)
        ddt = 3.0 * t * t * iz
        slope1 = select(z1, h * k1, h * k1 * h * (t * t * iz) / (r1 * r1 + eq(B, r1, 0.0)))
        slope2 = select(z2, 1.5 * h * k2 * s * ish, h * k2 * ddt / (2.0 * s + eq(B, s, 0.0)))
        return y1, y2, q1, q2, ddt + slope1 + slope2

    t = t0
    for _ in range(iterations):
        _, y2, q1, q2, fp = evaluate(t)
        f = sg * (y2 + h * k1 * q1 + h * k2 * q2 + jump - c)
        t = B.fmin(B.fmax(t - f / (fp + eq(B, fp, 0.0)), 0.0), t0)
    y1_r, y2_r, q1_r, q2_r, _ = evaluate(t)
    s1_r = -m_a + m_b + m_c * s1_c
    s2_r = -m_a + m_b + m_c * s2_c

    # D: on a breakpoint, the Sign values there absorb the residual
    y2_d = select(B.gt(c, lim[1]), hi_b, lo_b)
    at1, at0 = eq(B, y2_d, b1), eq(B, y2_d, 0.0)
    res = c - phi_at(at1)

    def proj(x: Any) -> Any:
        return B.fmin(B.fmax(x, -1.0), 1.0)

    both = proj(res / (a3 + a4))
    s2_only1 = _pm(B, B.gt(y2_d, 0.0))
    s1_only0 = _pm(B, B.gt(y2_d, b1))
    s1_d = select(at1, select(at0, both, proj((res - a4 * s2_only1) / a3)), s1_only0)
    s2_d = select(at1, select(at0, both, s2_only1), proj((res - a3 * s1_only0) / a4))
    y1_d = select(at1, 0.0, x1 + h * y2_d)

    y1 = select(m_d, y1_d, y1_r)
    y2 = select(m_d, y2_d, y2_r)
    s1 = select(m_d, s1_d, s1_r)
    s2 = select(m_d, s2_d, s2_r)
    w = v - h * (k3 * s1 + k4 * s2)
    # on a breakpoint y1 is 0 or x1, y2 is b1 or 0: their roots are u1 and sig^(1/2)(b1)
    q1 = select(m_d, select(at1, 0.0, u1), q1_r)
    q2 = select(m_d, select(at0, 0.0, B.sign(b1) * rb1), q2_r)
    a = -k1 * q1 - k2 * q2 + w
    return a, w, y1, y2, s1, s2


def _make(name: str, title: str, implicit: bool) -> Law:
    opts = {"implicit": implicit, "iterations": ITERATIONS}
    return Law(name=name, title=title, params=_params(name), state=_STATE, outputs=_OUTPUTS,
               options=lambda design: dict(opts), init=_init, step=_step,
               values=_values(name), derive=_derive, derived=_DERIVED)


TC = _make("tc", "Continuous twisting, backward Euler", True)
TC_EXPLICIT = _make("tc_explicit", "Continuous twisting, forward Euler", False)
