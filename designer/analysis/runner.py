"""The checks as the commands run them: with a progress bar, and through the check cache.

``designer generate`` runs every check before it writes anything, and the closed-loop checks
(the discrete law on the Euler model, the deployed C in the kernel, the observer) take about
two seconds.  :func:`cached_checks` keeps the rows of :func:`designer.analysis.run_checks` in
``<cache dir>/checks/<key>.json`` (:mod:`designer.cache`), where the key is
:func:`designer.cache.entry_key` of the design's content (``Design.to_dict()``, the fields its
digest hashes: its file's formatting and comments do not matter) and of the generator version
(:data:`designer.codegen.render.GENERATOR_VERSION`); the package's source and the library
versions are in every key.  A missing, unreadable or malformed entry is recomputed and
rewritten; ``use_cache=False`` (``--no-cache``) bypasses it.

:func:`designer.analysis.run_checks` is looked up when called, so a stand-in set on
``designer.analysis`` (the tests') is what runs.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from designer import analysis, cache
from designer.analysis.result import CheckResult, Verdict
from designer.codegen import render
from designer.design import Design
from designer.progress import Steps
from designer.sim.plants import PlantConfig


def check_label(check: Callable) -> str:
    """``check_deployed`` -> ``deployed``."""
    return check.__name__.removeprefix("check_").replace("_", " ")


def run_checks(design: Design, enabled: bool,
               plant: PlantConfig | None = None) -> list[CheckResult]:
    """:func:`designer.analysis.run_checks` with a bar over the checks when ``enabled``
    (``plant``: the plant of its plant-dependent rows)."""
    extra = {} if plant is None else {"plant": plant}  # (a stand-in may not take plant)
    if not enabled:
        return analysis.run_checks(design, **extra)
    with Steps(len(analysis.CHECKS), "checks", enabled) as bar:
        return analysis.run_checks(design, on_check=lambda check: bar.start(check_label(check)),
                                   **extra)


def check_key(design: Design, plant: PlantConfig | None = None) -> str:
    """The cache key of ``design``'s check results (see the module docstring), on ``plant``."""
    doc: dict = {"design": design.to_dict(), "generator": render.GENERATOR_VERSION}
    if plant is not None:
        doc["plant"] = repr(plant)
    return cache.entry_key(doc)


def checks_dir() -> Path:
    return cache.folder("checks")


def _read(path: Path) -> list[CheckResult] | None:
    doc = cache.read_json(path)
    try:
        return [CheckResult(r["check"], Verdict(r["verdict"]), r["value"], r["rule"], r["fix"])
                for r in doc["checks"]]
    except (ValueError, KeyError, TypeError):
        return None


def _write(path: Path, design: Design, rows: list[CheckResult]) -> None:
    cache.write_json(path, {"design_digest": design.digest(),
                            "checks": [r.to_dict() for r in rows]})


def cached_checks(design: Design, use_cache: bool = True, progress: bool = False,
                  refresh: bool = False, plant: PlantConfig | None = None,
                  ) -> tuple[list[CheckResult], bool]:
    """(the rows of ``run_checks(design)``, whether they came from the cache); ``progress``:
    a bar on stderr while the checks run (see :mod:`designer.progress`); ``refresh``: run
    them whatever the cache holds and keep the rows (``designer check``, which always runs
    them, so that a ``generate`` after it reads them); ``plant``: the plant of the
    plant-dependent rows (``--plant``; None: the design's own motors), part of the key."""
    if not use_cache:
        return run_checks(design, progress, plant), False
    path = checks_dir() / f"{check_key(design, plant)}.json"
    rows = None if refresh else _read(path)  # None when missing or malformed
    if rows is not None:
        return rows, True
    rows = run_checks(design, progress, plant)
    _write(path, design, rows)
    return rows, False
