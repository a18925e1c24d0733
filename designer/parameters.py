"""The law's run-time parameters, in one table: the only source of their layout, validity
ranges, design keys and PX4 presentation.

Each :class:`Param` is one block of the parameter vector (``designer.law.PARAMS``, in table
order) and states, once:

* its **layout**: name, size, meaning;
* where its value comes from: the **design key** (``controller.k1``) read by ``value``, or
  ``None`` where the law derives it (the torque authority, from the rotor geometry);
* its **range** ``[lo, hi]``, inclusive, finite: what the C core's ``P_init`` accepts (status
  ``EPARAM`` otherwise), what module.yaml declares as the PX4 parameter's ``min``/``max``, and
  what the design loader accepts (above ``hi`` is refused when the file is read; below ``lo``
  is the Positivity check's FAIL, which explains the fix), plus ``extra``, a condition across
  fields that the C core checks too (``why`` says it in words);
* its **PX4 parameter**: the name stem after ``<PREFIX>_``, the per-element suffixes, the
  short and long descriptions, the unit, the displayed decimals and the increment.

The ranges are plausibility bounds: wider than any real quadrotor needs, narrow enough that a
unit slip (g for kg, deg for rad) or a zero is refused rather than flown.  This module sits at
the bottom of the layers (docs/architecture.md): the loader (:mod:`designer.design`), the law,
the C core, the PX4 module, the checks and docs/reference.md all read it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

AXIS_SUFFIXES = ("_R", "_P", "_Y")


@dataclass(frozen=True)
class Param:
    """One block of the law's run-time parameter vector (see the module docstring)."""

    name: str
    size: int
    doc: str
    design_key: str  # named in every message about its value
    value: Callable[[Any], Sequence[float]] | None  # the design's value; None: derived
    lo: float
    hi: float
    px4: str  # PX4 name stem after "<PREFIX>_"
    suffixes: tuple[str, ...]  # per-element PX4 name suffixes ("" for a scalar)
    title: str  # PX4 short description; "{i}" is the element word
    long: str  # PX4 long description (equation reference)
    unit: str | None
    decimal: int
    increment: float | None = None
    extra: str = ""  # a C condition on ``p`` across fields (P_init checks it)
    why: str = ""  # ``extra`` in words
    stock: tuple[str, ...] = ()  # PX4's own parameter of each element, where a law takes a
    # stock controller's (px4_cascade: MC_ROLL_P, ...; read from a stock log's parameters)

    @property
    def rule(self) -> str:
        """The range in words, as messages, the C header and docs/reference.md state it."""
        t = f"finite, >= {self.lo:g} and <= {self.hi:g}"
        return t + (f", {self.why}" if self.why else "")

    def keys(self) -> list[str]:
        """The design key of each element: ``controller.k1[0]`` ... or the key alone."""
        if self.size == 1:
            return [self.design_key]
        return [f"{self.design_key}[{i}]" for i in range(self.size)]


def _axes(section: str, key: str) -> Callable[[Any], Sequence[float]]:
    return lambda d: tuple(getattr(getattr(d, section), key))


def _scalar(section: str, key: str) -> Callable[[Any], Sequence[float]]:
    return lambda d: (getattr(getattr(d, section), key),)


_SIG = "s = e'' + k1 sig^alpha1(e) + k2 sig^alpha2(e')"
_REACH = "u_n' + mu u_n = -(nu + mu |u_n|) sign(s) (eq. 12)"
_DT = ("An interval between vehicle_angular_velocity samples (timestamp_sample deltas) "
       "outside [DT_MIN, DT_MAX] (a gap, a repeated sample) re-initialises the controller, "
       "which then runs that step with the interval clamped (core status EDT).")

