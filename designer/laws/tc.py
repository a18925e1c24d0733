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

from collections.abc import Callable, Mapping, Sequence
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
# within a factor 1.97 of the root (see implicit_step's docstring for the proof and the bound);
# the single-precision core takes ITERATIONS_F32, where the recursion passes float's 2^-24
ITERATIONS = 7
ITERATIONS_F32 = 6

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
    v = x["v"]
    k1, k2, k3, k4 = p["k1"], p["k2"], p["k3"], p["k4"]
    if opts["implicit"]:
        axes = [(e[i], r[i], v[i], h, k1[i], k2[i], k3[i], k4[i]) for i in range(3)]
        res = implicit_steps(B, axes, opts["iterations"])
        acc = [a for a, *_ in res]
        dv = [res[i][1] - v[i] for i in range(3)]
    else:
        acc = [-k1[i] * B.sig(e[i], 1 / 3) - k2[i] * sign_sqrt(B, r[i]) + v[i]
               for i in range(3)]
        dv = [-h * (k3[i] * B.sign(e[i]) + k4[i] * B.sign(r[i])) for i in range(3)]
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

    **Root (A, B, C)**: y2 = bp + sigma d, d in (0, W], from a breakpoint bp (A: the lower one,
    B: the upper one, C: the nearer one, told by G at the midpoint, W half their distance: a
    rounding error in that choice leaves the root within it of the middle, where the clamped
    iteration stops; in A and B, W = R) where F(d) = sigma (G(bp + sigma d) - c) rises from -R <
    0 with slope >= 1. d = t^3 / hz (hz = h where bp = b1, so y1 = sigma t^3 and the cube root
    is t itself; hz = 1 where bp = 0): in t the term singular at bp becomes h k1 t or h k2 t^1.5
    (times h^-1/2 where both breakpoints coincide), and F(t) is **convex** on [0, W^(1/3)]: each
    term f of F + R has f(0) = 0 and 0 <= t f''/f' <= C, C = 2 in A and B (t^3: 2, t: 0, t^1.5:
    1/2, the other breakpoint's term (e + q d)^p, p = 1/2 or 1/3: 2 + 3(p - 1) q d / (e + q d)
    in [3p - 1, 2]), C = 2 + 3(1 - p) d / (2W - d) <= 3.5 (p = 1/2) or 4 (p = 1/3) in C, where
    that term is -(e - q d)^p, its breakpoint at d = 2W, and d <= W. Each term's elasticity t
    f'/f is >= 1 (t), 3/2 (t^1.5), 3 p (away from its breakpoint), 3 (t^3; the term toward its
    breakpoint), so t0 = min over the terms of where that term alone reaches R (and W^(1/3)),
    closed forms under one cube root, is >= t* and <= t* / lam, lam the root of sum lam^p_i = 1:
    lam = 0.5076 (p = 1, 3/2, 3: ratio 1.97), 0.590 (1, 3, 3), 0.630 (3/2, 3, 3), so t* is in
    [t0 / 2, t0]. Newton from t0 then stays in [t*, t0] (convex: never passes the root; the step
    is clamped to [t0 / 2, t0] all the same, where F' > 0) and, as F'(s) / F'(t) >= (s / t)^C
    for s <= t, eps = t / t* - 1 obeys eps' <= phi_C(eps) = eps - ((1 + eps)^(C+1) - 1) / ((C +
    1)(1 + eps)^C) (about C/2 eps^2): from 0.97 (C = 2): 0.40, 0.10, 9.3e-3, 8.6e-5, 7.4e-9,
    5.5e-17, 3.0e-33; from 0.70 (C = 3.5): ..., 4.3e-12, 3.2e-23; from 0.59 (C = 4): ...,
    2.8e-12, 1.6e-23. Where bp = b1, y1 = sigma t^3 is computed from t itself, not as x1 + h y2
    (which cancels).

    **Error bound** (7 iterations, ITERATIONS): before rounding t is within 3.2e-23 of t*
    relative, so d (y1, and y2 near 0) within 1e-22 relative, and |y1|^(1/3) where bp = 0, taken
    by its tangent at the last iterate, within 2 (4.3e-12)^2 = 4e-23 more (the last step is at
    most the sixth iterate's error; t^2 |r''| / r <= 4 for r = (e + q t^3)^(1/3), e + q t^3 >= e
    / 2): the returned root is limited by the rounding of F alone (as a bisection to the last
    bit is), and each term of a is within a few rounding errors of its size.  **In float**
    (ITERATIONS_F32 = 6, the f32 core's): after 6 steps t is within 4.3e-12 of t* relative in
    case C (the slowest; 3.2e-23 is the seventh), 5.5e-17 in A and B, and the finish's tangent
    adds at most 2 (1.6e-6)^2 = 5e-12 (the fifth iterate's error bounds the last step): both far
    below float's unit roundoff 6e-8, so the float root too is limited by the rounding of F
    alone (5 steps would not do: 1.6e-6 in case C).  Cases and
    breakpoint values (R) are tc_implicit's, operation for operation, hence s1, s2 and w
    exactly. tc_implicit forms y1 = x1 + h y2 after its root, which cancels near y1 = 0: its a
    is off the exact solution by up to a few k1 (eps |x1|)^(1/3) there (measured: 1e-6 of |a|),
    this step's by a few rounding errors of its terms (tests/test_laws_symbolic.py, against
    60-digit solutions).

    Returns (a, w, y1, y2, s1, s2).  Every branch is computed and selected (``select``), all
    of them finite for finite inputs with h, k1, k2, k3, k4 > 0.  Libm calls per axis:
    2 + iterations cube roots (powers 1/3: x1, t0, each iterate) and 2 + iterations square
    roots (|b1|, each iterate, the root; sqrt(h) once for all axes); one division per Newton
    step (F / F' as F den / (F' den), den > 0 the smooth term's denominator); no
    data-dependent loop.
    """
    return implicit_steps(B, [(x1, x2, v, h, k1, k2, k3, k4)], iterations)[0]


def implicit_steps(B: Any, axes: Sequence[Sequence[Any]],
                   iterations: int = ITERATIONS) -> list[tuple[Any, ...]]:
    """:func:`implicit_step` of several axes ((x1, x2, v, h, k1, k2, k3, k4) each), their
    Newton steps taken in turn: the lower clamp of an axis's step n is t0 / 2 + fmin(0, the
    previous axis's iterate n - 1), which is t0 / 2 (every iterate is >= 0), so the values are
    implicit_step's, but the graph, printed depth first, then computes the axes' chains side
    by side and the processor overlaps them instead of running one after the other."""
    hs = {id(ax[3]): ax[3] for ax in axes}
    inv = {k: (1.0 / h, 1.0 / B.sqrt(h)) for k, h in hs.items()}  # 1/h, 1/sqrt(h) once per h
    parts = [_implicit_parts(B, *ax, *inv[id(ax[3])]) for ax in axes]
    ts = [p[0] for p in parts]
    if iterations < 1:
        raise ValueError("implicit_steps: at least one Newton step")
    for _ in range(iterations):
        ts = [p[1](ts[i], 0.5 * p[0] + B.fmin(0.0, ts[i - 1]) if len(ts) > 1 else 0.5 * p[0])
              for i, p in enumerate(parts)]
    return [p[2](t) for p, t in zip(parts, ts, strict=True)]


def _implicit_parts(B: Any, x1: Any, x2: Any, v: Any, h: Any, k1: Any, k2: Any, k3: Any,
                    k4: Any, ih: Any, irh: Any) -> tuple[Any, Callable[[Any, Any], Any],
                                                         Callable[[Any], tuple[Any, ...]]]:
    """implicit_step's setup: the start t0, one Newton step (t, lo) -> t' and the finish
    t -> (a, w, y1, y2, s1, s2); ih = 1 / h, irh = 1 / sqrt(h) (shared by the axes)."""
    c = x2 + h * v
    hk1, hk2 = h * k1, h * k2
    a3, a4 = h * h * k3, h * h * k4
    b1 = -x1 / h
    neg = B.gt(0.0, b1)  # b1 < 0: the breakpoints are (b1, 0), else (0, b1)
    zb = eq(B, b1, 0.0)  # both at 0 (x1 = 0)
    lo_b, hi_b = select(neg, b1, 0.0), select(neg, 0.0, b1)
    lo_is_b1, hi_is_b1 = neg + zb, 1 - neg  # and lo_b is 0 unless neg, hi_b unless not
    # Phi at the breakpoints, tc_implicit's operations: at b1 the cube root term is 0, at 0
    # the square root term is
    u1 = _cbrt_sig(B, x1)
    rb1 = B.sqrt(B.fabs(b1))
    phi_b1 = b1 + h * k2 * (B.sign(b1) * rb1)
    phi_0 = h * k1 * u1

    def phi_at(at1: Any) -> Any:
        return select(at1, phi_b1, phi_0)

    # G's limits beside lo_b and hi_b, tc_implicit's (Phi + a3 s1 + a4 s2, the Sign values
    # there: left of lo_b both -1, right of hi_b both +1; between them s1 = +1 right of b1,
    # s2 = +1 right of 0)
    p_lo, p_hi = phi_at(lo_is_b1), phi_at(hi_is_b1)
    s1_c, s2_c = _pm(B, lo_is_b1), _pm(B, 1 - neg)
    lim = [p_lo + a3 * -1.0 + a4 * -1.0, p_lo + a3 * s1_c + a4 * s2_c,
           p_hi + a3 * _pm(B, neg) + a4 * _pm(B, 1 - neg - zb), p_hi + a3 * 1.0 + a4 * 1.0]

    m_a = B.gt(lim[0], c)  # left of both: s1 = s2 = -1
    m_b = B.gt(c, lim[3])  # right of both: s1 = s2 = 1
    m_c = (1 - m_a) * (1 - m_b) * (1 - zb) * B.gt(c, lim[1]) * B.gt(lim[2], c)
    m_d = 1 - m_a - m_b - m_c  # on a breakpoint
    jump_c = a3 * s1_c + a4 * s2_c

    # C: the half that holds the root, told by G at the midpoint b1 / 2 (y1 = x1 / 2 there);
    # a rounding error in that choice only leaves the root within its rounding of the middle
    # (where the iteration then stops: it is clamped to the half)
    g_mid = (0.5 * b1 + hk1 * (u1 * 2.0 ** (-1.0 / 3.0))
             + hk2 * (B.sign(b1) * (rb1 * 0.5 ** 0.5)) + jump_c - c)
    below = B.gt(g_mid, 0.0)
    bp_c, sg_c = select(below, lo_b, hi_b), _pm(B, below)
    r_c = select(below, c - lim[1], lim[2] - c)
    bp = m_a * lo_b + m_b * hi_b + m_c * bp_c + m_d * lo_b
    sg = -m_a + m_b + m_c * sg_c + m_d
    res0 = m_a * (lim[0] - c) + m_b * (c - lim[3]) + m_c * r_c + m_d  # R = -F(0+) > 0
    width = select(m_c, 0.5 * B.fabs(b1), res0)  # W: d* <= W
    jump = m_a * (-a3 - a4) + m_b * (a3 + a4) + m_c * jump_c
    z1, z2 = eq(B, bp, b1), eq(B, bp, 0.0)  # the cube root / the square root vanishes at bp
    iz = select(z1, ih, 1.0)  # d = t^3 iz
    ish = select(z1, irh, 1.0)  # sqrt(iz)

    # t0: where each term alone reaches R (d-units, the singular cube root in t), and W
    rho1, rho2 = res0 * (1.0 / hk1), res0 * (1.0 / hk2)  # the reciprocals off the chain
    ub = B.fabs(u1)  # |x1|^(1/3): the cube root term's argument at bp = 0
    sb = select(z2, 0.0, rb1)  # |y2|^(1/2) at bp
    d2 = select(m_c * (1 - z2),
                select(B.gt(sb, rho2), rho2 * (2.0 * sb - rho2), width),
                rho2 * (rho2 + 2.0 * sb))
    d1 = select(z1, width,
                select(m_c, select(B.gt(ub, rho1),
                                   rho1 * (3.0 * ub * ub - 3.0 * ub * rho1 + rho1 * rho1) * ih,
                                   width),
                       rho1 * (3.0 * ub * ub + 3.0 * ub * rho1 + rho1 * rho1) * ih))
    t_cube = (B.fmin(B.fmin(B.fmin(res0, width), d1), d2) * select(z1, h, 1.0)) ** (1.0 / 3.0)
    t0 = B.fmin(select(z1, rho1, t_cube), t_cube)

    # loop invariants: y2 = bp + sg iz t^3, y1 = e1 + f1 t^3 (sg t^3 where bp = b1, else
    # x1 + h y2 with bp = 0); sig^(1/3)(y1) = sg t where bp = b1, else sign(x1) |y1|^(1/3)
    # (y1 keeps x1's sign: d <= W); sig^(1/2)(y2) = sg t^1.5 ish where bp = 0, else sign(b1)
    # |y2|^(1/2) (the same, about b1)
    nz1, nz2 = 1 - z1, 1 - z2
    f2 = sg * iz
    e1, f1 = nz1 * x1, sg * (z1 + nz1 * h)
    sign1 = z1 * sg + nz1 * B.sign(x1)
    sign2 = z2 * sg + nz2 * B.sign(b1)
    # F(t) = sg (y2 + h k1 q1 + h k2 q2 + jump - c) = k0 + iz t^3 + a1 t + b1c r1c + s (a2 t + b2)
    k0 = sg * (bp + (jump - c))
    a1, b1c = hk1 * (sg * sign1) * z1, hk1 * (sg * sign1) * nz1
    a2, b2 = hk2 * (sg * sign2) * z2 * ish, hk2 * (sg * sign2) * nz2
    # F'(t) = 3 iz t^2 + h k1 z1 + 1.5 h k2 ish s z2 + t^2 n / den: the one smooth term's
    # slope, h^2 k1 t^2 / r1c^2 where bp = 0, 1.5 h k2 iz t^2 / s where bp = b1 (both 0, and
    # den >= 1, where both breakpoints are at 0); den > 0 where n is not 0
    iz3, hk1z, hk2z = 3.0 * iz, hk1 * z1, 1.5 * hk2 * ish * z2
    n_sm = hk1 * h * nz1 + 1.5 * hk2 * iz * nz2 * z1

    def cube(t: Any) -> tuple[Any, Any, Any]:
        """t^3, y1 and y2 at t."""
        t3 = t * t * t
        return t3, e1 + f1 * t3, bp + f2 * t3

    def newton(t: Any, lo: Any) -> Any:
        """One Newton step from t, clamped to [lo, t0] (lo is t0 / 2 <= t*, so F' > 0);
        keeps |y1|^(1/3) at t and its slope for :func:`finish`."""
        t3, y1, y2 = cube(t)
        tt = t * t
        r1c = B.fabs(y1) ** (1.0 / 3.0)
        s = B.sqrt(z2 * t + nz2 * B.fabs(y2))  # sqrt(t) where bp = 0, else |y2|^(1/2)
        f = k0 + iz * t3 + a1 * t + b1c * r1c + s * (a2 * t + b2)
        den = z1 * (z2 + s) + nz1 * (r1c * r1c)
        # f / F' with F' den = (3 iz t^2 + h k1 z1 + 1.5 h k2 ish s z2) den + n t^2 > 0: one
        # division a step
        fpd = (iz3 * tt + hk1z + hk2z * s) * den + n_sm * tt
        t_next = B.fmin(B.fmax(t - f * den / fpd, lo), t0)
        last[:] = [t, r1c, dr1 * tt / den]
        return t_next

    last: list[Any] = []
    dr1 = nz1 * f1 * sign1  # d|y1|^(1/3)/dt = sign(x1) f1 t^2 / |y1|^(2/3) where bp = 0

    def finish(t: Any) -> tuple[Any, ...]:
        """(a, w, y1, y2, s1, s2) with the root at t: |y1|^(1/3) there by the tangent at the
        last iterate (second order in the last step: within 2 (dt / t)^2 of it relative, as
        t^2 |r''| / r <= 4 for r = (e +- q t^3)^(1/3), e +- q t^3 >= e / 2)."""
        _, y1_r, y2_r = cube(t)
        t_l, r1_l, dr1_l = last
        r1c = r1_l + dr1_l * (t - t_l)
        s = B.sqrt(z2 * t + nz2 * B.fabs(y2_r))
        q1_r = sign1 * (z1 * t + nz1 * r1c)
        q2_r = sign2 * (z2 * (t * s * ish) + nz2 * s)
        s1_r = -m_a + m_b + m_c * s1_c
        s2_r = -m_a + m_b + m_c * s2_c

        # D: on a breakpoint (hi_b if c is past G's right limit at lo_b), the Sign values there
        # absorb the residual
        up = B.gt(c, lim[1])
        y2_d = select(up, hi_b, lo_b)
        at1 = select(up, hi_is_b1, lo_is_b1)  # y2_d is b1
        at0 = select(up, neg + zb, 1 - neg)  # y2_d is 0
        res = c - phi_at(at1)

        def proj(x: Any) -> Any:
            return B.fmin(B.fmax(x, -1.0), 1.0)

        both = proj(res / (a3 + a4))
        s2_only1 = _pm(B, up * (1 - neg - zb))  # sign(y2_d) where y2_d = b1
        s1_only0 = _pm(B, up * neg)  # sign(y1) where y2_d = 0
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

    return t0, newton, finish


def _make(name: str, title: str, implicit: bool) -> Law:
    opts = {"implicit": implicit, "iterations": ITERATIONS}
    return Law(name=name, title=title, params=_params(name), state=_STATE, outputs=_OUTPUTS,
               options=lambda design: dict(opts), init=_init, step=_step,
               values=_values(name), derive=_derive, derived=_DERIVED,
               float_options=(("iterations", ITERATIONS_F32),) if implicit else ())


TC = _make("tc", "Continuous twisting, backward Euler", True)
TC_EXPLICIT = _make("tc_explicit", "Continuous twisting, forward Euler", False)
