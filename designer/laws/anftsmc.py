"""ANFTSMC: adaptive nonsingular fast terminal sliding mode with tanh (paper ref. [12]).

Per axis, with e = wrap(eta - eta_d), r = eta' - eta_d':

    s = e + a1 sig^g1(e) + a2 sig^g2(r),  1 < g2 < 2, g1 > g2 (g1 = 2, g2 = 1.5, a1 = 1),
    a = -(1 + a1 g1 |e|^(g1-1)) sig^(2-g2)(r) / (a2 g2) - ks s - K tanh(s / eps),
    K' = beta |s|, K clamped to [0, k_max],

a2 = omega^-g2, ks = omega^2, applied as u = J (a - f(eta') + eta_d''), saturated at
torque_max; K steps by explicit Euler after the torque.  Gains from the equal-effort rule
(designer.sim.rival_tuning): omega per axis; k_max the disturbance bound D = 0.25
torque_max / J; eps = D / 40^2 (the tanh layer's small-signal stiffness D / eps = 40^2 on s);
beta = D / (1 deg) (K reaches D in 1 s at |s| = 1 deg).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from designer.design import Design
from designer.law import Layout, gyroscopic_coefficients
from designer.laws.base import (
    DEG,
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
    sign_sqrt,
    tanh,
    tracking_errors,
)

G1, G2, A1 = 2.0, 1.5, 1.0  # the manifold's exponents and a1 (compile-time constants)

_NAME = "anftsmc"
_STATE = Layout((("K", 3, "adaptive gain K of the tanh term (rad/s^2)"),))
_OUTPUTS = Layout(TORQUE_OUTPUTS + (("s", 3, "sliding variable s (rad)"),))
_PARAMS = (
    omega_param(_NAME, "Bandwidth of the terminal sliding mode law: a2 = omega^-1.5 in "
                "s = e + a1 sig^2(e) + a2 sig^1.5(e'), ks = omega^2."),
    axes_param(_NAME, "k_max", "upper clamp on the adaptive gain K per axis (rad/s^2)", 1e-6,
               1e6, "K_MAX", "Adaptive gain clamp, {i}",
               "Upper clamp on K, the adaptive gain of K tanh(s / eps) (K' = beta |s|).",
               "rad/s^2", 4),
    axes_param(_NAME, "eps", "tanh layer width eps per axis (rad)", 1e-9, 10.0, "EPS",
               "Tanh layer width eps, {i}", "Width eps of the smoothed switch tanh(s / eps).",
               "rad", 6),
    axes_param(_NAME, "beta", "adaptation rate beta per axis (rad/s^3 per rad)", 1e-6, 1e8,
               "BETA", "Adaptation rate beta, {i}", "Rate beta of the adaptation K' = beta |s|.",
               None, 2),
    INERTIA,
    TORQUE_MAX,
)
_DERIVED = Layout((("a2", 3, "omega^-g2"), ("a2g2", 3, "a2 g2"), ("ks", 3, "omega^2"),
                   ("k_max", 3, ""), ("eps", 3, ""), ("beta", 3, ""), ("J", 3, ""),
                   ("a", 3, "gyroscopic coefficients of f"), ("torque_max", 3, "")))


def _sig(B: Any, x: Any, a: float) -> Any:
    """sig^a(x), with the square root itself for a = 1/2 (as numpy's x ** 0.5)."""
    return sign_sqrt(B, x) if a == 0.5 else B.sig(x, a)


def _derive(B: Any, p: Blocks) -> Blocks:
    a2 = [w ** (-G2) for w in p["omega"]]
    return {"a2": a2, "a2g2": [x * G2 for x in a2], "ks": [w * w for w in p["omega"]],
            "k_max": p["k_max"], "eps": p["eps"], "beta": p["beta"], "J": p["J"],
            "a": gyroscopic_coefficients(p["J"]), "torque_max": p["torque_max"]}


def _values(design: Design, given: Mapping[str, Sequence[float]]) -> dict[str, Sequence[float]]:
    dbar = disturbance_bound(design)
    return {"omega": tuple(omega_of(_NAME, given)), "k_max": tuple(dbar),
            "eps": tuple(dbar / SWITCH_BANDWIDTH**2), "beta": tuple(dbar / (1.0 * DEG))}


def _init(B: Any, opts: dict[str, Any], sig: Blocks) -> Blocks:
    return {"K": [0.0 * w for w in sig["omega"]]}


def _step(B: Any, opts: dict[str, Any], x: Blocks, sig: Blocks, h: Any,
          p: Blocks) -> tuple[Blocks, Blocks]:
    e, r = tracking_errors(B, sig)
    acc, s_all, k_next = [], [], []
    for i in range(3):
        K = x["K"][i]
        s = e[i] + A1 * B.sig(e[i], G1) + p["a2"][i] * B.sig(r[i], G2)
        acc.append(-(1.0 + A1 * G1 * B.fabs(e[i]) ** (G1 - 1.0)) * _sig(B, r[i], 2.0 - G2)
                   / p["a2g2"][i] - p["ks"][i] * s - K * tanh(B, s / p["eps"][i]))
        k_next.append(B.fmin(B.fmax(K + h * p["beta"][i] * B.fabs(s), 0.0), p["k_max"][i]))
        s_all.append(s)
    u, u_sat = model_torque(B, acc, sig, p)
    return {"K": k_next}, {"torque": u_sat, "torque_cmd": u, "s": s_all}


ANFTSMC = Law(name=_NAME, title="Adaptive nonsingular fast terminal sliding mode",
              params=_PARAMS, state=_STATE, outputs=_OUTPUTS, options=lambda design: {},
              init=_init, step=_step, values=_values, derive=_derive, derived=_DERIVED)
