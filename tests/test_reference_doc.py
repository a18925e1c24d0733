"""docs/reference.md is generated from the code (designer/docgen.py) and must match it.

After an intentional change to the design schema, a check's docstring or the argument parser,
refresh it with `python -m designer.docgen --update` (or
`DESIGNER_UPDATE_DOCS=1 python -m pytest tests/test_reference_doc.py`).
"""

from __future__ import annotations

import argparse
import difflib
import inspect
import json
import os
import re
from collections import defaultdict

import pytest

from designer import analysis, docgen
from designer.cli_parser import build_parser
from designer.design import DesignError, default_design, design_from_dict


@pytest.fixture
def update_docs() -> bool:
    """``DESIGNER_UPDATE_DOCS=1``: rewrite docs/reference.md before comparing."""
    return os.environ.get("DESIGNER_UPDATE_DOCS") == "1"


def test_reference_matches_the_code(update_docs: bool) -> None:
    text = docgen.reference()
    if update_docs:
        docgen.REFERENCE.write_text(text, encoding="utf-8")
    on_disk = docgen.REFERENCE.read_text(encoding="utf-8") if docgen.REFERENCE.is_file() else ""
    diff = "".join(list(difflib.unified_diff(on_disk.splitlines(True), text.splitlines(True),
                                             "docs/reference.md", "generated"))[:40])
    assert on_disk == text, (f"docs/reference.md is out of date: run `{docgen.UPDATE_COMMAND}`"
                             f"\n{diff}")


def test_each_check_docstring_names_its_row() -> None:
    """The row name docgen reads from a check's docstring is the one the check reports (the
    string literal in its module), in the order ``designer check`` prints them."""
    rows = docgen.check_rows()
    assert len(rows) == len(analysis.CHECKS)
    for check, (name, rule, _) in zip(analysis.CHECKS, rows, strict=True):
        source = inspect.getsource(inspect.getmodule(check))
        assert f'"{name}"' in source, (check.__name__, name)
        assert len(rule) > 20, (check.__name__, rule)


def _design_dict(section: str, **changes: object) -> dict:
    d = json.loads(json.dumps(default_design().to_dict()))  # TOML's lists, not tuples
    d[section].update(changes)
    return d


@pytest.mark.parametrize(("section", "changes", "key"), [
    ("loop", {"rate_hz": 5.0, "dt_max": 0.5}, "loop.rate_hz"),         # below MIN_RATE_HZ
    ("loop", {"rate_hz": 200_000.0, "dt_min": 1e-6}, "loop.rate_hz"),  # above MAX_RATE_HZ
    ("loop", {"rate_hz": 20.0}, "loop.rate_hz"),                       # 1/20 s > dt_max
    ("loop", {"dt_min": 0.03, "dt_max": 0.02}, "loop.dt_min"),          # dt_min > dt_max
    ("controller", {"torque_cutoff": [0.0, 0.0, 201.0]}, "controller.torque_cutoff"),
    ("controller", {"rate_d_cutoff": 201.0, "rate_d": [0.1, 0.0, 0.0]},
     "controller.rate_d_cutoff"),
])
def test_the_documented_cross_key_rules_are_the_loaders(section: str, changes: dict,
                                                        key: str) -> None:
    """Every rule between keys that docgen states (CROSS_RULES) refuses a design breaking it."""
    assert tuple(key.split(".")) in docgen.CROSS_RULES
    with pytest.raises(DesignError, match=re.escape(key)):
        design_from_dict(_design_dict(section, **changes))


def test_every_option_with_a_default_says_it() -> None:
    """The reference prints the help strings, not argparse's defaults (which may depend on the
    machine, e.g. ``tune --workers``): so every default must be stated in its help."""
    parser = build_parser(defaultdict(lambda: lambda args: 0))
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    missing = [f"{name} {a.dest}" for name, p in sub.choices.items() for a in p._actions
               if a.default not in (None, False, (), argparse.SUPPRESS)
               and "default" not in (a.help or "")]
    assert not missing, missing


def test_units_come_from_the_init_comments() -> None:
    assert docgen.split_comment("[Jxx, Jyy, Jzz] kg m^2, principal moments") == (
        "Jxx, Jyy, Jzz", "kg m^2", "principal moments")
    assert docgen.split_comment("rad/s^3, reaching gain (> 0)") == ("", "rad/s^3",
                                                                    "reaching gain (> 0)")
    assert docgen.split_comment("exponent on e', 0 < alpha2 < 1") == (
        "", "", "exponent on e', 0 < alpha2 < 1")
    assert docgen.split_comment("[roll, pitch, yaw] 1/s^2-like gain") == (
        "roll, pitch, yaw", "", "1/s^2-like gain")
