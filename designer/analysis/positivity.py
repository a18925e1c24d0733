"""Positivity of physical and gain parameters, and nonsingularity of the law.

Nonsingularity is checked on the symbolic law itself: every power with a negative exponent in
the sympy expressions of the discrete step (built from the same definition as the C code) must
have a base that is provably positive once the positivity rules hold.  A terminal sliding mode
written with |e|^(alpha - 1) e' would be caught here.
"""

from __future__ import annotations

from functools import cache

import sympy as sp

from designer import law
from designer.analysis.result import CheckResult, Verdict
from designer.backend import SympyOps
from designer.design import Design


def _positive_fields(design: Design) -> list[tuple[str, float]]:
    c, o, v = design.controller, design.observer, design.vehicle
    rows: list[tuple[str, float]] = [
        ("vehicle.mass", v.mass),
        ("vehicle.arm_length", v.arm_length),
        ("vehicle.max_motor_thrust", v.max_motor_thrust),
        ("vehicle.yaw_moment_coefficient", v.yaw_moment_coefficient),
    ]
    rows += [(f"vehicle.inertia[{i}]", x) for i, x in enumerate(v.inertia)]
    rows += [(f"vehicle.torque_max[{i}]", x) for i, x in enumerate(v.torque_max)]
    rows += [("controller.nu", c.nu), ("controller.mu", c.mu), ("controller.un_max", c.un_max)]
    rows += [("controller.alpha1", c.alpha1), ("controller.alpha2", c.alpha2)]
    rows += [(f"observer.rho[{i}]", x) for i, x in enumerate(o.rho)]
    rows += ([(f"observer.L[{i}]", x) for i, x in enumerate(o.L)] if isinstance(o.L, tuple)
             else [("observer.L", o.L)])
    return rows


def check_positivity(design: Design) -> CheckResult:
    """Positivity: inertia, mass, torque limits, `nu`, `mu`, `un_max`, exponents, `rho_i`, `L` >
    0."""
    bad = [(k, x) for k, x in _positive_fields(design) if not x > 0.0]
    rule = "J, mass, arm, thrust, torque_max, nu, mu, un_max, alpha1, alpha2, rho_i, L > 0"
    if bad:
        value = ", ".join(f"{k} = {x:g}" for k, x in bad)
        return CheckResult(
            "Positivity",
            Verdict.FAIL,
            value,
            rule,
            "make " + ", ".join(k for k, _ in bad) + " strictly positive",
        )
    return CheckResult(
        "Positivity", Verdict.PASS, f"{len(_positive_fields(design))} values > 0", rule
    )


def negative_powers(design: Design) -> list[tuple[sp.Expr, sp.Expr]]:
    """(base, exponent) of every negative power in the symbolic step of a design."""
    c = design.controller
    return list(_negative_powers(c.alpha1, c.alpha2, c.reaching_update == "implicit",
                                 tuple(float(x) for x in c.linear_zone)))


@cache
def _negative_powers(alpha1: float, alpha2: float, implicit: bool,
                     zone: tuple[float, ...]) -> tuple[tuple[sp.Expr, sp.Expr], ...]:
    """The scan of :func:`negative_powers` for the only choices of a design the symbolic step
    depends on (every gain is a positive symbol): built once per choice, not per check run
    (a tune search or a test suite asks for the same exponents many times)."""
    B = SympyOps
    pos = dict(positive=True)
    p = {
        "k1": list(sp.symbols("k1_0:3", **pos)),
        "k2": list(sp.symbols("k2_0:3", **pos)),
        "nu": [sp.Symbol("nu", **pos)],
        "mu": [sp.Symbol("mu", **pos)],
        "lam": list(sp.symbols("lam0:9", **pos)),
        "a": list(sp.symbols("a0:3", real=True)),
        "J": list(sp.symbols("J0:3", **pos)),
        "Jinv": list(sp.symbols("Jinv0:3", **pos)),
        "torque_max": list(sp.symbols("tmax0:3", **pos)),
        "un_max": [sp.Symbol("un_max", **pos)],
    }
    real = dict(real=True)
    state = {n: list(sp.symbols(f"{n}_0:3", **real)) for n, _, _ in law.CORE_STATE.blocks}
    sym3 = [
        list(sp.symbols(f"{n}_0:3", **real))
        for n in ("eta", "etadot", "etad", "etaddot", "etadddot")
    ]
    h = sp.Symbol("h", **pos)
    a1 = sp.nsimplify(alpha1)
    a2 = sp.nsimplify(alpha2)
    nxt, out = law.core_step(B, state, *sym3, h, p, (a1, a2), implicit, zone=zone)
    exprs = [e for v in (*nxt.values(), *out.values()) for e in v]
    found = []
    for expr in exprs:
        for node in sp.preorder_traversal(expr):
            if isinstance(node, sp.Pow) and node.exp.is_negative:
                found.append((node.base, node.exp))
    return tuple(found)


def check_nonsingular(design: Design) -> CheckResult:
    """Nonsingularity: every negative power in the symbolic step has a provably positive base."""
    rule = "no negative power of a quantity that can be zero (symbolic scan of the step)"
    name = "Nonsingularity"
    exps = [design.controller.alpha1, design.controller.alpha2]
    if not all(x > 0.0 for x in exps):
        return CheckResult(
            name,
            Verdict.FAIL,
            f"alpha1 = {exps[0]:g}, alpha2 = {exps[1]:g}",
            rule,
            "exponents must be > 0: |e|^alpha with alpha <= 0 is singular at e = 0",
        )
    powers = negative_powers(design)
    unsafe = sorted({str(b) for b, _ in powers if not b.is_positive}, key=str)
    bases = sorted({str(b) for b, _ in powers}, key=lambda t: (len(t), t))
    value = (
        f"bases of negative powers, all > 0: {', '.join(bases)}"
        if not unsafe
        else "can vanish: " + ", ".join(unsafe)
    )
    if unsafe:
        return CheckResult(
            name,
            Verdict.FAIL,
            value,
            rule,
            "rewrite the law so no such base appears in a denominator",
        )
    return CheckResult(name, Verdict.PASS, value, rule)
