"""The loop's timing parameters against each other and against the generated C core.

* ``stale_timeout`` must cover at least :data:`STALE_PERIODS` loop periods: a shorter timeout
  declares the inputs stale between two ordinary samples (zero torque and a reset every
  sample on the vehicle).
* ``dt_min`` and ``dt_max`` must lie in the range the C core's ``P_init`` accepts
  (the one parameter table, :mod:`designer.parameters`), or the generated code refuses its own
  defaults.
* ``dt_max`` above ``stale_timeout`` is never used (the failsafe resets the controller before
  a sample interval can reach it): a WARN.

That the period ``1/rate_hz`` lies within ``[dt_min, dt_max]`` is a load-time rule
(:func:`designer.design.design_from_dict`).
"""

from __future__ import annotations

from designer.analysis.result import CheckResult, Verdict
from designer.design import Design
from designer.parameters import BY_NAME

NAME = "Loop timing"
STALE_PERIODS = 2.0


def check_loop_timing(design: Design) -> CheckResult:
    """Loop timing: `stale_timeout >= 2/rate_hz`; `dt_min`, `dt_max` within the C core's `P_init`
    ranges; WARN when `dt_max > stale_timeout`."""
    lp = design.loop
    period = 1.0 / lp.rate_hz
    lo_min, hi_min = BY_NAME["dt_min"].lo, BY_NAME["dt_min"].hi
    lo_max, hi_max = BY_NAME["dt_max"].lo, BY_NAME["dt_max"].hi
    rule = (f"stale_timeout >= {STALE_PERIODS:g}/rate_hz; dt_min in [{lo_min:g}, {hi_min:g}] s "
            f"and dt_max in [{lo_max:g}, {hi_max:g}] s (the C core's P_init); "
            "dt_max <= stale_timeout (WARN)")
    value = (f"period {period:.4g} s, stale_timeout {lp.stale_timeout:g} s "
             f"({lp.stale_timeout / period:.3g} periods), dt in [{lp.dt_min:g}, {lp.dt_max:g}] s")
    fails, fixes = [], []
    if lp.stale_timeout < STALE_PERIODS * period:
        fails.append(f"loop.stale_timeout = {lp.stale_timeout:g} s < {STALE_PERIODS:g} "
                     f"periods ({STALE_PERIODS * period:.4g} s)")
        fixes.append(f"raise loop.stale_timeout to >= {STALE_PERIODS * period:.4g} s (the "
                     "built-in design uses 0.1 s)")
    if not lo_min <= lp.dt_min <= hi_min:
        fails.append(f"loop.dt_min = {lp.dt_min:g} s outside [{lo_min:g}, {hi_min:g}]")
        fixes.append(f"set loop.dt_min within [{lo_min:g}, {hi_min:g}] s")
    if not lo_max <= lp.dt_max <= hi_max:
        fails.append(f"loop.dt_max = {lp.dt_max:g} s outside [{lo_max:g}, {hi_max:g}]")
        fixes.append(f"set loop.dt_max within [{lo_max:g}, {hi_max:g}] s")
    if fails:
        return CheckResult(NAME, Verdict.FAIL, "; ".join(fails) + f" ({value})", rule,
                           "; ".join(fixes))
    if lp.dt_max > lp.stale_timeout:
        return CheckResult(NAME, Verdict.WARN, value + ": dt_max > stale_timeout is never used",
                           rule, "lower loop.dt_max to <= loop.stale_timeout")
    return CheckResult(NAME, Verdict.PASS, value, rule)
