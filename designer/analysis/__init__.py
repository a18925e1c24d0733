"""Stability conditions of the paper, checked on a design (one module per condition)."""

from __future__ import annotations

from collections.abc import Callable

from designer.analysis.actuators import check_actuators
from designer.analysis.discrete import check_discrete
from designer.analysis.hurwitz import check_hurwitz
from designer.analysis.lemma1 import check_lemma1
from designer.analysis.loop_timing import check_loop_timing
from designer.analysis.observer import check_observer
from designer.analysis.positivity import check_nonsingular, check_positivity
from designer.analysis.px4_names import check_px4_names
from designer.analysis.reaching import check_reaching
from designer.analysis.result import CheckResult, Verdict
from designer.design import Design

CHECKS: tuple[Callable[[Design], CheckResult], ...] = (
    check_lemma1,
    check_hurwitz,
    check_positivity,
    check_nonsingular,
    check_actuators,
    check_observer,
    check_reaching,
    check_discrete,
    check_loop_timing,
    check_px4_names,
)

__all__ = ["CHECKS", "CheckResult", "Verdict", "run_checks", "has_failure"]


def run_checks(design: Design) -> list[CheckResult]:
    """Every check, in order.  The closed-loop check is skipped (FAIL, said so) when a
    positivity rule fails, since the simulation would be meaningless."""
    results = []
    for check in CHECKS:
        if check is check_discrete and any(
            r.verdict is Verdict.FAIL
            and r.check in ("Positivity", "Hurwitz (manifold)", "Lemma 1 exponents")
            for r in results
        ):
            results.append(
                CheckResult(
                    "Discrete closed loop",
                    Verdict.FAIL,
                    "not run: an earlier condition fails",
                    "runs only on designs that pass Lemma 1, Hurwitz and positivity",
                    "fix the failures above first",
                )
            )
            continue
        results.append(check(design))
    return results


def has_failure(results: list[CheckResult]) -> bool:
    return any(r.verdict is Verdict.FAIL for r in results)
