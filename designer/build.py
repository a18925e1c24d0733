"""Compile the generated C core with gcc and drive it from Python through ctypes.

* :data:`STRICT_CFLAGS`: the warning set the generated C must pass (with ``-Werror``);
* :func:`compile_object`, :func:`compile_shared`: gcc wrappers raising :class:`BuildError`
  with the compiler's message;
* :func:`cached_shared`: :func:`compile_shared` once per content (the source, the headers it
  includes, the compiler and the flags), the library kept in a cache folder;
* :func:`undefined_symbols`, :func:`defined_symbols`: ``nm`` of an object file;
* :func:`structures`: ctypes ``Structure`` classes of ``P_params``, ``P_ctx``, ``P_input``,
  ``P_output`` built from the layouts of :mod:`designer.law` (so they follow the law);
* :class:`CController`: the C API (``init``, ``set_params``, ``reset``, ``step``) in Python.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import re
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from designer.codegen.c_core import EPARAM_BASE
from designer.codegen.config import CConfig, Precision
from designer.law import DERIVED, OUTPUTS, PARAMS, STATE, Layout
from designer.laws.frontend import CoreGraphs

CC = os.environ.get("CC", "gcc")
STRICT_CFLAGS: tuple[str, ...] = (
    "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion",
    "-Wfloat-equal", "-Wshadow", "-Wcast-align", "-Wstrict-prototypes", "-Wfloat-conversion",
    "-Wconversion",
)

# Status codes of docs/c_api.md (the header defines them as macros).
OK, ENONFINITE, ENOPARAMS, EQUAT, EGYRO, EDT, ESTATE = 0, 1, 2, 3, 4, 5, 6
# statuses after which the outputs are zero and the context reset (EDT: outputs valid)
REJECTING = (ENONFINITE, ENOPARAMS, EQUAT, EGYRO, ESTATE)


class BuildError(RuntimeError):
    """gcc or nm failed; the message carries their output."""


def _run(cmd: Sequence[str]) -> str:
    if shutil.which(cmd[0]) is None:
        raise BuildError(f"{cmd[0]}: not found on PATH")
    proc = subprocess.run(list(cmd), capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr}{proc.stdout}")
    return proc.stdout


def compile_object(
    c_file: str | Path, out: str | Path, opt: str = "-O2", extra: Sequence[str] = ()
) -> Path:
    """``gcc STRICT_CFLAGS opt -c c_file -o out``; returns ``out``."""
    c_file, out = Path(c_file), Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    _run([CC, *STRICT_CFLAGS, opt, *extra, "-I", str(c_file.parent), "-c", str(c_file),
          "-o", str(out)])
    return out


def _shared_command(c_file: Path, out: Path, opt: str, extra: Sequence[str]) -> list[str]:
    return [CC, *STRICT_CFLAGS, opt, *extra, "-fPIC", "-shared", "-I", str(c_file.parent),
            str(c_file), "-o", str(out), "-lm"]


def compile_shared(
    c_file: str | Path, out: str | Path, opt: str = "-O2", extra: Sequence[str] = ()
) -> Path:
    """A shared library of one translation unit (strict flags, ``-fPIC -shared -lm``)."""
    c_file, out = Path(c_file), Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    _run(_shared_command(c_file, out, opt, extra))
    return out


def undefined_symbols(obj: str | Path) -> list[str]:
    """Symbols an object file needs from elsewhere (``nm -u``), sorted."""
    return sorted({line.split()[-1] for line in _run(["nm", "-u", str(obj)]).splitlines()
                   if line.strip()})


def defined_symbols(obj: str | Path) -> list[tuple[str, str]]:
    """``(nm type letter, name)`` of every symbol an object file defines."""
    out = []
    for line in _run(["nm", "--defined-only", str(obj)]).splitlines():
        parts = line.split()
        if len(parts) >= 3:
            out.append((parts[-2], parts[-1]))
    return out


# ----------------------------------------------------------------------------- compile cache

CACHE_FORMAT = 1  # of a cache entry (bump when what a key covers changes)
_QUOTED_INCLUDE = re.compile(rb'^[ \t]*#[ \t]*include[ \t]*"([^"/\\]+)"', re.M)


@cache
def compiler_identity(cc: str = CC) -> str:
    """What names the compiler ``cc``: its resolved path, size, mtime and ``--version``."""
    path = shutil.which(cc)
    if path is None:
        raise BuildError(f"{cc}: not found on PATH")
    real = os.path.realpath(path)
    st = os.stat(real)
    return f"{real} {st.st_size} {st.st_mtime_ns}\n{_run([cc, '--version'])}"


def translation_unit(c_file: str | Path) -> dict[str, bytes]:
    """The bytes of ``c_file`` and of every header it includes with quotes from its own folder
    (transitively), by file name: everything of the project a compile of it reads."""
    c_file = Path(c_file)
    files: dict[str, bytes] = {}
    todo = [c_file.name]
    while todo:
        name = todo.pop()
        if name in files:
            continue
        path = c_file.parent / name
        if name != c_file.name and not path.is_file():
            continue  # the compiler says it is missing
        files[name] = path.read_bytes()
        todo += [m.decode("utf-8", "replace") for m in _QUOTED_INCLUDE.findall(files[name])]
    return files


def shared_key(files: dict[str, bytes], main: str, opt: str = "-O2",
               extra: Sequence[str] = ()) -> str:
    """sha256 of a shared build: the files (names and bytes), the compiler and the flags."""
    doc = {"format": CACHE_FORMAT, "compiler": [CC, compiler_identity(CC)],
           "command": _shared_command(Path(main), Path("lib.so"), opt, extra)[1:],
           "files": {n: hashlib.sha256(b).hexdigest() for n, b in sorted(files.items())}}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True)
class CachedLibrary:
    """A shared library from :func:`cached_shared`."""

    path: Path
    key: str  # :func:`shared_key` of its build
    hit: bool  # taken from the cache (no compiler run)
    stored: bool  # in the cache (False: built in the fallback folder, the cache not writable)


def _entry(folder: Path, key: str) -> tuple[Path | None, Path | None]:
    """(library, None) of a sound cache entry of ``key``; (None, the file to remove) when the
    library it names is damaged; (None, None) when absent or foreign."""
    try:
        doc = json.loads((folder / f"{key}.json").read_text(encoding="utf-8"))
        if not (isinstance(doc, dict) and doc.get("format") == CACHE_FORMAT
                and doc.get("key") == key and isinstance(doc.get("library"), str)
                and doc["library"].startswith(key[:32])):
            return None, None
        lib = folder / Path(doc["library"]).name
        with open(lib, "rb") as fh:
            digest = hashlib.file_digest(fh, "sha256").hexdigest()
    except (OSError, ValueError):
        return None, None
    return (lib, None) if digest == doc.get("sha256") else (None, lib)


def _build(files: dict[str, bytes], main: str, work: Path, opt: str,
           extra: Sequence[str], shown: Path) -> Path:
    """Compile the files, written into the new folder ``work``, to ``work/lib.so``; compiler
    messages name ``shown`` (the sources' own folder) instead of ``work``."""
    for name, data in files.items():
        (work / name).write_bytes(data)
    try:
        return compile_shared(work / main, work / "lib.so", opt, extra)
    except BuildError as exc:
        raise BuildError(str(exc).replace(str(work), str(shown))) from None


def _store(files: dict[str, bytes], c_file: Path, folder: Path, key: str, opt: str,
           extra: Sequence[str]) -> Path:
    """Build into the cache: the library under a new name, then its entry (both renamed into
    place, so a reader sees the old entry or the new one, never a part)."""
    folder.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{key[:16]}-", dir=folder))
    try:
        built = _build(files, c_file.name, work, opt, extra, c_file.parent)
        with open(built, "rb") as fh:
            digest = hashlib.file_digest(fh, "sha256").hexdigest()
        name = f"{key[:32]}-{work.name.rsplit('-', 1)[-1]}.so"
        doc = {"format": CACHE_FORMAT, "key": key, "library": name, "sha256": digest,
               "source": str(c_file)}
        (work / "entry.json").write_text(json.dumps(doc, indent=1), encoding="utf-8")
        os.replace(built, folder / name)
        os.replace(work / "entry.json", folder / f"{key}.json")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return folder / name


def cached_shared(
    c_file: str | Path, folder: str | Path, opt: str = "-O2", extra: Sequence[str] = (),
    fallback: str | Path | None = None,
) -> CachedLibrary:
    """:func:`compile_shared` of ``c_file`` through the cache ``folder``.

    The key (:func:`shared_key`) covers every byte of the file and of the headers it includes
    (:func:`translation_unit`; compiled from a private copy of them, so nothing else is read),
    the compiler and the flags: any change is a miss.  An entry is ``<key>.json`` naming the
    library and its sha256; a damaged or foreign one is rebuilt.  Writes are atomic (temporary
    files renamed) and every build gets a new library name, so a process that loaded an older
    one never sees it change.  When ``folder`` cannot be written the library is built in
    ``fallback`` (a new temporary folder if None): only time is lost."""
    c_file, folder = Path(c_file), Path(folder)
    files = translation_unit(c_file)
    key = shared_key(files, c_file.name, opt, extra)
    lib, damaged = _entry(folder, key)
    if lib is not None:
        return CachedLibrary(lib, key, hit=True, stored=True)
    if damaged is not None:
        try:
            damaged.unlink()  # its name is never reused: no reader can be handed it again
        except OSError:
            pass
    try:
        return CachedLibrary(_store(files, c_file, folder, key, opt, extra), key, hit=False,
                             stored=True)
    except OSError:  # not writable (permissions, read-only, full): build it elsewhere
        pass
    base = Path(fallback) if fallback is not None else Path(tempfile.mkdtemp())
    base.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f"{key[:16]}-", dir=base))
    return CachedLibrary(_build(files, c_file.name, work, opt, extra, c_file.parent), key,
                         hit=False, stored=False)


