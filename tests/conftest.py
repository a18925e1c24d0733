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


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--update-generated", action="store_true",
                     help="rewrite generated/ from the generator before comparing")
