"""The generated C of every controller as the simulation's controllers.

What flies is generated C: the paper's core (``<prefix>_f32.c``, the PX4 module's) for
``ctsmbaadc`` and ``ctsmbaadc_ff``, and the core of each law of :mod:`designer.laws` behind the
front end every law shares (:mod:`designer.codegen.law_core`) for the rivals and PX4's cascade
(:data:`LAW_OF`: the simulator's name -> the law's).  :func:`library` and :func:`law_library`
render a core with the generator and compile it once per content (source, header, flags) into
a shared library kept in a cache folder; :class:`CStep` gives the compiled kernel
(:mod:`designer.sim.kernel`) the address of ``<prefix>_step``, the byte layouts of its structs
(the outputs by name) and one initialised context per flight, each from that flight's
parameter vector (per-flight gains: one ``P_init`` per distinct vector).  The kernel calls the
step from nopython code through :func:`call_step`, an intrinsic that calls a C function
pointer (so numba's cache of the kernel stays valid: the address is an argument, not a
constant).  :class:`CCoreController` is the same C stepped through ctypes for the numpy path
(:func:`designer.sim.simulate.simulate`, the paper's Euler plant).

A law's library is rendered with the bandwidth :data:`BUILD_OMEGA` in its ``P_params_default``
(the only part of the C that depends on the gains): every context is initialised with its own
vector through ``P_init``, as the PX4 module's parameters are, so one library serves every
gain set (the equal-effort rule flies hundreds) and the code flown is the generated code.

The numpy classes (:class:`designer.reference.Reference`, :mod:`designer.sim.controllers`) are
*not* used here: they stay the independent oracles the tests hold this C to.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import tempfile
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cache, lru_cache
from pathlib import Path

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from designer import laws
from designer.attitude import quaternion_from_euler
from designer.build import OK, PAPER_LAYOUTS, CController, CoreLayouts, compile_shared, structures
from designer.cache import folder
from designer.codegen.c_core import render_c
from designer.codegen.config import CConfig, Precision
from designer.codegen.law_core import law_prefix, render_law_c
from designer.design import Design
from designer.law import params_vector
from designer.laws.frontend import core_graphs, core_param_vector

SIM_OPT = "-O2"  # the library is built with the project's strict flags and this level
# the paper's core and its ff_mask: the set-point filter, or the reference fed forward
PAPER_FF = {"ctsmbaadc": 0, "ctsmbaadc_ff": 7}
# the simulator's controllers flown as a law's core (designer.laws), by the law's name
LAW_OF = {"bssmc": "bssmc", "bssmc_sign": "bssmc_sign", "tc": "tc", "tc_explicit": "tc_explicit",
          "anftsmc": "anftsmc", "px4": "px4_cascade"}
CONTROLLERS = tuple(PAPER_FF) + tuple(LAW_OF)
# the laws get the scenario's exact reference rate and acceleration on every axis (what the
# numpy rivals are given, and PX4's cascade its body-rate feed-forward from)
LAW_FF = 7
BUILD_OMEGA = (1.0, 1.0, 1.0)  # rad/s: the bandwidth in a law library's P_params_default
_BUILD_LOCK = threading.Lock()  # one compile of a library at a time in this process


def _compiled(header: str, source: str, base: str) -> Path:
    """The shared library of one generated translation unit, cached by the hash of its
    header, source and flags (built once; concurrent builds of one key are harmless)."""
    key = hashlib.sha256((header + source + SIM_OPT).encode()).hexdigest()[:20]
    out = folder("cstep") / key / f"lib{base}.so"
    with _BUILD_LOCK:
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


@cache
def library(design: Design, precision: Precision = "f32") -> Path:
    """Shared library of the design's generated core of the paper's law in ``precision``."""
    files = render_c(design)
    base = CConfig(precision, design.module.c_prefix).basename
    return _compiled(files[f"c/{base}.h"], files[f"c/{base}.c"], base)


@cache
def law_library(law_name: str, design: Design, precision: Precision = "f32") -> Path:
    """Shared library of the generated core of the registered law ``law_name`` for the design
    (its defaults at :data:`BUILD_OMEGA`)."""
    law = laws.get(law_name)
    files = render_law_c(law, design, {"omega": BUILD_OMEGA})
    base = CConfig(precision, law_prefix(law, design)).basename
    return _compiled(files[f"c/{base}.h"], files[f"c/{base}.c"], base)


def needs_omega(controller: str, design: Design) -> bool:
    """Whether a controller's core needs the equal-effort rule's bandwidth (a rival whose
    omega the design's law section does not set)."""
    if controller not in LAW_OF:
        return False
    law = laws.get(LAW_OF[controller])
    return (any(p.name == "omega" and p.value is None for p in law.params)
            and "omega" not in law.design_values(design))


def param_vector(controller: str, design: Design,
                 omega: Sequence[float] | None = None) -> list[float]:
    """The core's parameter vector of one flight: the paper's (``params_vector``) or the
    law's behind the front end at bandwidth ``omega`` (3,)."""
    if controller in PAPER_FF:
        return params_vector(design)
    given = {} if omega is None else {"omega": tuple(float(x) for x in omega)}
    return core_param_vector(laws.get(LAW_OF[controller]), design, given)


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


@dataclass(frozen=True)
class Core:
    """A compiled core of one controller, design and precision: library, C prefix, struct
    layouts and the outputs it has."""

    controller: str
    design: Design
    precision: Precision
    lib: Path
    prefix: str
    layouts: CoreLayouts
    ff_mask: int

    @property
    def outputs(self) -> tuple[str, ...]:
        return tuple(n for n, _, _ in self.layouts.outputs.blocks)

    def controller_context(self) -> CController:
        """A new ctypes context of the core (not initialised)."""
        return CController(self.lib, self.precision, self.prefix, self.layouts)


@cache
def core(controller: str, design: Design, precision: Precision = "f32") -> Core:
    """The compiled core the simulator flies for ``controller`` (:data:`CONTROLLERS`)."""
    if controller in PAPER_FF:
        return Core(controller, design, precision, library(design, precision),
                    design.module.c_prefix, PAPER_LAYOUTS, PAPER_FF[controller])
    if controller not in LAW_OF:
        raise KeyError(f"no generated core for controller {controller!r} "
                       f"(choose from {', '.join(CONTROLLERS)})")
    law = laws.get(LAW_OF[controller])
    g = core_graphs(law, law.options(design))
    return Core(controller, design, precision, law_library(law.name, design, precision),
                law_prefix(law, design), CoreLayouts(g.params, g.state, g.derived, g.outputs),
                LAW_FF)


def _init(ctrl: CController, vector: Sequence[float], core_: Core) -> None:
    code = ctrl.init(list(vector))
    if code != OK:
        raise ValueError(f"{core_.design.source}: the generated core of {core_.controller} "
                         f"refuses the parameters: {ctrl.status_name(code)}")


def _bytes(c: ctypes.Structure) -> np.ndarray:
    return np.frombuffer(ctypes.string_at(ctypes.addressof(c), ctypes.sizeof(c)),
                         dtype=np.uint8).copy()


def flight_vectors(core_: Core, n: int, omega: np.ndarray | None) -> list[list[float]]:
    """Each flight's parameter vector: ``omega`` None or (3,) for one shared gain set, (n, 3)
    for a gain set per flight (computed once per distinct row)."""
    if omega is None or np.ndim(omega) == 1 or np.shape(omega)[0] == 1:
        w = None if omega is None else np.reshape(omega, (-1, 3))[0]
        return [param_vector(core_.controller, core_.design, w)] * n
    rows = np.broadcast_to(np.asarray(omega, dtype=float), (n, 3))
    memo: dict[tuple[float, ...], list[float]] = {}
    out = []
    for r in rows:
        key = tuple(float(x) for x in r)
        if key not in memo:
            memo[key] = param_vector(core_.controller, core_.design, key)
        out.append(memo[key])
    return out


@dataclass
class CStep:
    """A compiled core and its struct layouts for the kernel.

    ``ctx_template`` holds the bytes of a context after ``<prefix>_init`` with the given
    gains' parameters; :meth:`buffers` gives one context per flight (from its own vector when
    the gains are per flight).  Offsets are in elements of the real type (``in_*``,
    ``out_*``; ``out_d_hat`` -1 when the core has no such output) or of int32
    (``in_landed`` ...)."""

    precision: Precision
    lib: Path
    address: int
    real: type
    ctx_template: np.ndarray
    in_size: int
    out_size: int
    layout: dict[str, int]
    core: Core
    _keep: CController
    _lock: threading.Lock = field(default_factory=threading.Lock)

    @property
    def ff_mask(self) -> int:
        return self.core.ff_mask

    @classmethod
    def of(cls, design: Design, precision: Precision = "f32", controller: str = "ctsmbaadc",
           omega: Sequence[float] | None = None) -> CStep:
        """The step of ``controller`` with the gains of bandwidth ``omega`` (3,) (a rival's,
        required where :func:`needs_omega`), built once per (controller, design, precision,
        gains) in this process."""
        w = None if omega is None else tuple(float(x) for x in np.reshape(omega, (-1, 3))[0])
        return _cstep(controller, design, precision, w)

    def _context(self, vector: Sequence[float]) -> np.ndarray:
        with self._lock:  # one ctypes context, shared by the threads of a Monte-Carlo
            _init(self._keep, vector, self.core)
            return _bytes(self._keep.ctx)

    def contexts(self, n: int, omega: np.ndarray | None = None) -> np.ndarray:
        """(n, bytes) initialised contexts: copies of the template, or per flight from
        ``omega`` (n, 3)."""
        if omega is None or np.ndim(omega) == 1 or np.shape(omega)[0] == 1:
            return np.ascontiguousarray(np.tile(self.ctx_template, (n, 1)))
        vecs = flight_vectors(self.core, n, omega)
        memo: dict[tuple[float, ...], np.ndarray] = {}
        out = np.empty((n, self.ctx_template.size), dtype=np.uint8)
        for i, v in enumerate(vecs):
            key = tuple(v)
            if key not in memo:
                memo[key] = self._context(v)
            out[i] = memo[key]
        return out

    def buffers(self, n: int, omega: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(contexts (n, bytes), inputs as reals, the same inputs as int32, outputs as reals)
        for n flights; the contexts are initialised, the inputs zero (every option absent)."""
        ctx = self.contexts(n, omega)
        raw = np.zeros((n, self.in_size), dtype=np.uint8)
        rs = np.dtype(self.real).itemsize
        inr = raw.view(self.real).reshape(n, self.in_size // rs)
        ini = raw.view(np.int32).reshape(n, self.in_size // 4)
        out = np.zeros((n, self.out_size // rs), dtype=self.real)
        return ctx, inr, ini, out

    def layout_vector(self) -> np.ndarray:
        """The offsets the kernel reads, in :data:`LAYOUT_KEYS` order."""
        return np.array([self.layout[k] for k in LAYOUT_KEYS], dtype=np.int64)


@lru_cache(maxsize=64)
def _cstep(controller: str, design: Design, precision: Precision,
           omega: tuple[float, ...] | None) -> CStep:
    c = core(controller, design, precision)
    if omega is None and needs_omega(controller, design):
        raise ValueError(f"controller {controller!r}: a rival flies the gains it is given "
                         "(rival_omega; the equal-effort rule's: "
                         "designer.sim.rival_tuning.tuned_omega)")
    ctrl = c.controller_context()
    _init(ctrl, param_vector(controller, design, omega), c)
    s = structures(precision, c.layouts)
    real = np.float32 if precision == "f32" else np.float64
    rs = np.dtype(real).itemsize
    In, Out = s.Input, s.Output
    layout = {f"in_{n}": getattr(In, n).offset // rs
              for n in ("q", "omega", "q_sp", "dt", "rate_ff", "acc_ff", "torque_applied")}
    layout |= {f"in_{n}": getattr(In, n).offset // 4
               for n in ("landed", "ff_mask", "use_applied")}
    outs = c.outputs
    for n in ("torque", "torque_cmd", "d_hat"):
        name = n if n in outs else ("torque" if n == "torque_cmd" else None)
        layout[f"out_{n}"] = getattr(Out, name).offset // rs if name else -1
    tmpl = _bytes(ctrl.ctx)
    address = ctypes.cast(ctrl._step, ctypes.c_void_p).value
    assert ctypes.sizeof(In) % rs == 0 and ctypes.sizeof(Out) % rs == 0
    return CStep(precision, c.lib, int(address), real, tmpl, ctypes.sizeof(In),
                 ctypes.sizeof(Out), layout, c, ctrl)


LAYOUT_KEYS = ("in_q", "in_omega", "in_q_sp", "in_dt", "in_rate_ff", "in_acc_ff",
               "in_torque_applied", "in_landed", "in_ff_mask", "in_use_applied", "out_torque",
               "out_torque_cmd", "out_d_hat")


class CCoreController:
    """A generated C core as a controller of the numpy simulation path
    (:func:`designer.sim.simulate.simulate`), for plants the kernel does not compile (the
    paper's Euler model): one context per flight, stepped through ctypes with what the PX4
    module gives it (attitude quaternion, body rates, set-point quaternion, dt, and the
    reference's rate and acceleration on the axes of the core's ff_mask).

    ``controller`` (:data:`CONTROLLERS`; default: the paper's core, the reference filter on
    with ``ff_mask`` 0 or the reference fed forward with 7) and, for a rival, its bandwidth
    ``omega`` ((3,) or (n, 3): per flight)."""

    def __init__(self, design: Design, n: int, ff_mask: int = 0,
                 precision: Precision = "f32", controller: str | None = None,
                 omega: np.ndarray | None = None) -> None:
        if controller is None:
            controller = "ctsmbaadc_ff" if ff_mask else "ctsmbaadc"
        self.name = controller
        self.design, self.n = design, n
        step = CStep.of(design, precision, controller,
                        None if omega is None else np.reshape(omega, (-1, 3))[0])
        self.core = step.core
        self.ff_mask = self.core.ff_mask
        self.lib = self.core.lib
        self._q = quaternion_from_euler
        self.ctrls = [self.core.controller_context() for _ in range(n)]
        for c, v in zip(self.ctrls, flight_vectors(self.core, n, omega), strict=True):
            _init(c, v, self.core)
        self.torque_max = np.array(design.vehicle.torque_max)
        self.last: dict[str, np.ndarray] = {}

    def reset(self, meas) -> None:  # noqa: ANN001 - a designer.sim.plants.Measurement
        for c in self.ctrls:
            c.reset()

    def step(self, meas, ref, h: float) -> np.ndarray:  # noqa: ANN001
        q_sp = self._q(np.broadcast_to(ref.eta_d, meas.eta.shape))
        rate = np.broadcast_to(ref.eta_d_dot, meas.eta.shape)
        acc = np.broadcast_to(ref.eta_d_ddot, meas.eta.shape)
        outs = self.core.outputs
        names = [x for x in ("torque", "torque_cmd", "d_hat") if x in outs]
        got = {x: np.zeros((self.n, 3)) for x in names}
        for i, c in enumerate(self.ctrls):
            out = c.step(meas.q[i], meas.omega[i], q_sp[i], h, ff_mask=self.ff_mask,
                         rate_ff=rate[i], acc_ff=acc[i])
            for x in names:
                got[x][i] = out[x]
        self.last = {x: got[x] for x in names if x != "torque"}
        self.last.setdefault("torque_cmd", got["torque"])
        return got["torque"]
