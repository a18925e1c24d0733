"""Stability conditions of the paper, checked on a design (one module per condition)."""

from __future__ import annotations

from collections.abc import Callable

from designer.analysis.actuators import check_actuators
from designer.analysis.deployed import check_deployed
from designer.analysis.discrete import check_discrete
from designer.analysis.hurwitz import check_hurwitz
from designer.analysis.lemma1 import check_lemma1
from designer.analysis.limit_cycle import check_limit_cycle
from designer.analysis.linear_zone import check_small_signal
from designer.analysis.loop_timing import check_loop_timing
from designer.analysis.observer import check_observer
from designer.analysis.positivity import check_nonsingular, check_positivity
from designer.analysis.px4_names import check_px4_names
from designer.analysis.reaching import check_reaching
from designer.analysis.result import CheckResult, Verdict
from designer.design import Design
from designer.sim.plants import PlantConfig

CHECKS: tuple[Callable[[Design], CheckResult], ...] = (
    check_lemma1,
    check_hurwitz,
    check_positivity,
    check_nonsingular,
    check_actuators,
    check_observer,
    check_reaching,
    check_discrete,
    check_small_signal,
    check_deployed,
    check_limit_cycle,
    check_loop_timing,
    check_px4_names,
)

__all__ = ["CHECKS", "CheckResult", "Verdict", "run_checks", "has_failure"]


# closed-loop checks run only on designs that pass the conditions they rely on
_NEEDS = {
    check_discrete: ("Discrete closed loop", ("Positivity", "Hurwitz (manifold)",
                                              "Lemma 1 exponents")),
    check_deployed: ("Deployed closed loop", ("Positivity", "Hurwitz (manifold)",
                                              "Lemma 1 exponents", "Actuators")),
    check_limit_cycle: ("Limit cycle", ("Positivity", "Hurwitz (manifold)",
                                        "Lemma 1 exponents")),
}


# the rows that depend on the plant flown: given ``plant`` (designer check --plant), they
# judge the design on that plant's motor lag, filters and delay (and noise, where they model it)
PLANT_ROWS = (check_deployed, check_limit_cycle)


def run_checks(design: Design,
               on_check: Callable[[Callable[[Design], CheckResult]], None] | None = None,
               plant: PlantConfig | None = None) -> list[CheckResult]:
    """Every check, in order.  A closed-loop check is skipped (FAIL, said so) when a condition
    it relies on fails, since the simulation would be meaningless.  ``on_check(check)`` is
    called before each check (a progress bar); ``plant``: the plant the rows of
    :data:`PLANT_ROWS` judge the design on (None: the design's own motors, noise-free)."""
    results = []
    for check in CHECKS:
        if on_check is not None:
            on_check(check)
        if check in _NEEDS:
            name, needs = _NEEDS[check]
            failed = [r.check for r in results if r.verdict is Verdict.FAIL and r.check in needs]
            if failed:
                results.append(CheckResult(
                    name, Verdict.FAIL, f"not run: {', '.join(failed)} fails",
                    f"runs only on designs that pass {', '.join(needs)}",
                    "fix the failures above first"))
                continue
        results.append(check(design, plant) if plant is not None and check in PLANT_ROWS
                       else check(design))
    return results


def has_failure(results: list[CheckResult]) -> bool:
    return any(r.verdict is Verdict.FAIL for r in results)
