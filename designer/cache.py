"""The cache folder and its entries: keys, folders, json documents read and written.

Storage only; what is cached is decided by its users: the check rows
(:func:`designer.analysis.runner.cached_checks`, in ``checks/``), the rivals' equal-effort
gains (:func:`designer.sim.rival_tuning.tune_rivals`, in ``rivals/``), the simulation's
compiled C cores (:func:`designer.sim.cstep.library`, in ``cstep/``).  The folder is
:func:`cache_dir`: ``$DESIGNER_CACHE``, else ``$XDG_CACHE_HOME/designer``
(``~/.cache/designer``).

An entry's key (:func:`entry_key`) is the sha256 of its user's fields (the design's content,
the tuning setup, ...) and of

* the package version and the entry format,
* the **package's source**: every ``.py`` file of the ``designer`` package and every template
  of ``designer.templates`` (the deployed check flies the generated C through the simulation
  kernel, so nearly the whole package is a dependency of a check row; hashing all of it is
  ~5 ms and never misses a change),
* the versions of Python and of the numerical libraries (numpy, scipy, sympy, casadi, numba).

A change of any of them is a different key, so a stale entry is never read (old entries stay
until the cache folder is removed).  :func:`read_json` gives None for a missing, unreadable or
malformed entry (its user recomputes and rewrites it); :func:`write_json` writes atomically (a
temporary file renamed into place), and a cache folder that cannot be written only costs the
time.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import platform
import sys
import tempfile
from functools import cache
from importlib import metadata
from pathlib import Path

import designer
import designer.templates

LIBRARIES = ("numpy", "scipy", "sympy", "casadi", "numba")
FORMAT = 1  # of the cache entries


def cache_dir() -> Path:
    """``$DESIGNER_CACHE`` or ``$XDG_CACHE_HOME/designer`` (``~/.cache/designer``)."""
    root = os.environ.get("DESIGNER_CACHE")
    if root:
        return Path(root)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "designer"


def folder(name: str) -> Path:
    """The cache folder of one kind of entry (``checks``, ``rivals``, ``cstep``)."""
    return cache_dir() / name


def _package_roots() -> list[Path]:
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


def entry_key(fields: dict) -> str:
    """sha256 (32 hex digits) of ``fields`` with the entry format, the package version, the
    sources' hash and the library versions: what every cache key depends on."""
    blob = json.dumps({"format": FORMAT, "package": designer.__version__,
                       "source": source_hash(), "versions": _versions(), **fields},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def read_json(path: Path) -> dict | None:
    """A cache entry's document, None when it is missing, unreadable or not an object."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def write_json(path: Path, doc: dict) -> None:
    """Write a cache entry atomically (:func:`write_text_atomic`); an unwritable cache only
    costs the time."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, json.dumps(doc, indent=1))
    except OSError:
        pass


_UMASK = os.umask(0o022)  # read once, at import (os.umask can only be read by setting it)
os.umask(_UMASK)


def write_text_atomic(path: Path, text: str) -> None:
    """``path`` replaced at once by ``text``: a temporary file beside it, renamed into place
    (a reader, or a kill, never sees half a file); the temporary file is removed on error,
    which is raised (OSError)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.tmp-")
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # as open() would make it (mkstemp makes 0600)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
