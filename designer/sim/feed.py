"""The PX4 feed: the simulated controller's inputs made as PX4's module makes them.

With ``PlantConfig.feed = "px4"`` the compiled loop (:mod:`designer.sim.kernel`) does not fill
the core's input itself: it gives the core's generated **module layer**
(``<core>_module_step``, :mod:`designer.codegen.module_layer`, the functions the PX4 module
calls) one gyro sample's uORB fields, as the module passes them:

* ``timestamp_sample`` in microseconds, the nominal period plus ``dt_jitter_us`` of Gaussian
  jitter per sample (its own random stream: the plant's noise is unchanged), so the layer
  measures dt as in flight;
* the set-point (``q_d`` and ``yaw_sp_move_rate``, the reference's yaw rate) published at
  ``setpoint_rate_hz`` and held in between, with its own timestamp, as offboard set-points
  or the flight tasks give them; no roll or pitch rate is fed forward (PX4 has none);
* the allocator's report of the previous sample: ``unallocated_torque`` = the published
  torque minus what the clipped motor commands make, in PX4's normalised units;
* ``landed`` from the scenario's landed samples (the mission's ground phases), else 0;
* lost gyro samples at ``dt_gap_rate`` (:func:`gaps`): no step on such a sample (the torque of
  the previous one held, as when PX4's WorkItem does not run), so the next step measures two
  periods or more, and the allocator's report is that of the last published torque.

:class:`LayerStep` is :class:`designer.sim.cstep.CStep`'s counterpart: the library of the core
and its layer in one translation unit, the address of ``<core>_module_step``, one initialised
``<core>_module`` per flight, and the offsets of the input fields the loop writes.
"""

from __future__ import annotations

import ctypes
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path, PurePath

import numpy as np

from designer.codegen.c_core import render_c
from designer.codegen.config import CConfig, Precision
from designer.codegen.law_core import render_law_c
from designer.codegen.module_layer import INPUT_FIELDS, with_layers
from designer.codegen.px4 import law_features, law_module_names, layer_features, paper_features
from designer.design import Design
from designer.layer_build import CModule, layer_library
from designer.sim.cstep import (
    BUILD_OMEGA,
    SIM_OPT,
    CStep,
    cached_library,
    core_vector,
    flight_contexts,
    input_views,
)

FEEDS = ("paper", "px4")
START_US = 1_000_000  # the first sample's timestamp (0 means "none" to the layer)
# the fields the loop writes, in this order (LayerStep.layout_vector)
LAYOUT_KEYS = ("timestamp_sample", "setpoint_timestamp", "allocator_timestamp", "now", "q",
               "omega", "q_sp", "yaw_sp_move_rate", "unallocated_torque", "landed")


def _sources(step: CStep, design: Design) -> dict[str, str]:
    """``{"c/<core>.h": ..., "c/<core>_module.c": ...}``: the core the step flies and its
    module layer, rendered as ``designer generate`` renders them (the module's copy)."""
    core_ = step.core
    base = CConfig(step.precision, core_.prefix).basename
    if core_.law is None:
        files = render_c(design)
        feats = layer_features(paper_features())
        module = design.module.name
    else:
        files = render_law_c(core_.law, design, {"omega": BUILD_OMEGA})
        feats = layer_features(law_features(core_.law, design))
        module = law_module_names(core_.law, design).module
    return with_layers({k: v for k, v in files.items() if PurePath(k).stem == base}, feats,
                       source="<simulation>", digest=design.digest(), module_name=module)


def _library(step: CStep, design: Design) -> Path:
    """The core and its module layer in one shared library, cached by content."""
    base = CConfig(step.precision, step.core.prefix).basename
    files = _sources(step, design)
    return cached_library(tuple(files.values()), f"lib{base}_module.so",
                          lambda tmp: layer_library(files, base, tmp, SIM_OPT.split()[0]))


def _module(lib: Path, step: CStep, design: Design, vector: Sequence[float]) -> CModule:
    """A ``<core>_module`` of ``lib`` initialised with ``vector`` (ValueError if refused)."""
    m = CModule(lib, step.precision, CConfig(step.precision, step.core.prefix).basename,
                design.dt, design.loop.stale_timeout, vector, step.core.layouts)
    if m.last_status != 0:
        raise ValueError(f"the module layer of {step.core.controller} refuses the "
                         f"parameters (status {m.last_status})")
    return m


