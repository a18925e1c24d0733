"""Shared fixtures."""

from __future__ import annotations

import dataclasses
import os
import shutil
import tempfile
from pathlib import Path

import pytest

from designer.design import Design, default_design, design_to_toml

pytest_plugins = ["fixtures_shared"]  # builtin_checks, checks_once (tests/fixtures_shared.py)


@pytest.fixture
def design() -> Design:
    return default_design()


def with_section(d: Design, section: str, **changes: object) -> Design:
    """A copy of a design with some fields of one section replaced."""
    return dataclasses.replace(d, **{section: dataclasses.replace(getattr(d, section), **changes)})


@pytest.fixture
def design_file(tmp_path: Path):
    """Write a design (default or modified by TOML text substitutions) and return its path."""

    def make(*replacements: tuple[str, str], name: str = "design.toml") -> Path:
        text = design_to_toml(default_design())
        for old, new in replacements:
            assert old in text, old
            text = text.replace(old, new, 1)
        p = tmp_path / name
        p.write_text(text)
        return p

    return make


def pytest_configure(config: pytest.Config) -> None:
    """One cache directory per test run, shared by the xdist workers (they inherit the
    environment of the process that starts them): a test never reads the user's
    ``~/.cache/designer`` nor the entries of an earlier run, so a rerun tests the code, not the
    cache.  ``DESIGNER_TEST_CACHE`` names the folder instead (CI points it at the cache its
    smoke step has just warmed, with the same sources); tests about caching make their own.
    """
    if hasattr(config, "workerinput"):  # an xdist worker: the controller has set it
        return
    chosen = os.environ.get("DESIGNER_TEST_CACHE")
    if chosen:
        os.environ["DESIGNER_CACHE"] = chosen
        return
    made = tempfile.mkdtemp(prefix="designer-test-cache-")
    os.environ["DESIGNER_CACHE"] = made
    config.stash[_MADE_CACHE] = made


def pytest_unconfigure(config: pytest.Config) -> None:
    made = config.stash.get(_MADE_CACHE, None)
    if made:
        shutil.rmtree(made, ignore_errors=True)


_MADE_CACHE = pytest.StashKey[str]()


# The longest tests outside an xdist_group (seconds, measured on 2 shared cores), handed to the
# xdist workers first, longest first: with `--dist loadgroup` the groups go out first (the
# largest first) and then the other tests in collection order, so a long test collected late
# (tests/test_progress.py) would start last and keep one worker busy while the other idles.
# A prefix takes every test whose node id starts with it; each names whole tests or a whole
# module, never a test that shares a module-scoped fixture with the rest of its module (the
# fixture would be set up twice).
LONGEST_FIRST = (
    "tests/test_benchmarks.py::test_benchmark_runs_in_quick_mode[bench_sim.py-dask]",
    "tests/test_progress.py::test_simulate_and_report_bars_and_quiet",
    "tests/test_benchmarks.py::test_benchmark_runs_in_quick_mode[load_variant_search.py]",
    "tests/test_bad_inputs_round3.py::test_ctrl_c_of_tune_on_two_workers_is_quiet",
    "tests/test_benchmarks.py::test_benchmark_runs_in_quick_mode[bench_target.py]",
    "tests/test_benchmarks.py::test_benchmark_runs_in_quick_mode[bench_codegen.py]",
    "tests/test_progress.py::test_generate_and_verify_bars",
    "tests/test_benchmarks.py::test_benchmark_runs_in_quick_mode[sweep_tc_gains.py]",
    "tests/test_benchmarks.py::test_benchmark_runs_in_quick_mode[bench_sim.py]",
    "tests/test_progress.py::test_check_bar_on_a_terminal_only",
)


def _rank(nodeid: str) -> int:
    """The position of ``nodeid`` in :data:`LONGEST_FIRST` (after it: not listed)."""
    for i, prefix in enumerate(LONGEST_FIRST):
        if nodeid.startswith(prefix):
            return i
    return len(LONGEST_FIRST)


@pytest.hookimpl(trylast=True)  # after pytest's own reordering (module-scoped parameters)
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The tests of :data:`LONGEST_FIRST` first (a stable sort: the same order in every xdist
    worker, as xdist requires, and the others keep theirs)."""
    items.sort(key=lambda item: _rank(item.nodeid))


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--update-generated", action="store_true",
                     help="rewrite generated/ from the generator before comparing")