CTSMBAADC_PARAMS: tuple[Param, ...] = (
    Param("k1", 3, "gain on sig^alpha1(e) (eq. 8)", "controller.k1",
          _axes("controller", "k1"), 0.001, 1e4,
          "K1", AXIS_SUFFIXES, "Sliding manifold gain k1, {i}",
          f"Gain k1 on sig^alpha1(e) in the sliding manifold {_SIG} (eq. 8); p^2 + k2 p + k1 "
          "must be Hurwitz (Lemma 1).", None, 3, 0.5),
    Param("k2", 3, "gain on sig^alpha2(e') (eq. 8)", "controller.k2",
          _axes("controller", "k2"), 0.001, 1e4,
          "K2", AXIS_SUFFIXES, "Sliding manifold gain k2, {i}",
          "Gain k2 on sig^alpha2(e') in the sliding manifold (eq. 8).", None, 3, 0.5),
    Param("nu", 1, "reaching gain (eq. 12)", "controller.nu",
          _scalar("controller", "nu"), 1e-6, 1e3,
          "NU", ("",), "Reaching law gain nu",
          f"Reaching law gain nu in {_REACH}, rad/s^3.", None, 4),
    Param("mu", 1, "reaching damping (eq. 12)", "controller.mu",
          _scalar("controller", "mu"), 1e-6, 1e3,
          "MU", ("",), "Reaching law damping mu",
          f"Reaching law damping mu in {_REACH}, 1/s.", None, 4),
    Param("rho", 3, "observer gains rho1..rho3 (eq. 5)", "observer.rho",
          _axes("observer", "rho"), 0.001, 1e3,
          "RHO", ("1", "2", "3"), "Observer gain rho{i}",
          "Finite-time disturbance observer gain (eq. 5): lambda = (rho1 L^(1/3), "
          "rho2 L^(1/2), rho3 L).", None, 3),
    Param("L", 3, "observer bound on |d''| per axis (eq. 5)", "observer.L",
          lambda d: tuple(d.observer.L_axes), 1e-4, 1e6,
          "OBS_L", AXIS_SUFFIXES, "Observer bound L on |d''|, {i}",
          "Lipschitz bound L of the disturbance derivative used by the observer on this axis "
          "(eq. 5), rad/s^4.", None, 4),
    Param("J", 3, "inertia Jxx, Jyy, Jzz (kg m^2)", "vehicle.inertia",
          _axes("vehicle", "inertia"), 1e-5, 10.0,
          "J", ("XX", "YY", "ZZ"), "Inertia J{i}",
          "Principal moment of inertia of the vehicle (eqs. 2-4: g = 1/J and the gyroscopic "
          "coefficients of f).", "kg m^2", 5),
    Param("torque_max", 3, "torque saturation per axis (N m)", "vehicle.torque_max",
          _axes("vehicle", "torque_max"), 1e-4, 100.0,
          "TQ_MAX", AXIS_SUFFIXES, "Torque saturation, {i}",
          "Saturation of the controller torque (at most the torque authority of the axis).",
          "Nm", 4),
    Param("torque_authority", 3, "N m per unit normalised torque (PX4 allocator, geometry)",
          "the torque authority (from vehicle.arm_length, max_motor_thrust and "
          "yaw_moment_coefficient)", None, 1e-4, 1e3,
          "TQ_AUTH", AXIS_SUFFIXES, "Torque per normalised unit, {i}",
          "Torque that a normalised vehicle_torque_setpoint of 1 produces through PX4's "
          "control allocator on this frame (from the design's rotor geometry); the published "
          "setpoint is the applied torque divided by this value.", "Nm", 4,
          extra="p->torque_authority[0] >= p->torque_max[0] && p->torque_authority[1] >= "
          "p->torque_max[1] && p->torque_authority[2] >= p->torque_max[2]",
          why=">= torque_max (the allocator cannot make more)"),
    Param("gyro_max", 1, "largest plausible |body rate| per axis (rad/s)", "loop.gyro_max",
          _scalar("loop", "gyro_max"), 0.01, 200.0,
          "GYRO_MAX", ("",), "Largest plausible body rate",
          "A vehicle_angular_velocity component beyond this is refused as implausible (zero "
          "torque, controller reset).", "rad/s", 2),
    Param("un_max", 1, "clamp on u_n (rad/s^2)", "controller.un_max",
          _scalar("controller", "un_max"), 0.01, 1e4,
          "UN_MAX", ("",), "Reaching state clamp",
          "Clamp on the reaching-law state u_n (eq. 12).", "rad/s^2", 2),
    Param("sp_omega", 1, "reference filter natural frequency (rad/s)", "setpoint.omega",
          _scalar("setpoint", "omega"), 0.01, 1e3,
          "SP_OMEGA", ("",), "Reference filter natural frequency",
          "Natural frequency of the second-order filter that yields eta_d, eta_d' and eta_d'' "
          "from vehicle_attitude_setpoint.q_d.", "rad/s", 2),
    Param("sp_zeta", 1, "reference filter damping ratio", "setpoint.zeta",
          _scalar("setpoint", "zeta"), 0.01, 10.0,
          "SP_ZETA", ("",), "Reference filter damping ratio",
          "Damping ratio of the attitude reference filter.", None, 2),
    Param("dt_min", 1, "lower clamp on dt (s)", "loop.dt_min",
          _scalar("loop", "dt_min"), 1e-6, 1.0,
          "DT_MIN", ("",), "Shortest accepted sample interval", _DT, "s", 6),
    Param("dt_max", 1, "upper clamp on dt (s)", "loop.dt_max",
          _scalar("loop", "dt_max"), 1e-6, 1.0,
          "DT_MAX", ("",), "Longest accepted sample interval", _DT, "s", 6,
          extra="p->dt_max >= p->dt_min", why=">= dt_min"),
)

BY_NAME: dict[str, Param] = {p.name: p for p in CTSMBAADC_PARAMS}

# The PX4 module's own timeout (not a core parameter): module.yaml's <PREFIX>_STALE_TMO range,
# which the loader applies to loop.stale_timeout too.
STALE_TIMEOUT_RANGE = (0.002, 10.0)

# Upper plausibility bounds of the frame keys that are no core parameter but feed one (the
# torque authority, through the rotor geometry) or the plants: far above any quadrotor, far
# below what overflows the allocation's arithmetic (an arm of 1e308 m made its SVD fail).
FRAME_BOUNDS: dict[str, tuple[float, str]] = {
    "vehicle.mass": (1e3, "kg"),
    "vehicle.arm_length": (10.0, "m"),
    "vehicle.max_motor_thrust": (1e4, "N"),
    "vehicle.yaw_moment_coefficient": (1.0, "m"),
    "vehicle.motor_time_constant": (10.0, "s"),
}


def out_of_range(params: Sequence[Param], design: Any) -> list[tuple[str, float, str, Param]]:
    """(design key, value, PX4 name after the prefix, parameter) of every element of
    ``design`` read by ``params`` that is not finite or lies outside its parameter's range."""
    bad = []
    for p in params:
        if p.value is None:
            continue
        for key, suffix, v in zip(p.keys(), p.suffixes, p.value(design), strict=True):
            if not p.lo <= v <= p.hi:  # False for NaN too
                bad.append((key, v, p.px4 + suffix, p))
    return bad
