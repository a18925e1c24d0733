"""The generated C step as the simulation's CTSMBAADC.

What flies is the generated C core (``<prefix>_f32.c`` in the PX4 module); the simulation
calls that very code: :func:`library` renders the design's core with the generator, compiles
it once per (design, precision, generator) into a shared library kept in a cache folder, and
:class:`CStep` gives the compiled kernel (:mod:`designer.sim.kernel`) the address of
``<prefix>_step`` and the byte layouts of its structs.  The kernel calls it from nopython code
through :func:`call_step`, an intrinsic that calls a C function pointer (so numba's cache of
the kernel stays valid: the address is an argument, not a constant).

The numpy reference (:class:`designer.reference.Reference`) is *not* used here: it stays the
independent oracle that the tests hold this C to.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import tempfile
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from designer.attitude import quaternion_from_euler
from designer.build import OK, CController, compile_shared, structures
from designer.cache import folder
from designer.codegen.c_core import render_c
from designer.codegen.config import CConfig, Precision
from designer.design import Design
from designer.law import params_vector

SIM_OPT = "-O2"  # the library is built with the project's strict flags and this level


@cache
def library(design: Design, precision: Precision = "f32") -> Path:
    """Shared library of the design's generated core in ``precision`` (built once, cached
    by the hash of the C source and the flags)."""
    files = render_c(design)
    base = CConfig(precision, design.module.c_prefix).basename
    header, source = files[f"c/{base}.h"], files[f"c/{base}.c"]
    key = hashlib.sha256((header + source + SIM_OPT).encode()).hexdigest()[:20]
    out = folder("cstep") / key / f"lib{base}.so"
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        (Path(tmp) / f"{base}.h").write_text(header)
        (Path(tmp) / f"{base}.c").write_text(source)
        opt, *extra = SIM_OPT.split()
        built = compile_shared(Path(tmp) / f"{base}.c", Path(tmp) / out.name, opt=opt,
                               extra=extra)
        os.replace(built, out)  # atomic: a concurrent build of the same key is harmless
    return out


@intrinsic
def call_step(typingctx, fn, ctx, inp, out):  # noqa: ARG001 - numba's intrinsic signature
    """``int fn(void *ctx, const void *in, void *out)`` called at the address ``fn``; every
    argument an address (intp)."""
    sig = types.int32(types.intp, types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        f, c, i, o = args
        vp = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.IntType(32), [vp, vp, vp])
        fp = builder.inttoptr(f, fnty.as_pointer())
        return builder.call(fp, [builder.inttoptr(x, vp) for x in (c, i, o)])

    return sig, codegen


@dataclass
class CStep:
    """The compiled core of one design and precision, and its struct layouts for the kernel.

    ``ctx_template`` holds the bytes of a context after ``<prefix>_init`` with the design's
    parameters: every flight starts from a copy.  Offsets are in elements of the real type
    (``in_*``, ``out_*``) or of int32 (``in_landed`` ...)."""

    precision: Precision
    lib: Path
    address: int
    real: type
    ctx_template: np.ndarray
    in_size: int
    out_size: int
    layout: dict[str, int]
    _keep: CController

    @classmethod
    def of(cls, design: Design, precision: Precision = "f32") -> CStep:
        lib = library(design, precision)
        ctrl = CController(lib, precision, design.module.c_prefix)
        code = ctrl.init(params_vector(design))
        if code != OK:
            raise ValueError(f"{design.source}: the generated core refuses the design's "
                             f"parameters: {ctrl.status_name(code)}")
        s = structures(precision)
        real = np.float32 if precision == "f32" else np.float64
        rs = np.dtype(real).itemsize
        In, Out = s.Input, s.Output
        layout = {f"in_{n}": getattr(In, n).offset // rs
                  for n in ("q", "omega", "q_sp", "dt", "rate_ff", "acc_ff", "torque_applied")}
        layout |= {f"in_{n}": getattr(In, n).offset // 4
                   for n in ("landed", "ff_mask", "use_applied")}
        layout |= {f"out_{n}": getattr(Out, n).offset // rs
                   for n in ("torque", "torque_cmd", "d_hat")}
        tmpl = np.frombuffer(ctypes.string_at(ctypes.addressof(ctrl.ctx),
                                              ctypes.sizeof(ctrl.ctx)), dtype=np.uint8).copy()
        address = ctypes.cast(ctrl._step, ctypes.c_void_p).value
        assert ctypes.sizeof(In) % rs == 0 and ctypes.sizeof(Out) % rs == 0
        return cls(precision, lib, int(address), real, tmpl, ctypes.sizeof(In),
                   ctypes.sizeof(Out), layout, ctrl)

    def buffers(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(contexts (n, bytes), inputs as reals, the same inputs as int32, outputs as reals)
        for n flights; the contexts are initialised, the inputs zero (every option absent)."""
        ctx = np.ascontiguousarray(np.tile(self.ctx_template, (n, 1)))
        raw = np.zeros((n, self.in_size), dtype=np.uint8)
        rs = np.dtype(self.real).itemsize
        inr = raw.view(self.real).reshape(n, self.in_size // rs)
        ini = raw.view(np.int32).reshape(n, self.in_size // 4)
        out = np.zeros((n, self.out_size // rs), dtype=self.real)
        return ctx, inr, ini, out

    def layout_vector(self) -> np.ndarray:
        """The offsets the kernel reads, in :data:`LAYOUT_KEYS` order."""
        return np.array([self.layout[k] for k in LAYOUT_KEYS], dtype=np.int64)


LAYOUT_KEYS = ("in_q", "in_omega", "in_q_sp", "in_dt", "in_rate_ff", "in_acc_ff",
               "in_torque_applied", "in_landed", "in_ff_mask", "in_use_applied", "out_torque",
               "out_torque_cmd", "out_d_hat")


class CCoreController:
    """The generated C core as a controller of the numpy simulation path
    (:func:`designer.sim.simulate.simulate`), for plants the kernel does not compile (the
    paper's Euler model): one context per flight, stepped through ctypes with what the PX4
    module gives it (attitude quaternion, body rates, set-point quaternion, dt), the reference
    filter on (``ff_mask`` 0) or the reference fed forward (7)."""

    def __init__(self, design: Design, n: int, ff_mask: int = 0,
                 precision: Precision = "f32") -> None:
        self.name = "ctsmbaadc_ff" if ff_mask else "ctsmbaadc"
        self.design, self.n, self.ff_mask = design, n, ff_mask
        self._q = quaternion_from_euler
        self.lib = lib = library(design, precision)
        self.ctrls = [CController(lib, precision, design.module.c_prefix) for _ in range(n)]
        for c in self.ctrls:
            code = c.init(params_vector(design))
            if code != OK:
                raise ValueError(f"{design.source}: the generated core refuses the design's "
                                 f"parameters: {c.status_name(code)}")
        self.torque_max = np.array(design.vehicle.torque_max)
        self.last: dict[str, np.ndarray] = {}

    def reset(self, meas) -> None:  # noqa: ANN001 - a designer.sim.plants.Measurement
        for c in self.ctrls:
            c.reset()

    def step(self, meas, ref, h: float) -> np.ndarray:  # noqa: ANN001
        q_sp = self._q(np.broadcast_to(ref.eta_d, meas.eta.shape))
        rate = np.broadcast_to(ref.eta_d_dot, meas.eta.shape)
        acc = np.broadcast_to(ref.eta_d_ddot, meas.eta.shape)
        torque, cmd, d_hat = (np.zeros((self.n, 3)) for _ in range(3))
        for i, c in enumerate(self.ctrls):
            out = c.step(meas.q[i], meas.omega[i], q_sp[i], h, ff_mask=self.ff_mask,
                         rate_ff=rate[i], acc_ff=acc[i])
            torque[i], cmd[i], d_hat[i] = out["torque"], out["torque_cmd"], out["d_hat"]
        self.last = {"d_hat": d_hat, "torque_cmd": cmd}
        return torque
