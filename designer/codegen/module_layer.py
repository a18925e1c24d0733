"""The module layer: what the PX4 module decides about a core's inputs, as generated C.

``<core>_module.{h,c}`` (templates ``c/module.{h,c}.j2``) take one gyro sample's uORB fields
(timestamps in microseconds, the attitude, the body rates, the set-point with its
``yaw_sp_move_rate``, ``landed``, the allocator's ``unallocated_torque``) and build the
core's input: dt from the timestamps, the yaw feed-forward (the rate, and its slope as the
acceleration, held and clamped), the achieved torque for the observer, landed; then they step
the core.  The PX4 module (:mod:`designer.codegen.px4`), the simulator's PX4 feed
(:mod:`designer.sim.cstep`) and the tests call these same functions, so no decision about
the inputs lives in the C++ template alone.

One layer per core and precision; what it does depends on what the core reads
(:class:`LayerFeatures`).  :data:`INPUT_FIELDS` is the input struct's layout, for the
callers that fill it from Python (ctypes, the compiled simulator).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from designer.codegen.config import CConfig, Precision
from designer.codegen.render import environment, preamble

# |yaw_sp_move_rate| above which the yaw set-point moves (rad/s): as the module always did
YAW_RATE_MIN = 1e-4
# the allocator report's freshness: younger than 2 nominal periods + this (us)
ALLOCATOR_SLACK_US = 1000

# the fields of <core>_module_input in order: (name, kind, count); kind "u64", "real", "i32"
INPUT_FIELDS: tuple[tuple[str, str, int], ...] = (
    ("timestamp_sample", "u64", 1), ("setpoint_timestamp", "u64", 1),
    ("allocator_timestamp", "u64", 1), ("now", "u64", 1),
    ("q", "real", 4), ("omega", "real", 3), ("q_sp", "real", 4),
    ("yaw_sp_move_rate", "real", 1), ("unallocated_torque", "real", 3),
    ("landed", "i32", 1), ("reserved", "i32", 1),
)


@dataclass(frozen=True)
class LayerFeatures:
    """What the core reads, which switches parts of the layer."""

    yaw_ff: bool  # the core reads rate_ff on yaw: yaw_sp_move_rate is fed forward
    yaw_acc_ff: bool  # ... and acc_ff on yaw (J and torque_max rows give its clamp)
    applied: bool  # the core reads torque_applied/use_applied (the observer's input)


def layer_name(core: str) -> str:
    """``<core>_module``: the layer's symbol prefix and file base name."""
    return f"{core}_module"


def render_module_layer(core: str, precision: Precision, features: LayerFeatures, *,
                        source: str, digest: str, module_name: str) -> dict[str, str]:
    """``{"<core>_module.h": text, "<core>_module.c": text}`` for the core ``core``
    (e.g. ``ctsm_f32``) of ``precision``; ``module_name`` is the PX4 module it serves."""
    f32 = precision == "f32"
    ctx = {
        "P": core, "M": core.upper(), "real": "float" if f32 else "double",
        "f": features, "lit": CConfig(precision).literal, "yaw_rate_min": YAW_RATE_MIN,
        "bits_type": "uint32_t" if f32 else "uint64_t",
        "exp_mask": "0x7f800000u" if f32 else "0x7ff0000000000000u",
        "module_name": module_name,
        "preamble": preamble(source, digest, "/*").rstrip("\n"),
    }
    env = environment()
    base = layer_name(core)
    return {f"{base}.h": env.get_template("c/module.h.j2").render(ctx),
            f"{base}.c": env.get_template("c/module.c.j2").render(ctx)}


def with_layers(core_files: Mapping[str, str], features: LayerFeatures, *, source: str,
                digest: str, module_name: str) -> dict[str, str]:
    """``core_files`` (``{"c/<core>.h": ..., "c/<core>.c": ...}``) with each core's layer
    beside it (same folder, both precisions found there)."""
    out = dict(core_files)
    for path in core_files:
        folder, _, name = path.rpartition("/")
        for precision in ("f32", "f64"):
            if name.endswith(f"_{precision}.h"):
                core = name[:-2]
                layer = render_module_layer(core, precision, features, source=source,
                                            digest=digest, module_name=module_name)
                for fname, text in layer.items():
                    out[f"{folder}/{fname}" if folder else fname] = text
    return dict(sorted(out.items()))
