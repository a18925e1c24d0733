"""The generated C of every controller as the simulation's controllers.

What flies is generated C: the paper's core (``<prefix>_f32.c``, the PX4 module's) for
``ctsmbaadc`` and ``ctsmbaadc_ff``, and the core of each law of :mod:`designer.laws` behind the
front end every law shares (:mod:`designer.codegen.law_core`) for the rivals and PX4's cascade
(:data:`LAW_OF`: the simulator's name -> the law's) and for a user's law (a file or an
installed law the design names, :func:`design_law`, flown under its own name once registered
with :func:`designer.laws.register`; :func:`law_of` finds either).  :func:`library` and
:func:`law_library` render a core with the generator and compile it once per content (source,
header, flags) into a shared library kept in a cache folder; :class:`CStep` gives the compiled
kernel (:mod:`designer.sim.kernel`) the address of ``<prefix>_step``, the byte layouts of its
structs (the outputs by name) and one initialised context per flight, each from that flight's
parameter vector (per-flight gains: one ``P_init`` per distinct vector).  The kernel calls the
step from nopython code through :func:`call_step`, an intrinsic that calls a C function
pointer (so numba's cache of the kernel stays valid: the address is an argument, not a
constant).  :class:`CCoreController` is the same C stepped through ctypes for the numpy path
(:func:`designer.sim.simulate.simulate`, the paper's Euler plant).

A law's library is rendered with the bandwidth :data:`BUILD_OMEGA` in its ``P_params_default``
(the only part of the C that depends on the gains): every context is initialised with its own
vector through ``P_init``, as the PX4 module's parameters are, so one library serves every
gain set (the equal-effort rule flies hundreds) and the code flown is the generated code.
What is built from a law (graphs, library, steps) is cached on the :class:`Law` object, not
its name, so a user law registered again under the same name is built afresh.

The numpy classes (:class:`designer.reference.Reference`, :mod:`designer.sim.controllers`) are
*not* used here: they stay the independent oracles the tests hold this C to.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import tempfile
import threading
from collections.abc import Callable, Sequence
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
from designer.design import DEFAULT_LAW, Design
from designer.law import params_vector
from designer.laws import loading
from designer.laws.base import Law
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


def cached_library(sources: Sequence[str], name: str, build: Callable[[Path], Path]) -> Path:
    """The shared library ``name`` that ``build(scratch folder)`` compiles, cached in the
    cache's ``cstep`` folder by the hash of ``sources`` and the flags (built once in this
    process at a time; concurrent builds of one key in other processes are harmless)."""
    key = hashlib.sha256(("".join(sources) + SIM_OPT).encode()).hexdigest()[:20]
    out = folder("cstep") / key / name
    with _BUILD_LOCK:
        if out.exists():
            return out
        out.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
            os.replace(build(Path(tmp)), out)  # atomic: a concurrent build is harmless
    return out


def _compiled(header: str, source: str, base: str) -> Path:
    """The shared library of one generated translation unit (header and source)."""
    def build(tmp: Path) -> Path:
        (tmp / f"{base}.h").write_text(header)
        (tmp / f"{base}.c").write_text(source)
        opt, *extra = SIM_OPT.split()
        return compile_shared(tmp / f"{base}.c", tmp / f"lib{base}.so", opt=opt, extra=extra)
    return cached_library((header, source), f"lib{base}.so", build)


@cache
def library(design: Design, precision: Precision = "f32") -> Path:
    """Shared library of the design's generated core of the paper's law in ``precision``."""
    files = render_c(design)
    base = CConfig(precision, design.module.c_prefix).basename
    return _compiled(files[f"c/{base}.h"], files[f"c/{base}.c"], base)


def law_library(law: str | Law, design: Design, precision: Precision = "f32") -> Path:
    """Shared library of the generated core of the law ``law`` (a :class:`Law`, or the name
    of a built-in or registered one) for the design (its defaults at :data:`BUILD_OMEGA`)."""
    return _law_library(law if isinstance(law, Law) else laws.get(law), design, precision)


@cache
def _law_library(law: Law, design: Design, precision: Precision) -> Path:
    files = render_law_c(law, design, {"omega": BUILD_OMEGA})
    base = CConfig(precision, law_prefix(law, design)).basename
    return _compiled(files[f"c/{base}.h"], files[f"c/{base}.c"], base)


def law_of(controller: str) -> Law:
    """The law a controller's core is built from: a built-in one (:data:`LAW_OF`) or the user
    law registered under the controller's name (KeyError for the paper's core and the rest)."""
    if controller in LAW_OF:
        return laws.get(LAW_OF[controller])
    law = laws.USER_LAWS.get(controller)
    if law is None:
        raise KeyError(f"no law core for controller {controller!r} (choose from "
                       f"{', '.join(flown_names())})")
    return law


def flies(controller: str) -> bool:
    """Whether the simulator has a generated core for ``controller``: one of
    :data:`CONTROLLERS` or a registered user law."""
    return controller in CONTROLLERS or controller in laws.USER_LAWS


def flown_names() -> tuple[str, ...]:
    """Every controller the simulator can fly now: :data:`CONTROLLERS`, then the registered
    user laws."""
    return CONTROLLERS + tuple(n for n in laws.USER_LAWS if n not in CONTROLLERS)


def design_law(design: Design) -> Law | None:
    """The user law the design names (``design.law``: a .py file relative to the design's
    folder, or an installed law's name; :mod:`designer.laws.loading`), registered under its
    name so that the simulator flies it beside the built-in controllers (its core is
    :func:`core` of that name); None for the paper's law and the built-in ones.  The law
    registered already from the same file or entry point is reused (``designer simulate``
    registers the law it loaded), else the file is loaded (a LawError, a DesignError, when it
    cannot be).  A user law named as one of the simulator's own controllers (:data:`CONTROLLERS`:
    ``ctsmbaadc_ff``, ``px4``) is refused (ValueError)."""
    spec = design.law
    if spec == DEFAULT_LAW or spec in laws.LAWS:
        return None
    law = loading.registered(design)
    if law is None:
        law = loading.law_of(design)
        if law is None:
            return None
    if law.name in CONTROLLERS:
        raise ValueError(f"{design.source}: law {law.name!r}: the simulator has a controller of "
                         f"that name already ({', '.join(CONTROLLERS)}): give the law a name of "
                         "its own")
    return laws.register(law)


def needs_omega(controller: str, design: Design) -> bool:
    """Whether a controller's core needs a bandwidth from outside the law: its law's
    :meth:`Law.rule_rows` (a rival, or a user law with an ``omega`` row, whose omega the
    design's law section does not set)."""
    if controller in PAPER_FF:
        return False
    return bool(law_of(controller).rule_rows(design))


def param_vector(controller: str, design: Design,
                 omega: Sequence[float] | None = None) -> list[float]:
    """The core's parameter vector of one flight: the paper's (``params_vector``) or the
    law's behind the front end at bandwidth ``omega`` (3,)."""
    if controller in PAPER_FF:
        return params_vector(design)
    return _law_vector(law_of(controller), design, omega)


def _law_vector(law: Law, design: Design, omega: Sequence[float] | None) -> list[float]:
    given = {} if omega is None else {"omega": tuple(float(x) for x in omega)}
    return core_param_vector(law, design, given)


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
    law: Law | None = None  # the law of a law core (None: the paper's core)

    @property
    def outputs(self) -> tuple[str, ...]:
        return tuple(n for n, _, _ in self.layouts.outputs.blocks)

    def controller_context(self) -> CController:
        """A new ctypes context of the core (not initialised)."""
        return CController(self.lib, self.precision, self.prefix, self.layouts)


def core(controller: str, design: Design, precision: Precision = "f32") -> Core:
    """The compiled core the simulator flies for ``controller`` (:data:`CONTROLLERS` or a
    registered user law, :func:`flown_names`)."""
    return _core(controller, _law_or_none(controller), design, precision)


def _law_or_none(controller: str) -> Law | None:
    if controller in PAPER_FF:
        return None
    if not flies(controller):
        raise KeyError(f"no generated core for controller {controller!r} "
                       f"(choose from {', '.join(flown_names())})")
    return law_of(controller)


@cache
def _core(controller: str, law: Law | None, design: Design, precision: Precision) -> Core:
    if law is None:
        return Core(controller, design, precision, library(design, precision),
                    design.module.c_prefix, PAPER_LAYOUTS, PAPER_FF[controller])
    g = core_graphs(law, law.options_for(design, precision))
    return Core(controller, design, precision, _law_library(law, design, precision),
                law_prefix(law, design), CoreLayouts.of(g),
                LAW_FF, law)


def _init(ctrl: CController, vector: Sequence[float], core_: Core) -> None:
    code = ctrl.init(list(vector))
    if code != OK:
        raise ValueError(f"{core_.design.source}: the generated core of {core_.controller} "
                         f"refuses the parameters: {ctrl.status_name(code)}")


def _bytes(c: ctypes.Structure) -> np.ndarray:
    return np.frombuffer(ctypes.string_at(ctypes.addressof(c), ctypes.sizeof(c)),
                         dtype=np.uint8).copy()


def core_vector(core_: Core, omega: Sequence[float] | None = None) -> list[float]:
    """The parameter vector of a core's flight at bandwidth ``omega`` (3,) (see
    :func:`param_vector`), from the core's own law."""
    if core_.law is None:
        return params_vector(core_.design)
    return _law_vector(core_.law, core_.design, omega)


def flight_vectors(core_: Core, n: int, omega: np.ndarray | None) -> list[list[float]]:
    """Each flight's parameter vector: ``omega`` None or (3,) for one shared gain set, (n, 3)
    for a gain set per flight (computed once per distinct row)."""
    if omega is None or np.ndim(omega) == 1 or np.shape(omega)[0] == 1:
        w = None if omega is None else np.reshape(omega, (-1, 3))[0]
        return [core_vector(core_, w)] * n
    rows = np.broadcast_to(np.asarray(omega, dtype=float), (n, 3))
    memo: dict[tuple[float, ...], list[float]] = {}
    out = []
    for r in rows:
        key = tuple(float(x) for x in r)
        if key not in memo:
            memo[key] = core_vector(core_, key)
        out.append(memo[key])
    return out


def flight_contexts(core_: Core, n: int, omega: np.ndarray | None, template: np.ndarray,
                    context: Callable[[Sequence[float]], np.ndarray]) -> np.ndarray:
    """(n, bytes) initialised contexts: copies of ``template``, or per flight from ``omega``
    (n, 3), ``context(vector)`` once per distinct parameter vector (:func:`flight_vectors`)."""
    if omega is None or np.ndim(omega) == 1 or np.shape(omega)[0] == 1:
        return np.ascontiguousarray(np.tile(template, (n, 1)))
    memo: dict[tuple[float, ...], np.ndarray] = {}
    out = np.empty((n, template.size), dtype=np.uint8)
    for i, v in enumerate(flight_vectors(core_, n, omega)):
        key = tuple(v)
        if key not in memo:
            memo[key] = context(v)
        out[i] = memo[key]
    return out


def input_views(n: int, size: int, real: type) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A zero input struct of ``size`` bytes per flight, (n, ...) seen as reals, as int32 and
    as uint64 (each row padded to a multiple of 8 bytes: the kernel steps by the row)."""
    raw = np.zeros((n, -(-size // 8) * 8), dtype=np.uint8)
    return (raw.view(real).reshape(n, -1), raw.view(np.int32).reshape(n, -1),
            raw.view(np.uint64).reshape(n, -1))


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
        return _cstep(controller, _law_or_none(controller), design, precision, w)

    def _context(self, vector: Sequence[float]) -> np.ndarray:
        with self._lock:  # one ctypes context, shared by the threads of a Monte-Carlo
            _init(self._keep, vector, self.core)
            return _bytes(self._keep.ctx)

    def contexts(self, n: int, omega: np.ndarray | None = None) -> np.ndarray:
        """(n, bytes) initialised contexts (:func:`flight_contexts`)."""
        return flight_contexts(self.core, n, omega, self.ctx_template, self._context)

    def outputs(self, n: int) -> np.ndarray:
        """(n, outputs as reals), zero."""
        return np.zeros((n, self.out_size // np.dtype(self.real).itemsize), dtype=self.real)

    def buffers(self, n: int, omega: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(contexts (n, bytes), inputs as reals, the same inputs as int32, outputs as reals)
        for n flights; the contexts are initialised, the inputs zero (every option absent)."""
        inr, ini, _ = input_views(n, self.in_size, self.real)
        return self.contexts(n, omega), inr, ini, self.outputs(n)

    def layout_vector(self) -> np.ndarray:
        """The offsets the kernel reads, in :data:`LAYOUT_KEYS` order."""
        return np.array([self.layout[k] for k in LAYOUT_KEYS], dtype=np.int64)


@lru_cache(maxsize=64)
def _cstep(controller: str, law: Law | None, design: Design, precision: Precision,
           omega: tuple[float, ...] | None) -> CStep:
    c = _core(controller, law, design, precision)
    if omega is None and law is not None and law.rule_rows(design):
        raise ValueError(f"controller {controller!r}: its bandwidth omega is given from "
                         "outside the law (rival_omega; the equal-effort rule's: "
                         "designer.sim.rival_tuning.tuned_omega) unless the design's "
                         f"[{law.name}] section sets it")
    ctrl = c.controller_context()
    _init(ctrl, core_vector(c, omega), c)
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

    ``controller`` (:func:`flown_names`; default: the paper's core, the reference filter on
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