# ----------------------------------------------------------------------------- ctypes


@dataclass(frozen=True)
class Structs:
    """ctypes mirrors of the C structs of one precision."""

    real: type
    Params: type[ctypes.Structure]
    Ctx: type[ctypes.Structure]
    Input: type[ctypes.Structure]
    Output: type[ctypes.Structure]


@dataclass(frozen=True)
class CoreLayouts:
    """The flat layouts a generated core's structs follow: the paper's law's by default
    (designer.law), or a law's behind the front end (designer.laws.frontend.CoreGraphs)."""

    params: Layout = PARAMS
    state: Layout = STATE
    derived: Layout = DERIVED
    outputs: Layout = OUTPUTS

    @classmethod
    def of(cls, graphs: CoreGraphs) -> CoreLayouts:
        """The layouts of a law's core (:func:`designer.laws.frontend.core_graphs`)."""
        return cls(graphs.params, graphs.state, graphs.derived, graphs.outputs)


PAPER_LAYOUTS = CoreLayouts()


def _layout_fields(layout: Layout, real: type) -> list[tuple[str, type]]:
    return [(n, real * s if s > 1 else real) for n, s, _ in layout.blocks]


@cache
def structures(precision: Precision, layouts: CoreLayouts = PAPER_LAYOUTS) -> Structs:
    """ctypes Structure classes of ``P_params``, ``P_ctx``, ``P_input``, ``P_output``."""
    real = ctypes.c_float if precision == "f32" else ctypes.c_double
    tag = precision.upper()

    def make(name: str, fields: list[tuple[str, type]]) -> type[ctypes.Structure]:
        return type(f"{name}{tag}", (ctypes.Structure,), {"_fields_": fields})

    return Structs(
        real,
        make("Params", _layout_fields(layouts.params, real)),
        make("Ctx", [("x", real * layouts.state.size), ("derived", real * layouts.derived.size),
                     ("initialized", ctypes.c_int), ("configured", ctypes.c_int)]),
        make("Input", [("q", real * 4), ("omega", real * 3), ("q_sp", real * 4), ("dt", real),
                       ("rate_ff", real * 3), ("acc_ff", real * 3), ("torque_applied", real * 3),
                       ("landed", ctypes.c_int), ("ff_mask", ctypes.c_int),
                       ("use_applied", ctypes.c_int)]),
        make("Output", _layout_fields(layouts.outputs, real)),
    )


