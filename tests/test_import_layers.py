"""designer's import graph: the contracts of ``.importlinter`` hold (the layers of
docs/architecture.md, checked by import-linter), and every module of the package imports on its
own, first, in an interpreter that has loaded no other module of designer (an import-time cycle
shows only in the order that reaches it first).  Both checks are run once more on a copy of the
package with a planted violation, which they must report.

The per-module imports run in processes forked from one fresh interpreter that has loaded the
third-party libraries (numpy, sympy, casadi, numba, ...) but no module of designer: what a
module's import does inside designer is then what it does in a new interpreter, at about 8 s
for the whole package instead of about 50 s for one interpreter per module.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "designer"
CONFIG = ROOT / ".importlinter"

# Run as a script in a fresh interpreter: argv[1] the folder holding the designer package,
# argv[2:] the modules to import (none: every module found under it).  Prints one line per
# module that fails to import, with the error, and exits 1 if any does.
IMPORT_EACH = textwrap.dedent('''
    import importlib, os, sys, traceback
    from pathlib import Path

    import casadi, jinja2, llvmlite.ir, markdown, mpmath, numba, numba.extending  # noqa
    import numpy, sympy, tqdm  # noqa: the libraries, not designer

    root = Path(sys.argv[1]) / "designer"
    mods = sys.argv[2:]
    if not mods:
        for p in sorted(root.rglob("*.py")):
            parts = list(p.relative_to(root.parent).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            mods.append(".".join(parts))
    assert not [m for m in sys.modules if m.split(".")[0] == "designer"], "designer preloaded"
    print(f"{len(mods)} modules", flush=True)
    failed, running = [], {}

    def reap():
        pid, status = os.wait()
        name = running.pop(pid)
        if os.waitstatus_to_exitcode(status) != 0:
            failed.append(name)

    for name in mods:
        while len(running) >= 2:
            reap()
        pid = os.fork()
        if pid == 0:
            try:
                mod = importlib.import_module(name)
                if not str(mod.__file__).startswith(str(root)):
                    raise ImportError(f"{name} loaded from {mod.__file__}, not {root}")
            except BaseException as exc:
                # one write(2) of the whole line: two children's lines to one pipe do not
                # interleave (print may write the text and its newline apart)
                os.write(1, f"FAILED {name}: {type(exc).__name__}: {exc}\\n".encode())
                traceback.print_exc()
                os._exit(1)
            os._exit(0)
        running[pid] = name
    while running:
        reap()
    sys.exit(1 if failed else 0)
''')


def _lint(config: Path, cwd: Path, env: dict[str, str] | None = None
          ) -> subprocess.CompletedProcess:
    exe = shutil.which("lint-imports")
    assert exe, "import-linter is a test dependency: pip install -e '.[test]'"
    return subprocess.run([exe, "--no-cache", "--no-logo", str(config)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def _import_each(where: Path, *modules: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(where)}
    return subprocess.run([sys.executable, "-c", IMPORT_EACH, str(where), *modules],
                          cwd=where, env=env, capture_output=True, text=True, timeout=300)


def _copy_with(tmp: Path, path: str, old: str, new: str) -> Path:
    """A copy of the package's sources in ``tmp`` with ``old`` replaced by ``new`` (once) in
    the file ``path`` of it; the folder to put first on sys.path."""
    shutil.copytree(PACKAGE, tmp / "designer",
                    ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.nbi", "*.nbc"))
    shutil.copytree(ROOT / "templates", tmp / "designer" / "templates")
    f = tmp / path
    text = f.read_text(encoding="utf-8")
    assert text.count(old) == 1, f"{path}: {old!r} is not there once"
    f.write_text(text.replace(old, new), encoding="utf-8")
    return tmp


def test_the_layer_contracts_hold() -> None:
    r = _lint(CONFIG, ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "broken" in r.stdout and " 0 broken" in r.stdout, r.stdout


def test_every_module_imports_first_on_its_own() -> None:
    r = _import_each(ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    n = int(r.stdout.split()[0])
    assert n >= 50, r.stdout  # every module of the package was tried (59 when written)


# ----------------------------------------------------------------------------- they can fail

# design.py, the bottom layer, made to import geometry (which imports design): an arrow up and,
# at import time, a cycle whichever of the two is imported first.
PLANTED = ("designer/design.py", "from typing import Any\n",
           "from typing import Any\n\nfrom designer.geometry import torque_authority  # noqa\n")


@pytest.fixture(scope="module")
def planted(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _copy_with(tmp_path_factory.mktemp("planted"), *PLANTED)


def test_the_contracts_report_an_upward_import(planted: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(planted)}
    r = _lint(CONFIG, planted, env)
    assert r.returncode != 0, r.stdout
    assert "designer.design is not allowed to import designer.geometry" in r.stdout, r.stdout


def test_the_import_check_reports_an_import_time_cycle(planted: Path) -> None:
    r = _import_each(planted, "designer.design", "designer.geometry", "designer.attitude")
    assert r.returncode == 1, r.stdout + r.stderr
    failed = {line.split()[1].rstrip(":") for line in r.stdout.splitlines()
              if line.startswith("FAILED")}
    assert failed == {"designer.design", "designer.geometry"}, r.stdout + r.stderr
