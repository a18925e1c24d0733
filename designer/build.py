"""Compile the generated C core with gcc and drive it from Python through ctypes.

* :data:`STRICT_CFLAGS`: the warning set the generated C must pass (with ``-Werror``);
* :func:`compile_object`, :func:`compile_shared`: gcc wrappers raising :class:`BuildError`
  with the compiler's message;
* :func:`undefined_symbols`, :func:`defined_symbols`: ``nm`` of an object file;
* :func:`structures`: ctypes ``Structure`` classes of ``P_params``, ``P_ctx``, ``P_input``,
  ``P_output`` built from the layouts of :mod:`designer.law` (so they follow the law);
* :class:`CController`: the C API (``init``, ``set_params``, ``reset``, ``step``) in Python.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from designer.codegen.c_core import EPARAM_BASE
from designer.codegen.config import CConfig, Precision
from designer.law import DERIVED, OUTPUTS, PARAMS, STATE, Layout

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


def compile_shared(
    c_file: str | Path, out: str | Path, opt: str = "-O2", extra: Sequence[str] = ()
) -> Path:
    """A shared library of one translation unit (strict flags, ``-fPIC -shared -lm``)."""
    c_file, out = Path(c_file), Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    _run([CC, *STRICT_CFLAGS, opt, *extra, "-fPIC", "-shared", "-I", str(c_file.parent),
          str(c_file), "-o", str(out), "-lm"])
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


# ----------------------------------------------------------------------------- ctypes


@dataclass(frozen=True)
class Structs:
    """ctypes mirrors of the C structs of one precision."""

    real: type
    Params: type[ctypes.Structure]
    Ctx: type[ctypes.Structure]
    Input: type[ctypes.Structure]
    Output: type[ctypes.Structure]


def _layout_fields(layout: Layout, real: type) -> list[tuple[str, type]]:
    return [(n, real * s if s > 1 else real) for n, s, _ in layout.blocks]


@cache
def structures(precision: Precision) -> Structs:
    """ctypes Structure classes of ``P_params``, ``P_ctx``, ``P_input``, ``P_output``."""
    real = ctypes.c_float if precision == "f32" else ctypes.c_double
    tag = precision.upper()

    def make(name: str, fields: list[tuple[str, type]]) -> type[ctypes.Structure]:
        return type(f"{name}{tag}", (ctypes.Structure,), {"_fields_": fields})

    return Structs(
        real,
        make("Params", _layout_fields(PARAMS, real)),
        make("Ctx", [("x", real * STATE.size), ("derived", real * DERIVED.size),
                     ("initialized", ctypes.c_int), ("configured", ctypes.c_int)]),
        make("Input", [("q", real * 4), ("omega", real * 3), ("q_sp", real * 4), ("dt", real),
                       ("rate_ff", real * 3), ("acc_ff", real * 3), ("torque_applied", real * 3),
                       ("landed", ctypes.c_int), ("ff_mask", ctypes.c_int),
                       ("use_applied", ctypes.c_int)]),
        make("Output", _layout_fields(OUTPUTS, real)),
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


class CController:
    """One controller context of a compiled ``<prefix>_<precision>`` library."""

    def __init__(self, lib_path: str | Path, precision: Precision, prefix: str = "ctsm") -> None:
        self.config = CConfig(precision, prefix)
        self.structs = structures(precision)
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
        f = getattr(self.lib, name)
        f.restype, f.argtypes = restype, argtypes
        return f

    # ---- parameters

    def _params(self, params: Sequence[float] | None) -> ctypes.Structure:
        p = self.structs.Params()
        if params is None:
            self._default(ctypes.byref(p))
        else:
            _set_struct(p, PARAMS, params)
        return p

    def params_default(self) -> list[float]:
        """``P_params_default`` as a flat PARAMS vector."""
        return _get_struct(self._params(None), PARAMS)

    def validate(self, params: Sequence[float]) -> int:
        return int(self._validate(ctypes.byref(self._params(params))))

    def init(self, params: Sequence[float] | None = None) -> int:
        """``P_init`` with a flat PARAMS vector (None: the design's defaults)."""
        return int(self._init(ctypes.byref(self.ctx), ctypes.byref(self._params(params))))

    def set_params(self, params: Sequence[float]) -> int:
        return int(self._set_params(ctypes.byref(self.ctx), ctypes.byref(self._params(params))))

    def reset(self) -> None:
        self._reset(ctypes.byref(self.ctx))

    @staticmethod
    def eparam(field: str) -> int:
        """The ``P_EPARAM_<FIELD>`` code of a PARAMS field."""
        return EPARAM_BASE + [n for n, _, _ in PARAMS.blocks].index(field)

    def status_name(self, status: int) -> str:
        return self._status_name(status).decode()

    # ---- state

    @property
    def x(self) -> np.ndarray:
        """Copy of the context state (STATE layout)."""
        return np.array(self.ctx.x[:], dtype=float)

    @x.setter
    def x(self, value: Sequence[float]) -> None:
        if len(value) != STATE.size:
            raise ValueError(f"state has {STATE.size} entries, got {len(value)}")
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
                            dtype=float) for n, s, _ in OUTPUTS.blocks}

    def output_vector(self) -> np.ndarray:
        """Outputs of the last step as a flat OUTPUTS vector."""
        return np.array(_get_struct(self._out, OUTPUTS), dtype=float)
