"""A plain PD attitude law, written once for designer (the worked example of docs/laws.md).

Per axis, with e = wrap(eta - eta_d) and r = eta' - eta_d' (the front end gives both):

    u = J (eta_d'' - f(eta') - kp e - kd r),   saturated at torque_max,

the model's gyroscopic term f (eq. 4) cancelled and the reference acceleration fed forward,
so that each axis is the linear e'' + kd e' + kp e = 0 while the torque is not saturated.
The gains come from the design file's section ``[pd]`` (``kp``, ``kd``), or else from one
bandwidth: kp = w^2, kd = 2 zeta w with w = 10 rad/s, zeta = 0.8.  No state.

Nothing here is designer's own code: the law states its parameters (one table: design key,
range, PX4 name), its outputs and its step against the back-end ops ``B`` (casadi for the C
core and the checks, sympy, numpy), and designer builds the rest from it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from designer.design import Design
from designer.law import Layout
from designer.laws.base import (
    INERTIA,
    TORQUE_MAX,
    TORQUE_OUTPUTS,
    Blocks,
    Law,
    axes_param,
    model_torque,
    tracking_errors,
)

BANDWIDTH, DAMPING = 10.0, 0.8  # rad/s, 1: the gains when the design file sets none

PARAMS = (
    axes_param("pd", "kp", "proportional gain kp per axis (1/s^2)", 1e-3, 1e5, "KP",
               "Proportional gain, {i}", "kp (1/s^2) of u = J (eta_d'' - f - kp e - kd e').", None,
               2),
    axes_param("pd", "kd", "derivative gain kd per axis (1/s)", 1e-3, 1e3, "KD",
               "Derivative gain, {i}", "kd of u = J (eta_d'' - f - kp e - kd e').", "1/s", 3),
    INERTIA,
    TORQUE_MAX,
)


def values(design: Design, given: Mapping[str, Sequence[float]]) -> dict[str, tuple]:
    """The gains of the rows the design file leaves out: one bandwidth for every axis."""
    return {"kp": (BANDWIDTH**2,) * 3, "kd": (2 * DAMPING * BANDWIDTH,) * 3}


def derive(B: Any, p: Blocks) -> Blocks:
    """Computed once per parameter set: the gyroscopic coefficients of f (eq. 4)."""
    J = p["J"]
    a = [(J[1] - J[2]) / J[0], (J[2] - J[0]) / J[1], (J[0] - J[1]) / J[2]]
    return {"kp": p["kp"], "kd": p["kd"], "J": J, "a": a, "torque_max": p["torque_max"]}


def step(B: Any, opts: dict, x: Blocks, sig: Blocks, h: Any, p: Blocks) -> tuple[Blocks, Blocks]:
    """One sample: (next state, outputs)."""
    e, r = tracking_errors(B, sig)
    acc = [-p["kp"][i] * e[i] - p["kd"][i] * r[i] for i in range(3)]
    u, u_sat = model_torque(B, acc, sig, p)
    return {}, {"torque": u_sat, "torque_cmd": u, "e": e}


def oracle(p: Blocks, x: Blocks, sig: Blocks, h: float) -> tuple[Blocks, Blocks]:
    """The same law in numpy, written apart from ``step`` (designer verify holds the C to it):
    every block an (n, size) array."""
    e = sig["eta"] - sig["eta_d"]
    e = (e + np.pi) % (2 * np.pi) - np.pi
    r = sig["eta_dot"] - sig["eta_d_dot"]
    J, w = p["J"], sig["eta_dot"]
    f = np.stack([(J[:, 1] - J[:, 2]) / J[:, 0] * w[:, 1] * w[:, 2],
                  (J[:, 2] - J[:, 0]) / J[:, 1] * w[:, 0] * w[:, 2],
                  (J[:, 0] - J[:, 1]) / J[:, 2] * w[:, 0] * w[:, 1]], axis=1)
    u = J * (sig["eta_d_ddot"] - f - p["kp"] * e - p["kd"] * r)
    tm = p["torque_max"]
    return {}, {"torque": np.clip(u, -tm, tm), "torque_cmd": u}


LAW = Law(
    name="pd",
    title="PD attitude law with model feed-forward",
    params=PARAMS,
    state=Layout(()),
    outputs=Layout(TORQUE_OUTPUTS + (("e", 3, "attitude error wrap(eta - eta_d) (rad)"),)),
    options=lambda design: {},
    init=lambda B, opts, sig: {},
    step=step,
    values=values,
    derive=derive,
    derived=Layout((("kp", 3, ""), ("kd", 3, ""), ("J", 3, ""),
                    ("a", 3, "gyroscopic coefficients of f"), ("torque_max", 3, ""))),
    px4_prefix="PDL",
    oracle=oracle,
)
