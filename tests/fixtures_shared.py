"""Fixtures several test files share, loaded as a plugin (``pytest_plugins`` in conftest.py).

The built-in design's check rows cost a full check run (the discrete closed loop, the symbolic
scan of the step, the observer, the deployed C: ~5 s the first time in a process, ~1.4 s
after); many tests only read them, or run a command whose first step is that same check run.
:func:`builtin_checks` computes them once per test process (each xdist worker), with the real
:func:`designer.analysis.run_checks`; :func:`checks_once` lets a command run in-process take
them from there.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

import designer.analysis
from designer.analysis.result import CheckResult
from designer.codegen import generate_files
from designer.codegen.output import write_tree
from designer.design import Design, default_design


@pytest.fixture(scope="session")
def builtin_checks() -> tuple[CheckResult, ...]:
    """``run_checks(default_design())``, computed once per test process."""
    return tuple(designer.analysis.run_checks(default_design()))


def reusing(rows: tuple[CheckResult, ...]) -> Callable[..., list[CheckResult]]:
    """A stand-in for :func:`designer.analysis.run_checks` that answers the built-in design
    with ``rows``, and any other design with the rows of the real checks run on it the first
    time it is asked about; designs are told apart by content (``Design.to_dict()``, the
    identity the check cache uses).  With a progress callback the real checks run."""
    real = designer.analysis.run_checks
    known = {_key(default_design()): rows}

    def run_checks(design: Design, *args: object, **kwargs: object) -> list[CheckResult]:
        if args or kwargs:
            return real(design, *args, **kwargs)
        key = _key(design)
        if key not in known:
            known[key] = tuple(real(design))
        return list(known[key])

    return run_checks


def _key(design: Design) -> str:
    return repr(design.to_dict())


@contextmanager
def builtin_checks_reused(rows: tuple[CheckResult, ...]) -> Iterator[None]:
    """Within the block, :func:`reusing` ``rows`` is ``designer.analysis.run_checks`` (what
    every command calls, through :mod:`designer.analysis.runner`); for fixtures wider than a
    test, where ``monkeypatch`` is not available."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(designer.analysis, "run_checks", reusing(rows))
        yield


@pytest.fixture
def checks_once(monkeypatch: pytest.MonkeyPatch,
                builtin_checks: tuple[CheckResult, ...]) -> tuple[CheckResult, ...]:
    """For a test of what a command does with the check rows (its output, its files), not of
    the checks themselves: the built-in design's rows come from :func:`builtin_checks`
    instead of a new check run, every other design is checked for real once in the test
    (:func:`reusing`).  Returns the built-in design's rows."""
    monkeypatch.setattr(designer.analysis, "run_checks", reusing(builtin_checks))
    return builtin_checks


@pytest.fixture(scope="session")
def generated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The built-in design's output written once per test process (tests read it or copy it
    before changing anything)."""
    out = tmp_path_factory.mktemp("gen") / "out"
    write_tree(generate_files(default_design()), out)
    return out
