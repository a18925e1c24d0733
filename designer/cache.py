"""Cache of the check results, keyed by what they depend on.

``designer generate`` runs every check before it writes anything, and the closed-loop checks
(the discrete law on the Euler model, the deployed C in the kernel, the observer) take about
two seconds.  :func:`cached_checks` keeps the rows of :func:`designer.analysis.run_checks` in
``<cache dir>/checks/<key>.json`` (the cache dir of :func:`designer.sim.cstep.cache_dir`:
``$DESIGNER_CACHE``, else ``~/.cache/designer``), where the key is the sha256 of

* the design's content (``Design.to_dict()``, the fields its digest hashes: its file's
  formatting and comments do not matter),
* the generator version (:data:`designer.codegen.render.GENERATOR_VERSION`) and the package
  version,
* the **checks' source**: every ``.py`` file of the ``designer`` package and every template of
  ``designer.templates`` (the deployed check flies the generated C through the simulation
  kernel, so nearly the whole package is a dependency; hashing all of it is ~5 ms and never
  misses a change),
* the versions of Python and of the numerical libraries the checks call (numpy, scipy, sympy,
  casadi, numba).

A change of any of them is a different key, so a stale entry is never read (old entries stay
until the cache folder is removed).  A missing, unreadable or malformed entry is recomputed
and rewritten (atomically: a temporary file renamed into place), and a cache folder that
cannot be written only costs the time.  ``use_cache=False`` (``--no-cache``) bypasses it.

The equal-effort rule's rival gains (:func:`designer.sim.controllers.tune_rivals`, tens of
seconds of simulated flights per design and tuning setup) are kept the same way in
``<cache dir>/rivals/``, keyed by :func:`rival_key` (the design, the tuning setup, the
sources and the versions).
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import sys
import tempfile
from functools import cache
from importlib import metadata
from pathlib import Path

from designer.design import Design

LIBRARIES = ("numpy", "scipy", "sympy", "casadi", "numba")
FORMAT = 1  # of the cache entries


def _package_roots() -> list[Path]:
    import designer
    import designer.templates

    return [Path(designer.__file__).parent, Path(designer.templates.__file__).parent]


@cache
def source_hash() -> str:
    """sha256 of every source file of the package and of its templates (path and content)."""
    h = hashlib.sha256()
    for root in _package_roots():
        files = sorted(p for p in root.rglob("*") if p.is_file() and "__pycache__" not in p.parts
                       and p.suffix not in (".pyc", ".so"))
        for p in files:
            h.update(str(p.relative_to(root)).encode() + b"\0")
            h.update(p.read_bytes() + b"\0")
    return h.hexdigest()


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version(), "implementation": sys.implementation.name}
    for lib in LIBRARIES:
        try:
            out[lib] = metadata.version(lib)
        except metadata.PackageNotFoundError:
            out[lib] = "absent"
    return out


def _key(fields: dict) -> str:
    """sha256 (32 hex digits) of ``fields`` with the entry format, the package version, the
    sources' hash and the library versions: what every cache key depends on."""
    from designer import __version__

    blob = json.dumps({"format": FORMAT, "package": __version__, "source": source_hash(),
                       "versions": _versions(), **fields}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def _folder(name: str) -> Path:
    from designer.sim.cstep import cache_dir

    return cache_dir() / name


def check_key(design: Design) -> str:
    """The cache key of ``design``'s check results (see the module docstring)."""
    from designer.codegen.render import GENERATOR_VERSION

    return _key({"design": design.to_dict(), "generator": GENERATOR_VERSION})


def checks_dir() -> Path:
    return _folder("checks")


def _read(path: Path) -> list | None:
    from designer.analysis.result import CheckResult, Verdict

    doc = read_json(path)
    try:
        return [CheckResult(r["check"], Verdict(r["verdict"]), r["value"], r["rule"], r["fix"])
                for r in doc["checks"]]
    except (ValueError, KeyError, TypeError):
        return None


def _write(path: Path, design: Design, rows: list) -> None:
    write_json(path, {"design_digest": design.digest(), "checks": [r.to_dict() for r in rows]})


def cached_checks(design: Design, use_cache: bool = True, progress: bool = False,
                  ) -> tuple[list, bool]:
    """(the rows of ``run_checks(design)``, whether they came from the cache); ``progress``:
    a bar on stderr while the checks run (see :mod:`designer.progress`)."""
    from designer.progress import run_checks

    if not use_cache:
        return run_checks(design, progress), False
    path = checks_dir() / f"{check_key(design)}.json"
    rows = _read(path)  # None when missing or malformed
    if rows is not None:
        return rows, True
    rows = run_checks(design, progress)
    _write(path, design, rows)
    return rows, False


# ----------------------------------------------------------------------------- rival tunings


def rival_key(design: Design, setup_key: str) -> str:
    """The cache key of the equal-effort rule's result for ``design`` on a tuning setup
    (``setup_key``: its label, seed, plant and scenario), with the package's sources and the
    library versions as for the checks."""
    return _key({"kind": "rivals", "design": design.to_dict(), "setup": setup_key})


def rivals_dir() -> Path:
    return _folder("rivals")


def read_json(path: Path) -> dict | None:
    """A cache entry's document, None when it is missing, unreadable or not an object."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def write_json(path: Path, doc: dict) -> None:
    """Write a cache entry atomically (a temporary file renamed into place); an unwritable
    cache only costs the time."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".json")
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(doc, fh, indent=1)
        os.replace(tmp, path)
    except OSError:
        pass
