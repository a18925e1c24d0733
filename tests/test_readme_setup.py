"""README's set-up: a virtual environment first, then the two commands that CI runs."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def setup_blocks() -> list[list[str]]:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Set-up", 1)[1].split("\n## ", 1)[0]
    return [b.strip().splitlines() for b in re.findall(r"```sh\n(.*?)```", section, re.S)]


def test_setup_makes_a_venv_then_runs_what_ci_runs() -> None:
    venv, commands = setup_blocks()
    assert venv == ["python3 -m venv .venv && . .venv/bin/activate"]
    assert len(commands) == 2
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    install, checks = commands[0].split(" && ", 1)
    assert install == "pip install -e '.[test]'"
    assert f"python3 -m {install}" in ci.replace("-q ", "")  # CI: python3 -m pip ... -q
    assert checks + "\n" in ci and commands[1] + "\n" in ci