@dataclass
class LayerStep:
    """A compiled core with its module layer for the kernel's PX4 feed."""

    step: CStep
    design: Design
    lib: Path
    address: int
    ctx_template: np.ndarray
    in_size: int
    layout: dict[str, int]
    _keep: CModule
    _lock: threading.Lock = field(default_factory=threading.Lock)

    @classmethod
    def of(cls, design: Design, precision: Precision = "f32", controller: str = "ctsmbaadc",
           omega: Sequence[float] | None = None) -> LayerStep:
        """The layer over the core :meth:`designer.sim.cstep.CStep.of` gives for the same
        arguments, built once per (controller, design, precision, gains) in this process."""
        w = None if omega is None else tuple(float(x) for x in np.reshape(omega, (-1, 3))[0])
        return _layer_step(design, precision, controller, w)

    def _context(self, vector: Sequence[float]) -> np.ndarray:
        with self._lock:
            return np.frombuffer(bytes(_module(self.lib, self.step, self.design, vector).m),
                                 dtype=np.uint8).copy()

    def buffers(self, n: int, omega: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(module contexts (n, bytes), the input as reals, as int32, as uint64): one
        initialised ``<core>_module`` per flight (its own gains where ``omega`` is (n, 3))."""
        ctx = flight_contexts(self.step.core, n, omega, self.ctx_template, self._context)
        return (ctx, *input_views(n, self.in_size, self.step.real))

    def layout_vector(self) -> np.ndarray:
        return np.array([self.layout[k] for k in LAYOUT_KEYS], dtype=np.int64)


@lru_cache(maxsize=32)
def _layer_step(design: Design, precision: Precision, controller: str,
                omega: tuple[float, ...] | None) -> LayerStep:
    step = CStep.of(design, precision, controller, omega)
    lib = _library(step, design)
    m = _module(lib, step, design, core_vector(step.core, omega))
    rs = np.dtype(step.real).itemsize
    sizes = {"u64": 8, "real": rs, "i32": 4}
    # offsets in elements of each field's own type, from the ctypes mirror of the header
    layout = {name: getattr(m.Input, name).offset // sizes[kind]
              for name, kind, _ in INPUT_FIELDS}
    return LayerStep(step, design, lib, int(m.step_address),
                     np.frombuffer(bytes(m.m), dtype=np.uint8).copy(), ctypes.sizeof(m.Input),
                     layout, m)


def timeline(design: Design, k: int, jitter_us: float, setpoint_rate_hz: float,
             seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(timestamp_sample (K,) uint64 in us, the sample index of the set-point in force (K,)):
    the nominal period with Gaussian jitter, set-points every round(rate_hz / setpoint_rate)
    samples."""
    if not setpoint_rate_hz > 0.0:
        raise ValueError(f"setpoint_rate_hz = {setpoint_rate_hz!r}: must be > 0")
    if not jitter_us >= 0.0:
        raise ValueError(f"dt_jitter_us = {jitter_us!r}: must be >= 0")
    period = design.dt * 1e6
    t = START_US + np.rint(np.arange(k) * period)
    if jitter_us > 0.0:
        rng = np.random.default_rng([seed, 0x5EED])
        t = t + np.clip(np.rint(rng.normal(0.0, jitter_us, k)), -0.45 * period, 0.45 * period)
    every = max(1, int(round(design.loop.rate_hz / setpoint_rate_hz)))
    idx = np.arange(k)
    return t.astype(np.uint64), (idx - idx % every).astype(np.int64)


def gaps(k: int, rate: float, seed: int) -> np.ndarray:
    """(K,) bool: the gyro samples lost, each with probability ``rate`` (never the first)."""
    if not 0.0 <= rate < 0.5:
        raise ValueError(f"dt_gap_rate = {rate!r}: must be in [0, 0.5)")
    out = np.zeros(k, dtype=bool)
    if rate > 0.0 and k > 1:
        out[1:] = np.random.default_rng([seed, 0x6A95]).random(k - 1) < rate
    return out


def report_times(ts: np.ndarray, lost: np.ndarray) -> np.ndarray:
    """(K,) uint64: at each sample, the timestamp of the last earlier sample that published a
    torque (the allocator's report of it), 0 before the first."""
    idx = np.arange(ts.size)
    last = np.where(~lost, idx, -1)
    prev = np.maximum.accumulate(np.concatenate([[-1], last[:-1]]))
    return np.where(prev >= 0, ts[np.maximum(prev, 0)], 0).astype(np.uint64)


def px4_feed(feed: str) -> bool:
    """Whether ``PlantConfig.feed`` is the PX4 feed (ValueError for an unknown feed)."""
    if feed not in FEEDS:
        raise ValueError(f"feed = {feed!r}: must be one of {', '.join(FEEDS)}")
    return feed == "px4"
