"""Lemma 1 (Bhat and Bernstein, via the paper's [16]): homogeneous exponents of a chain.

For x_i' = x_{i+1}, x_n' = -sum b_i sig^{alpha_i}(x_i), finite-time stability needs
alpha_n = alpha in (0, 1), alpha_{n+1} = 1 and alpha_{i-1} = alpha_i alpha_{i+1} /
(2 alpha_{i+1} - alpha_i).  In the sliding manifold (eq. 8), n = 2: alpha1 multiplies the
attitude error e (with k1) and alpha2 its rate rho (with k2), so alpha1 = alpha2 / (2 - alpha2).
"""

from __future__ import annotations

from fractions import Fraction

from designer.analysis.result import CheckResult, Verdict
from designer.design import Design

# Design files carry rounded decimals (Table I prints 0.5385 for 7/13 = 0.538462):
# accept a difference up to half a unit of the third decimal.
TOLERANCE = 5e-4


def exponent_chain(alpha: float | Fraction, n: int) -> list[float | Fraction]:
    """[alpha_1, ..., alpha_n] of Lemma 1 for alpha_n = alpha (exact if alpha is a Fraction)."""
    if n < 1:
        raise ValueError(f"chain order n = {n}: must be >= 1")
    one = Fraction(1) if isinstance(alpha, Fraction) else 1.0
    chain = [one, alpha]  # alpha_{n+1}, alpha_n
    for _ in range(n - 1):
        a_next, a_i = chain[-2], chain[-1]
        chain.append(a_i * a_next / (2 * a_next - a_i))
    return list(reversed(chain[1:]))


def check_lemma1(design: Design) -> CheckResult:
    """Lemma 1 exponents: `0 < alpha2 < 1`, `alpha1 = alpha2/(2 - alpha2)` within 5e-4 (Table I's
    0.5385 for 7/13); the general recursion for any chain order is
    `designer.analysis.lemma1.exponent_chain`."""
    a1, a2 = design.controller.alpha1, design.controller.alpha2
    rule = "0 < alpha2 < 1 and alpha1 = alpha2/(2 - alpha2) (Lemma 1, n = 2)"
    name = "Lemma 1 exponents"
    if not 0.0 < a2 < 1.0:
        return CheckResult(
            name,
            Verdict.FAIL,
            f"alpha2 = {a2:g}",
            rule,
            "choose alpha2 in (0, 1), e.g. 0.7 (then alpha1 = 7/13 ~ 0.538462)",
        )
    exact = exponent_chain(Fraction(a2).limit_denominator(10_000), 2)[0]
    want = a2 / (2.0 - a2)
    value = f"alpha1 = {a1:g}, alpha2/(2 - alpha2) = {want:.6f} (|diff| {abs(a1 - want):.1e})"
    fix_text = f"for alpha2 = {a2:g}, alpha1 must be {exact} ~ {want:.6f}"
    if abs(a1 - want) > TOLERANCE:
        return CheckResult(name, Verdict.FAIL, value, rule + f", |diff| <= {TOLERANCE:g}", fix_text)
    return CheckResult(name, Verdict.PASS, value, rule + f", |diff| <= {TOLERANCE:g}")