def _set_struct(s: ctypes.Structure, layout: Layout, values: Sequence[float]) -> None:
    if len(values) != layout.size:
        raise ValueError(f"expected {layout.size} values, got {len(values)}")
    for name, n, _ in layout.blocks:
        off = layout.offset(name)
        if n > 1:
            arr = getattr(s, name)
            for i in range(n):
                arr[i] = float(values[off + i])
        else:
            setattr(s, name, float(values[off]))


def _get_struct(s: ctypes.Structure, layout: Layout) -> list[float]:
    out: list[float] = []
    for name, n, _ in layout.blocks:
        v = getattr(s, name)
        out.extend(list(v) if n > 1 else [v])
    return out


def bind(lib: ctypes.CDLL, name: str, restype: type | None,
         argtypes: list[type]) -> ctypes._CFuncPtr:
    """``lib``'s function ``name`` with its result and argument types set."""
    f = getattr(lib, name)
    f.restype, f.argtypes = restype, argtypes
    return f


class CController:
    """One controller context of a compiled ``<prefix>_<precision>`` library."""

    def __init__(self, lib_path: str | Path, precision: Precision, prefix: str = "ctsm",
                 layouts: CoreLayouts = PAPER_LAYOUTS) -> None:
        self.config = CConfig(precision, prefix)
        self.layouts = layouts
        self.structs = structures(precision, layouts)
        self.lib = ctypes.CDLL(str(Path(lib_path).absolute()))
        s, P = self.structs, self.config.symbol_prefix
        Pp, Cp = ctypes.POINTER(s.Params), ctypes.POINTER(s.Ctx)
        self._default = self._fn(f"{P}_params_default", None, [Pp])
        self._validate = self._fn(f"{P}_params_validate", ctypes.c_int, [Pp])
        self._init = self._fn(f"{P}_init", ctypes.c_int, [Cp, Pp])
        self._set_params = self._fn(f"{P}_set_params", ctypes.c_int, [Cp, Pp])
        self._reset = self._fn(f"{P}_reset", None, [Cp])
        self._step = self._fn(f"{P}_step", ctypes.c_int,
                              [Cp, ctypes.POINTER(s.Input), ctypes.POINTER(s.Output)])
        self._status_name = self._fn(f"{P}_status_name", ctypes.c_char_p, [ctypes.c_int])
        self.ctx = s.Ctx()
        self._in = s.Input()
        self._out = s.Output()
        self.last_status: int | None = None

    def _fn(self, name: str, restype: type | None, argtypes: list[type]) -> ctypes._CFuncPtr:
        return bind(self.lib, name, restype, argtypes)

    # ---- parameters

    def _params(self, params: Sequence[float] | None) -> ctypes.Structure:
        p = self.structs.Params()
        if params is None:
            self._default(ctypes.byref(p))
        else:
            _set_struct(p, self.layouts.params, params)
        return p

    def params_default(self) -> list[float]:
        """``P_params_default`` as a flat PARAMS vector."""
        return _get_struct(self._params(None), self.layouts.params)

    def validate(self, params: Sequence[float]) -> int:
        return int(self._validate(ctypes.byref(self._params(params))))

    def init(self, params: Sequence[float] | None = None) -> int:
        """``P_init`` with a flat PARAMS vector (None: the design's defaults)."""
        return int(self._init(ctypes.byref(self.ctx), ctypes.byref(self._params(params))))

    def set_params(self, params: Sequence[float]) -> int:
        return int(self._set_params(ctypes.byref(self.ctx), ctypes.byref(self._params(params))))

    def reset(self) -> None:
        self._reset(ctypes.byref(self.ctx))

    def eparam(self, field: str) -> int:
        """The ``P_EPARAM_<FIELD>`` code of a parameter field."""
        return EPARAM_BASE + [n for n, _, _ in self.layouts.params.blocks].index(field)

    def status_name(self, status: int) -> str:
        return self._status_name(status).decode()

    # ---- state

    @property
    def x(self) -> np.ndarray:
        """Copy of the context state (STATE layout)."""
        return np.array(self.ctx.x[:], dtype=float)

    @x.setter
    def x(self, value: Sequence[float]) -> None:
        if len(value) != self.layouts.state.size:
            raise ValueError(f"state has {self.layouts.state.size} entries, got {len(value)}")
        for i, v in enumerate(value):
            self.ctx.x[i] = float(v)

    @property
    def derived(self) -> np.ndarray:
        return np.array(self.ctx.derived[:], dtype=float)

    @property
    def initialized(self) -> bool:
        return bool(self.ctx.initialized)

    @initialized.setter
    def initialized(self, value: bool) -> None:
        self.ctx.initialized = int(bool(value))

    @property
    def configured(self) -> bool:
        return bool(self.ctx.configured)

    # ---- step

    def step(
        self, q: Sequence[float], omega: Sequence[float], q_sp: Sequence[float], dt: float,
        landed: bool = False, rate_ff: Sequence[float] | None = None,
        acc_ff: Sequence[float] | None = None, ff_mask: int = 0,
        torque_applied: Sequence[float] | None = None,
    ) -> dict[str, np.ndarray]:
        """``P_step``; returns the outputs by OUTPUTS block, status in :attr:`last_status`.

        ``rate_ff``/``acc_ff`` with ``ff_mask`` (bit i: axis i) feed the reference forward;
        ``torque_applied`` (N m) feeds the observer (``use_applied`` set when given)."""
        i = self._in
        for k in range(4):
            i.q[k] = float(q[k])
            i.q_sp[k] = float(q_sp[k])
        for k in range(3):
            i.omega[k] = float(omega[k])
            i.rate_ff[k] = float(rate_ff[k]) if rate_ff is not None else 0.0
            i.acc_ff[k] = float(acc_ff[k]) if acc_ff is not None else 0.0
            i.torque_applied[k] = float(torque_applied[k]) if torque_applied is not None else 0.0
        i.dt = float(dt)
        i.landed = int(bool(landed))
        i.ff_mask = int(ff_mask)
        i.use_applied = int(torque_applied is not None)
        self.last_status = int(self._step(ctypes.byref(self.ctx), ctypes.byref(i),
                                          ctypes.byref(self._out)))
        return {n: np.array(getattr(self._out, n)[:] if s > 1 else [getattr(self._out, n)],
                            dtype=float) for n, s, _ in self.layouts.outputs.blocks}

    def output_vector(self) -> np.ndarray:
        """Outputs of the last step as a flat OUTPUTS vector."""
        return np.array(_get_struct(self._out, self.layouts.outputs), dtype=float)
