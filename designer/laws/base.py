"""The protocol every attitude law implements, and the pieces the built-in laws share.

A :class:`Law` states, once: its registry ``name`` and ``title``; its run-time parameters as
:class:`designer.parameters.Param` rows (layout, design key, one range, PX4 name); its state
and output layouts (the first output block is ``torque``, 3, the saturated torque in N m;
``torque_cmd`` next where the law has one); its compile-time ``options(design)``; and
``init``/``step``, written only with the scalar ops of :mod:`designer.backend` (casadi for
numbers and C, sympy for analysis, numpy), no Python branch on a symbolic value: a choice
between branches is :func:`select` on a 0/1 number from ``B.gt``.

Every law reads the same per-sample signals, :data:`SIGNALS` (measured ZYX angles and rates,
attitude quaternion and body rates, the reference angles, rates, accelerations and
quaternion), and the sample interval ``h``; ``p`` is the parameter vector split by the
parameter layout, or by the law's ``derived`` layout when it has a ``derive`` hook (powers of
parameters computed once, as :data:`designer.law.DERIVED` does).

:func:`build_graphs` turns any law into casadi Functions over flat vectors -- ``derive``
(params -> derived), ``init`` (signals -> x) and ``step`` (x, signals, h, derived -> x_next,
outputs) -- which is what code generation prints.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from designer.backend import CasadiOps, wrap
from designer.design import Design
from designer.law import Layout
from designer.parameters import AXIS_SUFFIXES, BY_NAME, Param

Vec = list[Any]
Blocks = dict[str, Vec]

SIGNALS = Layout(
    (
        ("eta", 3, "measured ZYX Euler angles roll, pitch, yaw (rad)"),
        ("eta_dot", 3, "measured Euler-angle rates (rad/s)"),
        ("q", 4, "measured attitude quaternion w, x, y, z (FRD -> NED)"),
        ("omega", 3, "measured body rates (rad/s)"),
        ("eta_d", 3, "reference ZYX Euler angles (rad)"),
        ("eta_d_dot", 3, "reference Euler-angle rates (rad/s)"),
        ("eta_d_ddot", 3, "reference Euler-angle accelerations (rad/s^2)"),
        ("q_d", 4, "reference attitude quaternion w, x, y, z"),
    )
)

# The vehicle's rows every model-based law reads, as the paper's law states them.
INERTIA: Param = BY_NAME["J"]
TORQUE_MAX: Param = BY_NAME["torque_max"]

# The equal-effort rule's robust-term sizing (designer.sim.rival_tuning): every rival's robust
# terms are sized for |d| <= DISTURBANCE_FRACTION torque_max / J per axis, and its smoothing
# layers have SWITCH_BANDWIDTH rad/s of small-signal bandwidth.
DISTURBANCE_FRACTION = 0.25
SWITCH_BANDWIDTH = 40.0
DEG = math.pi / 180.0
# the rows a rule outside a law may compute (Law.rule_rows): the equal-effort rule's
# per-axis bandwidth (designer.sim.rival_tuning)
RULE_ROWS = ("omega",)


@dataclass(frozen=True)
class Law:
    """One attitude law through the seam (see the module docstring)."""

    name: str
    title: str
    params: tuple[Param, ...]
    state: Layout
    outputs: Layout
    options: Callable[[Design], dict[str, Any]]
    # (B, opts, sig) -> state
    init: Callable[[Any, dict[str, Any], Blocks], Blocks]
    # (B, opts, x, sig, h, p) -> (x_next, outputs)
    step: Callable[[Any, dict[str, Any], Blocks, Blocks, Any, Blocks], tuple[Blocks, Blocks]]
    # values of the parameters whose ``value`` is None: (design, given) -> {name: values};
    # ``given`` holds what a rule outside the law computes (the rivals' omega)
    values: Callable[[Design, Mapping[str, Sequence[float]]], dict[str, Sequence[float]]]
    derive: Callable[[Any, Blocks], Blocks] | None = None
    derived: Layout | None = None
    # the PX4 parameter prefix of its module (1-5 of A-Z0-9); None: designer.codegen.px4's
    # for a built-in law, else derived from the name
    px4_prefix: str | None = None
    # an independent numpy oracle of one step, written apart from ``step`` (designer verify
    # compares the C with it): (p, x, sig, h) -> (x_next, outputs), every argument and result
    # a dict of (n, size) arrays by block name (p: the parameter blocks, not derived; sig:
    # SIGNALS), h a float; outputs hold at least torque and torque_cmd
    oracle: Callable[[Blocks, Blocks, Blocks, float], tuple[Blocks, Blocks]] | None = None
    # options of the single-precision core over ``options``' ((key, value) pairs: e.g. fewer
    # iterations where float's rounding is reached sooner, with its own bound): the f32 C
    # core, what the simulator and the PX4 module fly, is built with them; the f64 core and
    # the analysis with ``options`` alone
    float_options: tuple[tuple[str, Any], ...] = ()

    def options_for(self, design: Design, precision: str) -> dict[str, Any]:
        """The options a core of ``precision`` ("f32", "f64") is built with."""
        opts = dict(self.options(design))
        if precision == "f32":
            opts.update(dict(self.float_options))
        return opts

    @property
    def param_layout(self) -> Layout:
        """The parameter vector's layout: the table's rows, in order."""
        return Layout(tuple((p.name, p.size, p.doc) for p in self.params))

    @property
    def derived_layout(self) -> Layout:
        """What ``step`` reads as ``p``: ``derived``, or the parameters themselves."""
        return self.derived if self.derived is not None else self.param_layout

    def design_values(self, design: Design) -> dict[str, tuple[float, ...]]:
        """The rows without a ``value`` that the design's law sections set (``[bssmc]``
        ``omega = ...``: design key ``bssmc.omega``), by row name."""
        out = {}
        for p in self.params:
            v = design.law_value(p.design_key) if p.value is None else None
            if v is not None:
                out[p.name] = v
        return out

    def rule_rows(self, design: Design) -> tuple[str, ...]:
        """The rows a rule outside the law computes for ``design`` (the one rule of which
        rows get tuned, for every command and every law, built-in or a user's): each row of
        :data:`RULE_ROWS` (the equal-effort rule's bandwidth ``omega``) that the law has with
        no ``value`` and that the design's section of the law does not set."""
        fixed = self.design_values(design)
        return tuple(p.name for p in self.params
                     if p.name in RULE_ROWS and p.value is None and p.name not in fixed)

    def param_vector(self, design: Design,
                     given: Mapping[str, Sequence[float]] | None = None) -> list[float]:
        """The parameter vector of a design, in layout order: each row's design value (its
        ``value``, or its law section's), else the law's own ``values``, computed from
        ``given`` and the design with the section's values in place of ``given``'s (a
        bandwidth the file sets is the one the rule's other rows are sized for); ``values``
        is not asked when the design sets every row."""
        fixed = self.design_values(design)
        left = [p for p in self.params if p.value is None and p.name not in fixed]
        computed = self.values(design, {**(given or {}), **fixed}) if left else {}
        out: list[float] = []
        for p in self.params:
            if p.value is not None:
                vals = p.value(design)
            else:
                vals = fixed[p.name] if p.name in fixed else computed[p.name]
            if len(vals) != p.size:
                raise ValueError(f"{self.name}: {p.name} needs {p.size} values, got {len(vals)}")
            out += [float(x) for x in vals]
        return out

    def graphs(self, design: Design) -> LawGraphs:
        """casadi Functions of this law with the design's compile-time options."""
        return build_graphs(self, self.options(design))


# ----------------------------------------------------------------------------- graphs


@dataclass(frozen=True)
class LawGraphs:
    """casadi Functions of a law: what code generation prints."""

    derive: ca.Function  # (params) -> (derived)
    init: ca.Function  # (signals) -> (x)
    step: ca.Function  # (x, signals, h, derived) -> (x_next, outputs)


def flat(layout: Layout, d: Blocks) -> Any:
    """The blocks ``d`` as one casadi column in ``layout``'s order (0 x 1 when empty)."""
    parts = [x for name, _, _ in layout.blocks for x in d[name]]
    return ca.vertcat(*parts) if parts else ca.SX(0, 1)


def _check_blocks(law: Law, what: str, layout: Layout, d: Blocks) -> None:
    want = {name: n for name, n, _ in layout.blocks}
    got = {name: len(v) for name, v in d.items()}
    if got != want:
        raise ValueError(f"{law.name}: {what} blocks {got} do not match its layout {want}")


def build_graphs(law: Law, opts: dict[str, Any]) -> LawGraphs:
    """``derive``, ``init`` and ``step`` of ``law`` as casadi Functions over flat vectors,
    with the compile-time options ``opts`` (one helper for every law)."""
    B = CasadiOps
    pv = ca.SX.sym("params", law.param_layout.size)
    if law.derive is not None:
        der = law.derive(B, law.param_layout.split(pv))
        _check_blocks(law, "derived", law.derived_layout, der)
        dout = flat(law.derived_layout, der)
    else:
        dout = pv
    f_derive = ca.Function("derive", [pv], [dout], ["params"], ["derived"])

    sv = ca.SX.sym("signals", SIGNALS.size)
    sig = SIGNALS.split(sv)
    x0 = law.init(B, opts, sig)
    _check_blocks(law, "state", law.state, x0)
    f_init = ca.Function("init", [sv], [flat(law.state, x0)], ["signals"], ["x"])

    xv = ca.SX.sym("x", law.state.size)
    h = ca.SX.sym("h")
    dv = ca.SX.sym("derived", law.derived_layout.size)
    nxt, out = law.step(B, opts, law.state.split(xv), sig, h, law.derived_layout.split(dv))
    _check_blocks(law, "state", law.state, nxt)
    _check_blocks(law, "output", law.outputs, out)
    f_step = ca.Function("step", [xv, sv, h, dv],
                         [flat(law.state, nxt), flat(law.outputs, out)],
                         ["x", "signals", "h", "derived"], ["x_next", "outputs"])
    return LawGraphs(f_derive, f_init, f_step)


# ----------------------------------------------------------------------------- ops helpers


def select(m: Any, a: Any, b: Any) -> Any:
    """``a`` where ``m`` is 1, ``b`` where it is 0: m a + (1 - m) b, exactly a or b when both
    are finite (the one way a law chooses between branches)."""
    return m * a + (1 - m) * b


def eq(B: Any, a: Any, b: Any) -> Any:
    """1 where a == b, else 0 (not NaN-aware: the laws compare finite numbers)."""
    return 1 - B.gt(a, b) - B.gt(b, a)


def either(m1: Any, m2: Any) -> Any:
    """1 where either 0/1 number is 1."""
    return m1 + m2 - m1 * m2


def exp(B: Any, x: Any) -> Any:
    """e^x through the ops' power (the ops have no exp): within |x| 6e-17 relative of exp."""
    return B.const(math.e) ** x


def tanh(B: Any, x: Any) -> Any:
    """tanh(x) = sign(x) (1 - t) / (1 + t), t = e^(-2|x|) in (0, 1]: no overflow, absolute
    error a few 1e-16 (relative error grows as |x| -> 0, where tanh(x) ~ x)."""
    t = exp(B, -2 * B.fabs(x))
    return B.sign(x) * ((1 - t) / (1 + t))


def acos(B: Any, x: Any) -> Any:
    """arccos of x in [-1, 1] as atan2(sqrt((1 - x)(1 + x)), x), accurate near +-1."""
    return B.atan2(B.sqrt((1 - x) * (1 + x)), x)


def sign_sqrt(B: Any, x: Any) -> Any:
    """sig^(1/2)(x) with the square root itself (what numpy's x ** 0.5 computes)."""
    return B.sign(x) * B.sqrt(B.fabs(x))


# ----------------------------------------------------------------------------- law pieces


def gyroscopic(a: Vec, rates: Vec) -> Vec:
    """f of eq. 4 with the products first, a_i (r_j r_k) (the rivals' numpy order)."""
    return [a[0] * (rates[1] * rates[2]), a[1] * (rates[0] * rates[2]),
            a[2] * (rates[0] * rates[1])]


def tracking_errors(B: Any, sig: Blocks) -> tuple[Vec, Vec]:
    """e = wrap(eta - eta_d) and r = eta' - eta_d' per axis."""
    e = [wrap(B, sig["eta"][i] - sig["eta_d"][i]) for i in range(3)]
    r = [sig["eta_dot"][i] - sig["eta_d_dot"][i] for i in range(3)]
    return e, r


def model_torque(B: Any, acc: Vec, sig: Blocks, p: Blocks) -> tuple[Vec, Vec]:
    """(u, u_sat): u = J (acc - f(eta') + eta_d''), u_sat = clamp(u, -torque_max, torque_max),
    with ``p`` holding ``J``, ``a`` (gyroscopic coefficients) and ``torque_max``."""
    f = gyroscopic(p["a"], sig["eta_dot"])
    u = [p["J"][i] * (acc[i] - f[i] + sig["eta_d_ddot"][i]) for i in range(3)]
    tm = p["torque_max"]
    return u, [B.fmin(B.fmax(u[i], -tm[i]), tm[i]) for i in range(3)]


TORQUE_OUTPUTS = (
    ("torque", 3, "saturated body torque (N m)"),
    ("torque_cmd", 3, "unsaturated torque demand (N m)"),
)


def disturbance_bound(design: Design) -> np.ndarray:
    """The rule's disturbance bound D = DISTURBANCE_FRACTION torque_max / J (rad/s^2)."""
    v = design.vehicle
    return DISTURBANCE_FRACTION * np.array(v.torque_max) / np.array(v.inertia)


def omega_of(name: str, given: Mapping[str, Sequence[float]]) -> np.ndarray:
    """The per-axis bandwidth the equal-effort rule gives a rival (``given["omega"]``)."""
    if "omega" not in given:
        raise KeyError(f"{name}: its bandwidth omega comes from the equal-effort rule "
                       "(designer.sim.rival_tuning.tuned_omega); pass given={'omega': ...}")
    w = np.broadcast_to(np.asarray(given["omega"], dtype=float), (3,))
    return np.array(w)


def axes_param(section: str, name: str, doc: str, lo: float, hi: float, px4: str, title: str,
               long: str, unit: str | None, decimal: int) -> Param:
    """A per-axis row whose value the law computes (design key ``<section>.<name>``)."""
    return Param(name, 3, doc, f"{section}.{name}", None, lo, hi, px4, AXIS_SUFFIXES, title,
                 long, unit, decimal)


def omega_param(section: str, long: str) -> Param:
    """A rival's bandwidth row: the equal-effort rule's omega per axis."""
    return axes_param(section, "omega", "bandwidth omega per axis (rad/s)", 0.01, 1e3,
                      "OMEGA", "Bandwidth omega, {i}", long, "rad/s", 3)
