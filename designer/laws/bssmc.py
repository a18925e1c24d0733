"""BSSMC: backstepping sliding mode (paper ref. [10]; Bouabdallah and Siegwart 2005 style).

Per axis, with e = wrap(eta - eta_d), r = eta' - eta_d': z1 = e, z2 = r + c1 e (the linear
surface s = z2), a = -c1 r - z1 - c2 z2 - k sw, c1 = c2 = omega, applied as
u = J (a - f(eta') + eta_d''), saturated at torque_max.  ``bssmc``: sw = clamp(z2 / phi, -1, 1)
(a boundary layer of width phi); ``bssmc_sign``: sw = sign(z2), the textbook discontinuous
form.  No state.

Gains from the equal-effort rule (designer.sim.rival_tuning): omega per axis; k the
disturbance bound D = 0.25 torque_max / J; phi = D / 40 rad/s.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from designer.design import Design
from designer.law import Layout, gyroscopic_coefficients
from designer.laws.base import (
    INERTIA,
    SWITCH_BANDWIDTH,
    TORQUE_MAX,
    TORQUE_OUTPUTS,
    Blocks,
    Law,
    axes_param,
    disturbance_bound,
    model_torque,
    omega_of,
    omega_param,
    tracking_errors,
)
from designer.parameters import Param

_STATE = Layout(())
_OUTPUTS = Layout(TORQUE_OUTPUTS + (("s", 3, "sliding variable z2 = r + c1 e (rad/s)"),))


def _params(section: str, boundary: bool) -> tuple[Param, ...]:
    rows = [
        omega_param(section, "Bandwidth of the backstepping sliding mode law: c1 = c2 = omega "
                    "in z2 = e' + c1 e and a = -c1 e' - e - c2 z2 - k sw."),
        axes_param(section, "k", "switching gain k per axis (rad/s^2)", 1e-6, 1e6, "K",
                   "Switching gain k, {i}", "Gain k of the switching term k sw(z2), sized for "
                   "the disturbance bound 0.25 torque_max / J.", "rad/s^2", 4),
    ]
    if boundary:
        rows.append(axes_param(section, "phi", "boundary layer width phi per axis (rad/s)",
                               1e-9, 1e4, "PHI", "Boundary layer width phi, {i}",
                               "Width of the boundary layer sw = clamp(z2 / phi, -1, 1).",
                               "rad/s", 6))
    return tuple(rows) + (INERTIA, TORQUE_MAX)


def _derived(boundary: bool) -> Layout:
    rows = [("c", 3, "c1 = c2 = omega"), ("k", 3, "")]
    if boundary:
        rows.append(("phi", 3, ""))
    return Layout(tuple(rows) + (("J", 3, ""), ("a", 3, "gyroscopic coefficients of f"),
                                 ("torque_max", 3, "")))


def _derive(B: Any, p: Blocks) -> Blocks:
    out = {"c": p["omega"], "k": p["k"], "J": p["J"], "a": gyroscopic_coefficients(p["J"]),
           "torque_max": p["torque_max"]}
    if "phi" in p:
        out["phi"] = p["phi"]
    return out


def _init(B: Any, opts: dict[str, Any], sig: Blocks) -> Blocks:
    return {}


def _step(B: Any, opts: dict[str, Any], x: Blocks, sig: Blocks, h: Any,
          p: Blocks) -> tuple[Blocks, Blocks]:
    e, r = tracking_errors(B, sig)
    acc, s = [], []
    for i in range(3):
        c = p["c"][i]
        z2 = r[i] + c * e[i]
        if opts["boundary"]:
            q = z2 / p["phi"][i]
            sw = B.fmin(B.fmax(q, -1.0), 1.0)
        else:
            sw = B.sign(z2)
        acc.append(-c * r[i] - e[i] - c * z2 - p["k"][i] * sw)
        s.append(z2)
    u, u_sat = model_torque(B, acc, sig, p)
    return {}, {"torque": u_sat, "torque_cmd": u, "s": s}


def _values(section: str, boundary: bool) -> Any:
    def values(design: Design, given: Mapping[str, Sequence[float]]) -> dict[str, Sequence[float]]:
        dbar = disturbance_bound(design)
        out = {"omega": tuple(omega_of(section, given)), "k": tuple(dbar)}
        if boundary:
            out["phi"] = tuple(dbar / SWITCH_BANDWIDTH)
        return out
    return values


def _make(name: str, title: str, boundary: bool) -> Law:
    return Law(name=name, title=title, params=_params(name, boundary), state=_STATE,
               outputs=_OUTPUTS, options=lambda design: {"boundary": boundary}, init=_init,
               step=_step, values=_values(name, boundary), derive=_derive,
               derived=_derived(boundary))


BSSMC = _make("bssmc", "Backstepping sliding mode, boundary layer", True)
BSSMC_SIGN = _make("bssmc_sign", "Backstepping sliding mode, sign", False)
