"""The module layer compiled and called from Python: its structs as ctypes, one context.

The layer (``<core>_module.{h,c}``, :mod:`designer.codegen.module_layer`) is compiled with its
core into one shared library (:func:`layer_library`: one translation unit including both, the
project's strict flags); :class:`CModule` holds one ``<core>_module`` and steps it with the
uORB fields of one gyro sample, as the PX4 module does.  :func:`layer_structures` gives the
ctypes mirrors the simulator's compiled loop also fills (:mod:`designer.sim.cstep`).
"""

from __future__ import annotations

import ctypes
from collections.abc import Mapping, Sequence
from functools import cache
from pathlib import Path

import numpy as np

from designer.build import (
    PAPER_LAYOUTS,
    CoreLayouts,
    _set_struct,
    bind,
    compile_shared,
    structures,
)
from designer.codegen.config import Precision
from designer.codegen.module_layer import INPUT_FIELDS, layer_name

_KINDS = {"u64": ctypes.c_uint64, "i32": ctypes.c_int32}


@cache
def layer_structures(precision: Precision, layouts: CoreLayouts = PAPER_LAYOUTS
                     ) -> tuple[type[ctypes.Structure], type[ctypes.Structure]]:
    """ctypes classes of ``<core>_module_input`` and ``<core>_module``."""
    s = structures(precision, layouts)
    real = s.real
    tag = precision.upper()

    def kind(k: str) -> type:
        return real if k == "real" else _KINDS[k]

    fields = [(n, kind(k) * c if c > 1 else kind(k)) for n, k, c in INPUT_FIELDS]
    inp = type(f"ModuleInput{tag}", (ctypes.Structure,), {"_fields_": fields})
    u64, i32 = ctypes.c_uint64, ctypes.c_int32
    module = type(f"Module{tag}", (ctypes.Structure,), {"_fields_": [
        ("core", s.Ctx), ("stale_timeout", u64), ("allocator_window", u64),
        ("last_sample", u64), ("setpoint_seen", u64), ("yaw_change_time", u64),
        ("dt_nominal", real), ("torque_authority", real * 3), ("acc_max", real),
        ("yaw_rate_prev", real), ("yaw_acc", real), ("last_torque_norm", real * 3),
        ("dt", real), ("published", i32), ("applied_fed", i32), ("yaw_fed", i32),
        ("reserved", i32)]})
    return inp, module


def layer_library(files: Mapping[str, str], core: str, out_dir: str | Path,
                  opt: str = "-O2") -> Path:
    """``lib<core>_module.so`` from ``files`` (``{name: text}`` holding ``<core>.{h,c}`` and
    ``<core>_module.{h,c}``, folders ignored): both in one translation unit."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    base = layer_name(core)
    wanted = {f"{core}.h", f"{core}.c", f"{base}.h", f"{base}.c"}
    by_name = {Path(k).name: v for k, v in files.items() if Path(k).name in wanted}
    missing = sorted(wanted - set(by_name))
    if missing:
        raise ValueError(f"layer_library: {', '.join(missing)} not among the files")
    for name, text in by_name.items():
        (out / name).write_text(text)
    unit = out / f"{base}_unit.c"
    unit.write_text(f'#include "{core}.c"\n#include "{base}.c"\n')
    return compile_shared(unit, out / f"lib{base}.so", opt, (f"-I{out}",))


class CModule:
    """One ``<core>_module`` of a compiled :func:`layer_library`, stepped per gyro sample."""

    def __init__(self, lib_path: str | Path, precision: Precision, core: str,
                 dt_nominal: float, stale_timeout: float,
                 params: Sequence[float] | None = None,
                 layouts: CoreLayouts = PAPER_LAYOUTS) -> None:
        self.lib = ctypes.CDLL(str(lib_path))
        self.structs = structures(precision, layouts)
        self.Input, self.Module = layer_structures(precision, layouts)
        self.layouts = layouts
        self.core = core
        S, real = self.structs, self.structs.real
        base = layer_name(core)
        params_default = self._fn(f"{core}_params_default", None, [ctypes.POINTER(S.Params)])
        self._init = self._fn(f"{base}_init", ctypes.c_int,
                              [ctypes.POINTER(self.Module), ctypes.POINTER(S.Params), real, real])
        self._set = self._fn(f"{base}_set_params", ctypes.c_int,
                             [ctypes.POINTER(self.Module), ctypes.POINTER(S.Params), real])
        self._reset = self._fn(f"{base}_reset", None, [ctypes.POINTER(self.Module)])
        self._prepare = self._fn(f"{base}_prepare", None, [
            ctypes.POINTER(self.Module), ctypes.POINTER(self.Input), ctypes.POINTER(S.Input)])
        self._step = self._fn(f"{base}_step", ctypes.c_int, [
            ctypes.POINTER(self.Module), ctypes.POINTER(self.Input), ctypes.POINTER(S.Output)])
        self.step_address = ctypes.cast(self._step, ctypes.c_void_p).value
        self.m = self.Module()
        self.params = S.Params()
        params_default(ctypes.byref(self.params))
        if params is not None:
            _set_struct(self.params, layouts.params, params)
        self.last_status = int(self._init(ctypes.byref(self.m), ctypes.byref(self.params),
                                          dt_nominal, stale_timeout))
        self.out = S.Output()

    def _fn(self, name: str, restype: type | None, argtypes: list[type]) -> ctypes._CFuncPtr:
        return bind(self.lib, name, restype, argtypes)

    def set_params(self, params: Sequence[float], stale_timeout: float) -> int:
        p = self.structs.Params()
        _set_struct(p, self.layouts.params, params)
        return int(self._set(ctypes.byref(self.m), ctypes.byref(p), stale_timeout))

    def reset(self) -> None:
        self._reset(ctypes.byref(self.m))

    def sample(self, **fields: object) -> ctypes.Structure:
        """A ``<core>_module_input`` from keyword fields (the others zero)."""
        x = self.Input()
        for name, value in fields.items():
            cur = getattr(x, name)
            if isinstance(cur, ctypes.Array):
                for i, v in enumerate(value):  # type: ignore[arg-type]
                    cur[i] = v
            else:
                setattr(x, name, value)
        return x

    def prepare(self, x: ctypes.Structure) -> ctypes.Structure:
        """The core's input the layer builds for sample ``x`` (advances the layer's history)."""
        core_in = self.structs.Input()
        self._prepare(ctypes.byref(self.m), ctypes.byref(x), ctypes.byref(core_in))
        return core_in

    def step(self, x: ctypes.Structure) -> dict[str, np.ndarray]:
        """``<core>_module_step``; the outputs by block, the status in :attr:`last_status`."""
        self.last_status = int(self._step(ctypes.byref(self.m), ctypes.byref(x),
                                          ctypes.byref(self.out)))
        return {n: np.array(getattr(self.out, n)[:] if s > 1 else [getattr(self.out, n)],
                            dtype=float) for n, s, _ in self.layouts.outputs.blocks}
