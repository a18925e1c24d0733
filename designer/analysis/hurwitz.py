"""Routh-Hurwitz conditions for p^n + b_n p^(n-1) + ... + b_2 p + b_1 (Lemma 1).

The conditions are derived symbolically (sympy: leading principal minors of the Hurwitz
matrix) for any n, then evaluated per axis for the manifold's polynomial p^2 + k2 p + k1.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import sympy as sp

from designer.analysis.result import CheckResult, Verdict
from designer.design import AXES, Design


@lru_cache(maxsize=16)
def hurwitz_conditions(n: int) -> tuple[tuple[sp.Symbol, ...], tuple[sp.Expr, ...]]:
    """Symbols (b_1..b_n) and the minors Delta_1..Delta_n that must all be > 0."""
    if n < 1:
        raise ValueError(f"polynomial order n = {n}: must be >= 1")
    b = sp.symbols(f"b1:{n + 1}", real=True)
    # monic coefficients a_0 = 1, a_1 = b_n, ..., a_n = b_1
    a = [sp.Integer(1)] + [b[n - k] for k in range(1, n + 1)]

    def coef(k: int) -> sp.Expr:
        return a[k] if 0 <= k <= n else sp.Integer(0)

    H = sp.Matrix(n, n, lambda i, j: coef(2 * (j + 1) - (i + 1)))
    minors = tuple(sp.expand(H[:k, :k].det()) for k in range(1, n + 1))
    return b, minors


def is_hurwitz(coeffs_b: list[float]) -> tuple[bool, list[float]]:
    """(Hurwitz?, minors) for b = [b_1, ..., b_n]."""
    values = [float(v) for v in _minors_function(len(coeffs_b))(*coeffs_b)]
    return all(v > 0.0 for v in values), values


@lru_cache(maxsize=16)
def _minors_function(n: int):  # noqa: ANN202 - a lambdified sympy function
    """The minors of :func:`hurwitz_conditions` as one numeric function of b_1..b_n (built
    once per n: expanding the determinants is what costs, ~1 s at n = 6)."""
    b, minors = hurwitz_conditions(n)
    return sp.lambdify(b, minors, "math")


def check_hurwitz(design: Design) -> CheckResult:
    """Hurwitz (manifold): `p^2 + k2 p + k1` Hurwitz per axis; Routh-Hurwitz minors derived with
    sympy for any order."""
    c = design.controller
    rule = "p^2 + k2 p + k1 Hurwitz: Delta1 = k2 > 0, Delta2 = k1 k2 > 0"
    parts, failed = [], []
    for i, axis in enumerate(AXES):
        ok, minors = is_hurwitz([c.k1[i], c.k2[i]])
        roots = np.roots([1.0, c.k2[i], c.k1[i]])
        rs = ", ".join(
            f"{r.real:.3g}{r.imag:+.3g}j" if abs(r.imag) > 1e-12 else f"{r.real:.3g}" for r in roots
        )
        parts.append(
            f"{axis}: k1={c.k1[i]:g} k2={c.k2[i]:g} D=({minors[0]:g}, {minors[1]:g}) roots {rs}"
        )
        if not ok:
            failed.append(axis)
    value = "; ".join(parts)
    if failed:
        return CheckResult(
            "Hurwitz (manifold)",
            Verdict.FAIL,
            value,
            rule,
            f"make k1 > 0 and k2 > 0 on {', '.join(failed)} (e.g. the paper's k1 = 30, k2 = 16.5)",
        )
    return CheckResult("Hurwitz (manifold)", Verdict.PASS, value, rule)
