"""The front end every generated core puts in front of a law: what the PX4 module gives it
(attitude and set-point quaternions, body rates, dt, optional reference rates and
accelerations) turned into the law's :data:`~designer.laws.base.SIGNALS`, and the guards
(dt clamp, gyro plausibility) that need parameters of their own.

One definition for every law written through :class:`~designer.laws.base.Law`: the C core
(:mod:`designer.codegen.law_core`), the simulator and ``designer verify`` all run the graphs
:func:`core_graphs` builds, so a law states only its control arithmetic.

Per sample, with the inputs of the C API (docs/c_api.md, "Any law"):

* eta = ZYX angles of q, eta' = W(eta) omega (cos pitch kept >= COS_PITCH_MIN, as the paper's
  law does), q and omega as given;
* eta_d = ZYX angles of q_sp; eta_d' = rate_ff and eta_d'' = acc_ff on the axes of ff_mask,
  0 on the others (no reference filter: a law that wants one owns it); q_d = q_sp;
* h = dt clamped to [dt_min, dt_max] (the C core reports EDT and re-initialises the state
  when dt was outside).

The core's parameters are the law's rows followed by the front end's (:data:`FRONT_END`,
torque_authority, gyro_max, dt_min, dt_max, from the one parameter table) unless the law
lists them itself; its derived vector is the law's followed by those four; its outputs the
law's followed by ``torque_norm`` = torque / torque_authority (what PX4's allocator takes).
A law with no state gets one unused real (C has no zero-length arrays).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca

from designer.backend import CasadiOps, clamp
from designer.design import Design
from designer.geometry import torque_authority
from designer.law import Layout, euler_rates_trig, quat_to_euler, quat_to_euler_trig
from designer.laws.base import Blocks, Law, flat
from designer.parameters import BY_NAME, Param

FRONT_END: tuple[Param, ...] = (BY_NAME["torque_authority"], BY_NAME["gyro_max"],
                                BY_NAME["dt_min"], BY_NAME["dt_max"])
FRONT_END_NAMES = tuple(p.name for p in FRONT_END)
# What the front end adds to the law's outputs: the torque as PX4's allocator takes it.
NORM_OUTPUT = ("torque_norm", 3, "torque / torque_authority (PX4 normalised torque)")

# The inputs of the core's step graph, in order (the C API's input struct, less what only
# the paper's law reads).
STEP_INPUTS = ("x", "q", "omega", "q_sp", "dt", "ff_mask", "rate_ff", "acc_ff", "derived")
INIT_INPUTS = ("q", "omega", "q_sp", "ff_mask", "rate_ff", "acc_ff")
_NO_STATE = Layout((("unused", 1, "the law has no state (C has no zero-length array)"),))


def core_params(law: Law) -> tuple[Param, ...]:
    """The core's parameter rows: the law's, then the front end's it does not list (the
    torque authority's ">= torque_max" only where the law has a torque_max row)."""
    own = {p.name for p in law.params}
    rows = [p for p in FRONT_END if p.name not in own]
    if "torque_max" not in own:
        rows = [replace(p, extra="", why="") if p.name == "torque_authority" else p
                for p in rows]
    return law.params + tuple(rows)


def core_outputs(law: Law) -> Layout:
    """The law's outputs, then torque_norm (unless the law gives it)."""
    names = {n for n, _, _ in law.outputs.blocks}
    return law.outputs if NORM_OUTPUT[0] in names else Layout(law.outputs.blocks
                                                               + (NORM_OUTPUT,))


def core_param_layout(law: Law) -> Layout:
    return Layout(tuple((p.name, p.size, p.doc) for p in core_params(law)))


def core_derived_layout(law: Law) -> Layout:
    """The law's derived blocks, then the front end's (torque_authority, gyro_max, dt_min,
    dt_max)."""
    blocks = law.derived_layout.blocks
    clash = [n for n, _, _ in blocks if n in FRONT_END_NAMES]
    if clash and law.derive is not None:
        raise ValueError(f"{law.name}: derived blocks {clash} are the front end's names")
    if law.derive is None:  # the law reads its parameters: the front end's may be among them
        blocks = tuple(b for b in blocks if b[0] not in FRONT_END_NAMES)
    return Layout(blocks + tuple((p.name, p.size, p.doc) for p in FRONT_END))


def core_state_layout(law: Law) -> Layout:
    return law.state if law.state.size > 0 else _NO_STATE


