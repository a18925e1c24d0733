"""Reaching law (eq. 12): the finite-time bound t_r <= |s0| / nu from V' <= -nu |s| (eq. 18).

With the observer converged, s = u_n + d - d_hat (eq. 14), so u_n only has to absorb the
observer's error.  The check reports the bound for a unit sliding error and how far u_n can
move in one sample; a bound far beyond a flight manoeuvre means the u_n channel is inert and the
robustness rests on the observer alone, which is said as a WARN rather than hidden.
"""

from __future__ import annotations

from designer.analysis.result import CheckResult, Verdict
from designer.design import Design

S0 = 1.0  # rad/s^2, unit sliding error used for the bound
MAX_REACHING = 1.0  # s


def check_reaching(design: Design) -> CheckResult:
    """Reaching time: bound `|s0|/nu`; with Table I's `nu = 0.001` it is 1000 s, reported as a
    WARN (the `u_n` channel is inert)."""
    c = design.controller
    name = "Reaching time"
    rule = f"t_r <= |s0|/nu <= {MAX_REACHING:g} s for |s0| = {S0:g} rad/s^2 (eq. 18)"
    if not (c.nu > 0 and c.mu > 0):
        return CheckResult(
            name,
            Verdict.FAIL,
            f"nu = {c.nu:g}, mu = {c.mu:g}",
            rule,
            "nu and mu must be > 0 (eq. 12)",
        )
    bound = S0 / c.nu
    per_sample = design.dt * (c.nu + c.mu * S0)
    value = (
        f"|s0|/nu = {bound:.4g} s; u_n moves <= {per_sample:.3g} rad/s^2 per sample "
        f"at |u_n| = {S0:g}"
    )
    if bound > MAX_REACHING:
        return CheckResult(
            name,
            Verdict.WARN,
            value + ": the u_n channel is practically inert, the observer "
            "alone rejects disturbances",
            rule,
            f"nu >= {S0 / MAX_REACHING:g} for a "
            f"{MAX_REACHING:g} s bound (keep nu h small against the torque resolution)",
        )
    return CheckResult(name, Verdict.PASS, value, rule)
