"""Safe, atomic writing of a generated tree, with a manifest naming what the generator owns.

``write_tree(files, out_dir)`` builds the complete new tree in a temporary directory next to
``out_dir`` (``.<name>.tmp-*``) and renames it into place, so readers never see a half-written
file or a mix of old and new files.  Replacing an existing tree takes two renames (the old tree
to ``.<name>.old-*``, the new one to ``out_dir``).

Nothing that designer did not write is ever lost:

* ``out_dir`` must not be the current directory or one of its parents, ``/``, ``$HOME`` (or a
  parent of it), a mount point or an existing non-directory; ``""`` is refused;
* the tree carries ``.designer-manifest`` (sha256 and path of every generated file).  An
  existing ``out_dir`` is replaced only if it is empty or everything in it is listed in its
  manifest (a file, link or directory it does not list is refused, ``force`` or not) and
  unmodified; ``force=True`` also replaces generated files that were edited by hand;
* a lock (``fcntl.flock`` on ``.<name>.lock`` beside ``out_dir``) refuses a second concurrent
  run into the same directory;
* a run killed between the two renames leaves the old tree in ``.<name>.old-*`` and no
  ``out_dir``: the next run puts it back first; other leftovers of killed runs
  (``.<name>.tmp-*``, a superseded ``.<name>.old-*``) are removed then.

Regenerating identical content writes nothing.  Every refusal and every OS error is an
:class:`OutputError` naming the path and the reason; nothing is changed then.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import re
import shutil
import stat
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

MANIFEST = ".designer-manifest"
_HEADER = "# designer manifest v1: files written by `designer generate` (sha256  path)"
MAX_LISTED = 20  # problems shown in a refusal (the walk stops after one more)


class OutputError(RuntimeError):
    """The output directory cannot be written safely; nothing was changed."""


@dataclass
class WriteResult:
    """What :func:`write_tree` did."""

    out_dir: Path
    changed: bool
    written: list[str] = field(default_factory=list)  # relative paths of the new tree
    removed: list[str] = field(default_factory=list)  # stale generated files dropped
    restored: bool = False  # an old tree left by a killed run was put back first
    cleaned: list[str] = field(default_factory=list)  # leftovers of killed runs removed


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _check_rel(rel: str) -> str:
    p = PurePosixPath(rel)
    if p.is_absolute() or not p.parts or any(part in ("", ".", "..") for part in p.parts) \
            or "\\" in rel or rel == MANIFEST or "\n" in rel:
        raise OutputError(f"refusing to write {rel!r}: generated paths must be relative and "
                          "stay inside the output directory")
    return str(p)


def manifest_text(files: dict[str, bytes]) -> str:
    lines = [_HEADER] + [f"{_sha(data)}  {rel}" for rel, data in sorted(files.items())]
    return "\n".join(lines) + "\n"


_DIGEST = re.compile(r"[0-9a-f]{64}")


def read_manifest(out_dir: Path) -> dict[str, str] | None:
    """``{relative path: sha256}`` of a generated tree, or None without a valid manifest."""
    path = Path(out_dir) / MANIFEST
    if not path.is_file() or path.is_symlink():
        return None
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError:
        return None
    if not lines or lines[0] != _HEADER:
        return None
    entries = {}
    for line in lines[1:]:
        digest, sep, rel = line.partition("  ")
        if not sep or not _DIGEST.fullmatch(digest) or rel in entries:
            return None
        try:
            _check_rel(rel)
        except OutputError:
            return None
        entries[rel] = digest
    return entries


# ----------------------------------------------------------------------------- the target


def _os_error(out: Path, exc: OSError, doing: str) -> OutputError:
    """``OUT: cannot DOING (PATH): REASON`` from an OS error."""
    where = f" ({exc.filename})" if exc.filename and str(exc.filename) != str(out) else ""
    return OutputError(f"{out}: cannot {doing}{where}: {exc.strerror or exc}")


def resolve_target(out_dir: str | Path) -> Path:
    """The absolute, symlink-free output directory, or OutputError for a place never replaced."""
    text = str(out_dir)
    if not text.strip():
        raise OutputError(f"output directory {text!r}: empty; name a new directory, e.g. "
                          "-o generated")
    try:
        target = Path(text).resolve()
        cwd = Path.cwd().resolve()
    except OSError as exc:
        raise _os_error(Path(text), exc, "resolve the output directory") from exc
    except RuntimeError as exc:  # a symlink loop
        raise OutputError(f"{text}: cannot resolve the output directory: {exc}") from exc
    hint = "name a new or designer-generated directory, e.g. -o generated"
    if target == Path(target.anchor):
        raise OutputError(f"{text}: is the root directory; refusing to replace it ({hint})")
    if cwd == target or cwd.is_relative_to(target):
        what = "the current directory" if cwd == target else "a parent of the current directory"
        raise OutputError(f"{text}: is {what} ({target}); refusing to replace it ({hint})")
    try:
        home = Path.home().resolve()
    except (RuntimeError, KeyError, OSError):
        home = None
    if home is not None and (home == target or home.is_relative_to(target)):
        what = "your home directory" if home == target else "a parent of your home directory"
        raise OutputError(f"{text}: is {what} ({target}); refusing to replace it ({hint})")
    if target.exists() and not target.is_dir():
        raise OutputError(f"{text}: exists and is not a directory; refusing to replace it")
    if target.is_dir() and os.path.ismount(target):
        raise OutputError(f"{text}: is a mount point, which cannot be replaced ({hint})")
    return target


# ----------------------------------------------------------------------------- the lock


def lock_path(out: Path) -> Path:
    return out.parent / f".{out.name}.lock"


@contextmanager
def locked(out: Path) -> Iterator[Path]:
    """Hold ``fcntl.flock`` on ``.<name>.lock`` beside ``out``; OutputError if another run
    holds it.  The lock file is removed on exit (while still locked, so that a waiting run
    re-checks that it locked the file that is still in place)."""
    path = lock_path(out)
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o644)
        except OSError as exc:
            raise _os_error(out, exc, "create the lock file") from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            finally:
                os.close(fd)
            raise OutputError(
                f"{out}: another `designer generate` (pid {holder}) is writing this directory "
                f"(lock {path}); wait until it has finished, then run again") from None
        except OSError as exc:
            os.close(fd)
            raise _os_error(out, exc, "lock") from exc
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(path, follow_symlinks=False))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # the previous holder removed it after we opened it: take the new one
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield path
    finally:
        try:
            os.unlink(path)
        except OSError:
            pass
        os.close(fd)


# ----------------------------------------------------------------------------- leftovers

_SUFFIX = r"[a-z0-9_]{8}"


def _leftovers(out: Path, kind: str) -> list[Path]:
    pattern = re.compile(re.escape(f".{out.name}.{kind}-") + _SUFFIX)
    try:
        names = os.listdir(out.parent)
    except FileNotFoundError:
        return []
    found = [out.parent / n for n in names if pattern.fullmatch(n)]
    return sorted((p for p in found if p.is_dir() and not p.is_symlink()),
                  key=lambda p: p.stat().st_mtime_ns)


def recover(out: Path) -> tuple[bool, list[str]]:
    """Undo what killed runs left beside ``out`` (call with the lock held).

    An ``.old-*`` tree without ``out`` is a run killed between its two renames: the newest is
    renamed back to ``out``.  Every other ``.old-*`` (superseded) and every ``.tmp-*`` (never
    renamed into place) is removed.  Returns (restored, removed names)."""
    restored = False
    olds = _leftovers(out, "old")
    if olds and not os.path.lexists(out):
        os.rename(olds.pop(), out)
        restored = True
    removed = []
    for p in olds + _leftovers(out, "tmp"):
        shutil.rmtree(p)
        removed.append(p.name)
    return restored, removed


# ----------------------------------------------------------------------------- inspection


@dataclass
class _Existing:
    manifest: dict[str, str] | None
    files: dict[str, str] = field(default_factory=dict)  # rel -> sha256 of regular files
    foreign: list[str] = field(default_factory=list)  # anything the manifest does not cover
    edited: list[str] = field(default_factory=list)  # listed, but changed since

    @property
    def problems(self) -> int:
        return len(self.foreign) + len(self.edited)


def _inspect(out: Path) -> _Existing:
    """What ``out`` holds against its manifest; the walk stops after MAX_LISTED problems."""
    ex = _Existing(read_manifest(out))
    listed = ex.manifest or {}
    dirs_needed = {str(p) for r in listed for p in PurePosixPath(r).parents}
    stack = [""]
    while stack and ex.problems <= MAX_LISTED:
        rel_dir = stack.pop()
        with os.scandir(out / rel_dir) as it:
            entries = sorted(it, key=lambda e: e.name)
        if rel_dir and rel_dir not in dirs_needed and not entries:
            ex.foreign.append(rel_dir + "/")  # an empty directory the manifest does not need
        for e in entries:
            rel = f"{rel_dir}/{e.name}" if rel_dir else e.name
            if rel == MANIFEST and ex.manifest is not None:
                continue
            st = e.stat(follow_symlinks=False)
            if stat.S_ISDIR(st.st_mode):
                stack.append(rel)  # its files are named (foreign unless listed)
            elif stat.S_ISREG(st.st_mode) and rel in listed:
                with open(out / rel, "rb") as fh:
                    digest = hashlib.file_digest(fh, "sha256").hexdigest()
                ex.files[rel] = digest
                if digest != listed[rel]:
                    ex.edited.append(rel)
            else:
                ex.foreign.append(rel)
            if ex.problems > MAX_LISTED:
                break
    return ex


def _refusal(out: Path, ex: _Existing, force: bool) -> str | None:
    """The refusal message for an existing tree, or None if it may be replaced."""
    if ex.foreign:
        why = (f"no {MANIFEST}: designer did not write it" if ex.manifest is None
               else f"not listed in its {MANIFEST}")
        shown = "\n  ".join(ex.foreign[:MAX_LISTED])
        more = "\n  ... and more" if ex.problems > MAX_LISTED else ""
        return (f"{out}: refusing to replace a directory holding files designer did not write "
                f"({why}); --force does not change this.  Move them out or choose another "
                f"directory:\n  {shown}{more}")
    if ex.edited and not force:
        shown = "\n  ".join(ex.edited[:MAX_LISTED])
        return (f"{out}: generated files were edited by hand since `designer generate` wrote "
                f"them (--force replaces them with the generated version):\n  {shown}")
    return None


# ----------------------------------------------------------------------------- writing


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _make_parents(parent: Path) -> list[Path]:
    """mkdir -p ``parent``; the directories created, outermost first."""
    missing = []
    p = parent
    while not p.exists():
        missing.append(p)
        p = p.parent
    for d in reversed(missing):
        os.mkdir(d)
    return list(reversed(missing))


def _build(tmp: Path, data: dict[str, bytes]) -> None:
    os.chmod(tmp, 0o777 & ~_umask())
    for rel, blob in sorted(data.items()):
        target = tmp / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        with open(target, "xb") as fh:
            fh.write(blob)
            fh.flush()
            os.fsync(fh.fileno())
    (tmp / MANIFEST).write_text(manifest_text(data), encoding="utf-8")


def write_tree(files: dict[str, str], out_dir: str | Path, force: bool = False) -> WriteResult:
    """Write ``{relative path: text}`` as the tree ``out_dir`` atomically (see module doc)."""
    data = {_check_rel(rel): text.encode("utf-8") for rel, text in files.items()}
    out = resolve_target(out_dir)
    try:
        created = _make_parents(out.parent)
    except OSError as exc:
        raise _os_error(out, exc, "create its parent directory") from exc
    try:
        with locked(out):
            return _write_locked(data, out, force)
    except OSError as exc:
        raise _os_error(out, exc, "write the output directory") from exc
    finally:
        if created and not any(created[-1].iterdir()):  # a failed run leaves no directory
            for d in reversed(created):
                try:
                    os.rmdir(d)
                except OSError:
                    break


def _write_locked(data: dict[str, bytes], out: Path, force: bool) -> WriteResult:
    restored, cleaned = recover(out)
    stale: list[str] = []
    existing = None
    if out.is_dir():
        existing = _inspect(out)
        msg = _refusal(out, existing, force)
        if msg:
            raise OutputError(msg)
        listed = existing.manifest or {}
        stale = sorted(r for r in listed if r not in data and r in existing.files)
        if (existing.manifest is not None and sorted(existing.files) == sorted(data)
                and listed == {r: _sha(b) for r, b in data.items()}
                and all(existing.files[r] == _sha(b) for r, b in data.items())):
            return WriteResult(out, changed=False, written=sorted(data), restored=restored,
                               cleaned=cleaned)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        _build(tmp, data)
        if existing is None:
            os.rename(tmp, out)
        else:
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
            os.rmdir(old)
            os.rename(out, old)
            # the tree must still be what was inspected (a file added meanwhile is kept)
            again = _inspect(old)
            if again.files != existing.files or again.foreign != existing.foreign:
                os.rename(old, out)
                raise OutputError(f"{out}: changed while designer was writing it; nothing "
                                  "replaced, run again")
            try:
                os.rename(tmp, out)
            except OSError:
                os.rename(old, out)
                raise
            shutil.rmtree(old)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return WriteResult(out, changed=True, written=sorted(data), removed=stale,
                       restored=restored, cleaned=cleaned)