def core_param_vector(law: Law, design: Design,
                      given: Mapping[str, Sequence[float]] | None = None) -> list[float]:
    """The core's parameter vector of a design: the law's, then the front end's."""
    own = {p.name for p in law.params}
    out = law.param_vector(design, given)
    for p in FRONT_END:
        if p.name not in own:
            vals = p.value(design) if p.value is not None else torque_authority(design.vehicle)
            out += [float(v) for v in vals]
    return out


@dataclass(frozen=True)
class CoreGraphs:
    """casadi Functions of a law behind the front end: what a generated core prints."""

    law: Law
    params: Layout
    derived: Layout
    state: Layout
    outputs: Layout
    derive: ca.Function  # (params) -> (derived)
    init: ca.Function  # (q, omega, q_sp, ff_mask, rate_ff, acc_ff) -> (x)
    # (x, q, omega, q_sp, dt, ff_mask, rate_ff, acc_ff, derived) -> (x_next, outputs)
    step: ca.Function


def _vec(sym: Any, n: int) -> list[Any]:
    return [sym[i] for i in range(n)]


def signals(B: Any, q: list[Any], omega: list[Any], q_sp: list[Any], ff_mask: list[Any],
            rate_ff: list[Any], acc_ff: list[Any]) -> Blocks:
    """The law's SIGNALS from the core's inputs (see the module docstring)."""
    eta, trig = quat_to_euler_trig(B, q, shared_reciprocal=False)
    return {
        "eta": eta,
        "eta_dot": euler_rates_trig(B, trig, omega, shared_reciprocal=False),
        "q": list(q),
        "omega": list(omega),
        "eta_d": quat_to_euler(B, q_sp),
        "eta_d_dot": [ff_mask[i] * rate_ff[i] for i in range(3)],
        "eta_d_ddot": [ff_mask[i] * acc_ff[i] for i in range(3)],
        "q_d": list(q_sp),
    }


def core_graphs(law: Law, opts: dict[str, Any]) -> CoreGraphs:
    """The law behind the front end as casadi Functions over the C API's inputs."""
    B = CasadiOps
    params, derived, state = core_param_layout(law), core_derived_layout(law), \
        core_state_layout(law)
    pv = ca.SX.sym("params", params.size)
    pb = params.split(pv)
    law_p = {n: pb[n] for n, _, _ in law.param_layout.blocks}
    if law.derive is not None:
        der = law.derive(B, law_p)
    else:
        der = {n: law_p[n] for n, _, _ in law.derived_layout.blocks}
    der = {**der, **{n: pb[n] for n in FRONT_END_NAMES}}
    f_derive = ca.Function("derive", [pv], [flat(derived, der)], ["params"], ["derived"])

    q, om, qsp = ca.SX.sym("q", 4), ca.SX.sym("omega", 3), ca.SX.sym("q_sp", 4)
    ffm, rff, aff = (ca.SX.sym(n, 3) for n in ("ff_mask", "rate_ff", "acc_ff"))
    sig = signals(B, _vec(q, 4), _vec(om, 3), _vec(qsp, 4), _vec(ffm, 3), _vec(rff, 3),
                  _vec(aff, 3))
    x0 = law.init(B, opts, sig) if law.state.size > 0 else {"unused": [ca.SX(0)]}
    f_init = ca.Function("init", [q, om, qsp, ffm, rff, aff], [flat(state, x0)],
                         list(INIT_INPUTS), ["x"])

    xv, dt, dv = ca.SX.sym("x", state.size), ca.SX.sym("dt"), ca.SX.sym("derived", derived.size)
    p = derived.split(dv)
    h = clamp(B, dt, p["dt_min"][0], p["dt_max"][0])
    xs = law.state.split(xv) if law.state.size > 0 else {}
    # every block of the law's own derived layout is in the core's (a front-end row the law
    # lists among its parameters moved to the end, by the same name)
    nxt, out = law.step(B, opts, xs, sig, h, {n: p[n] for n, _, _ in law.derived_layout.blocks})
    if law.state.size == 0:
        nxt = {"unused": [xv[0]]}
    outputs = core_outputs(law)
    if NORM_OUTPUT[0] not in out:
        out = {**out, NORM_OUTPUT[0]: [out["torque"][i] / p["torque_authority"][i]
                                       for i in range(3)]}
    f_step = ca.Function("step", [xv, q, om, qsp, dt, ffm, rff, aff, dv],
                         [flat(state, nxt), flat(outputs, out)],
                         list(STEP_INPUTS), ["x_next", "outputs"])
    return CoreGraphs(law, params, derived, state, outputs, f_derive, f_init, f_step)
