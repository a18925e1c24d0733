"""The design's vehicle in PX4's SIH simulator: its parameters and the allocator geometry.

PX4's simulator-in-hardware (``src/modules/simulation/simulator_sih``, the SITL airframe
``10040_sihsim_quadx``) takes its quadrotor from parameters.  :func:`sih_params` derives them
from the design (docs/sih_vehicle.md has the mapping and its limits):

* ``SIH_MASS``, ``SIH_IXX/IYY/IZZ`` (``SIH_IXY/IXZ/IYZ`` 0: the design's inertia is diagonal);
* ``SIH_T_MAX`` = ``vehicle.max_motor_thrust`` and ``SIH_Q_MAX`` = ``yaw_moment_coefficient``
  times it: SIH makes ``T_MAX u_i`` of thrust and ``Q_MAX u_i`` of yaw torque per motor;
* ``SIH_L_ROLL`` = ``SIH_L_PITCH`` = ``arm_length sin 45 deg``: SIH's roll torque is
  ``L_ROLL T_MAX (-u0 + u1 + u2 - u3)``, so its arm is each rotor's lateral offset in the X frame;
* ``SIH_T_TAU`` = ``vehicle.motor_time_constant`` (SIH's first-order motor lag);
* ``SIH_KDW`` = 0: the design's attitude model (eq. 2) has no aerodynamic damping;
* ``MPC_THR_HOVER`` = ``m g / (4 T_max)`` (PX4's thrust is linear in the command by default);
* ``IMU_INTEG_RATE`` = ``IMU_GYRO_RATEMAX`` = ``loop.rate_hz``: SIH steps at the smaller of
  the two, so the gyro, the rate loop and the module run at the design's rate;
* ``CA_ROTOR_COUNT`` and ``CA_ROTORn_PX/PY/KM/CT`` of the design's X quad
  (:func:`designer.geometry.quad_x`), what the module's start check compares.

A value SIH cannot represent (a mass, inertia, thrust, arm or yaw coefficient <= 0, a vehicle
that cannot hover) is refused with a :class:`SihError` naming the design key; one beyond a
PX4 parameter's range that PX4 can still fly nearby (the loop rate, the hover thrust, a motor
lag shorter than SIH's step) is clamped and the files say so in a comment.

:func:`render_sih` writes ``px4/<module>/sih/<module>.params`` (QGroundControl's parameter
file: what a ground station loads on a running vehicle and what ``designer fly --params``
compares with the vehicle) and ``px4/<module>/sih/airframe`` (``param set`` lines for a SITL
airframe file, read at boot, where the parameters that need a reboot take effect).
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass

import numpy as np

from designer.codegen.px4 import law_module_names, source_name
from designer.codegen.render import preamble
from designer.design import Design
from designer.geometry import G, quad_x
from designer.laws.base import Law

# PX4 main 02e73e3b: simulator_sih steps every round(1e6 / rate) us, constrained to
# [500, 5000] us, with rate = min(IMU_GYRO_RATEMAX, IMU_INTEG_RATE); IMU_INTEG_RATE is
# [100, 1000] Hz and IMU_GYRO_RATEMAX [100, 2000] Hz: SIH runs at 200 to 1000 Hz.
RATE_RANGE = (200, 1000)  # Hz
HOVER_RANGE = (0.1, 0.8)  # MPC_THR_HOVER's min and max
KM_RANGE = (-1.0, 1.0)  # CA_ROTORn_KM
CT_MAX = 100.0  # CA_ROTORn_CT's max
MAV_PARAM_TYPE = {"float": 9, "int": 6}  # REAL32, INT32: the .params file's last column


class SihError(ValueError):
    """The design's vehicle cannot be represented in SIH; the message names the design key."""


@dataclass(frozen=True)
class SihParam:
    """One PX4 parameter of the design's SIH vehicle."""

    name: str
    value: float | int
    kind: str  # "float" or "int"
    source: str  # where it comes from (design keys and formula)

    def text(self) -> str:
        """The value as PX4 reads it back (float32's shortest round trip, or an integer)."""
        if self.kind == "int":
            return str(int(self.value))
        return np.format_float_positional(np.float32(self.value), unique=True, trim="-")


@dataclass(frozen=True)
class SihVehicle:
    """The parameters, in file order, and what was clamped (one sentence each)."""

    params: tuple[SihParam, ...]
    clamped: tuple[str, ...]

    def value(self, name: str) -> float | int:
        """The value of parameter ``name`` (KeyError if it is not one of them)."""
        for p in self.params:
            if p.name == name:
                return p.value
        raise KeyError(name)


def _positive(design: Design, key: str, value: float, what: str) -> float:
    if not (math.isfinite(value) and value > 0.0):
        raise SihError(f"{design.source}: {key} = {value:g}: must be > 0 for PX4's SIH "
                       f"({what}); no SIH vehicle written")
    return value


def _rate(design: Design, clamped: list[str]) -> tuple[int, float]:
    """(the integer rate for IMU_INTEG_RATE / IMU_GYRO_RATEMAX, SIH's step in s)."""
    want = design.loop.rate_hz
    lo, hi = RATE_RANGE
    rate = min(max(int(round(want)), lo), hi)
    if rate != want:
        clamped.append(f"loop.rate_hz = {want:g} Hz: SIH runs at integer rates in [{lo}, {hi}] "
                       f"Hz, so IMU_INTEG_RATE = IMU_GYRO_RATEMAX = {rate}")
    step_us = round(1e6 / rate)
    if abs(1e6 / step_us - rate) > 1e-9:
        clamped.append(f"SIH steps every whole microsecond: {step_us} us, i.e. "
                       f"{1e6 / step_us:.3f} Hz for IMU_INTEG_RATE {rate}")
    return rate, step_us * 1e-6


def sih_vehicle(design: Design) -> SihVehicle:
    """The PX4 parameters of the design's vehicle in SIH (see the module docstring)."""
    v = design.vehicle
    clamped: list[str] = []
    mass = _positive(design, "vehicle.mass", v.mass, "SIH_MASS")
    inertia = [_positive(design, f"vehicle.inertia[{i}]", j, f"SIH_I{ax}{ax}")
               for i, (j, ax) in enumerate(zip(v.inertia, "XYZ", strict=True))]
    t_max = _positive(design, "vehicle.max_motor_thrust", v.max_motor_thrust, "SIH_T_MAX")
    k = _positive(design, "vehicle.yaw_moment_coefficient", v.yaw_moment_coefficient,
                  "SIH_Q_MAX = yaw_moment_coefficient * max_motor_thrust; rotors 0 and 1 turn "
                  "one way, 2 and 3 the other, as in PX4's X quad")
    if k > KM_RANGE[1]:
        raise SihError(f"{design.source}: vehicle.yaw_moment_coefficient = {k:g}: must be <= "
                       f"{KM_RANGE[1]:g}, the range of PX4's CA_ROTORn_KM")
    _positive(design, "vehicle.arm_length", v.arm_length,
              "SIH_L_ROLL = SIH_L_PITCH = arm_length sin 45 deg")
    rotors = quad_x(v)
    lateral = abs(rotors[0].py)  # arm sin 45 deg: every rotor's |x| and |y| in the X frame
    rate, step = _rate(design, clamped)
    tau = v.motor_time_constant
    if not tau >= step:
        clamped.append(f"vehicle.motor_time_constant = {tau:g} s is shorter than SIH's step "
                       f"({step:g} s), where SIH's lag u += dt / tau (u_sp - u) overshoots: "
                       f"SIH_T_TAU = {step:g} s, the motors follow their command within a step")
        tau = step
    hover = mass * G / (len(rotors) * t_max)
    if hover > 1.0:
        raise SihError(f"{design.source}: vehicle.mass = {mass:g} kg and "
                       f"vehicle.max_motor_thrust = {t_max:g} N: m g / (4 T_max) = {hover:.3f} "
                       "> 1, the vehicle cannot hover; no SIH vehicle written")
    lo, hi = HOVER_RANGE
    if not lo <= hover <= hi:
        clamped.append(f"m g / (4 T_max) = {hover:.4f} (vehicle.mass, vehicle.max_motor_thrust) "
                       f"is outside MPC_THR_HOVER's range [{lo:g}, {hi:g}]: set to "
                       f"{min(max(hover, lo), hi):g}; the hover thrust estimator starts there")
        hover = min(max(hover, lo), hi)
    ct = t_max
    if ct > CT_MAX:
        clamped.append(f"vehicle.max_motor_thrust = {t_max:g} N is above CA_ROTORn_CT's maximum "
                       f"{CT_MAX:g}: CA_ROTORn_CT = {CT_MAX:g} on every rotor (PX4's allocator "
                       "normalises the thrust and torque axes, so only equal CTs matter)")
        ct = CT_MAX
    f = "float"
    params = [
        SihParam("SIH_MASS", mass, f, "vehicle.mass (kg)"),
        SihParam("SIH_IXX", inertia[0], f, "vehicle.inertia[0] (kg m^2)"),
        SihParam("SIH_IYY", inertia[1], f, "vehicle.inertia[1] (kg m^2)"),
        SihParam("SIH_IZZ", inertia[2], f, "vehicle.inertia[2] (kg m^2)"),
        SihParam("SIH_IXY", 0.0, f, "the design's inertia is diagonal"),
        SihParam("SIH_IXZ", 0.0, f, "the design's inertia is diagonal"),
        SihParam("SIH_IYZ", 0.0, f, "the design's inertia is diagonal"),
        SihParam("SIH_T_MAX", t_max, f, "vehicle.max_motor_thrust (N per motor)"),
        SihParam("SIH_Q_MAX", k * t_max, f,
                 "vehicle.yaw_moment_coefficient * max_motor_thrust (N m per motor)"),
        SihParam("SIH_L_ROLL", lateral, f, "vehicle.arm_length * sin 45 deg (m)"),
        SihParam("SIH_L_PITCH", lateral, f, "vehicle.arm_length * sin 45 deg (m)"),
        SihParam("SIH_T_TAU", tau, f, "vehicle.motor_time_constant (s)"),
        SihParam("SIH_KDW", 0.0, f, "no aerodynamic damping in the design's model (eq. 2)"),
        SihParam("MPC_THR_HOVER", hover, f, "vehicle.mass * g / (4 max_motor_thrust)"),
        SihParam("IMU_INTEG_RATE", rate, "int", "loop.rate_hz (SIH's step)"),
        SihParam("IMU_GYRO_RATEMAX", rate, "int", "loop.rate_hz (the rate loop)"),
        SihParam("CA_ROTOR_COUNT", len(rotors), "int", "the design's X quad"),
    ]
    for i, r in enumerate(rotors):
        params += [
            SihParam(f"CA_ROTOR{i}_PX", r.px, f, "vehicle.arm_length, X frame (m)"),
            SihParam(f"CA_ROTOR{i}_PY", r.py, f, "vehicle.arm_length, X frame (m)"),
            SihParam(f"CA_ROTOR{i}_KM", r.km, f, "vehicle.yaw_moment_coefficient, signed"),
            SihParam(f"CA_ROTOR{i}_CT", ct, f, "vehicle.max_motor_thrust (N at full command)"),
        ]
    return SihVehicle(tuple(params), tuple(clamped))


def _header(design: Design, module: str, what: str, vehicle: SihVehicle) -> str:
    v = design.vehicle
    lines = [
        f"The design's vehicle in PX4 SIH for {module}: {what}",
        f"m {v.mass:g} kg, J {'/'.join(f'{j:g}' for j in v.inertia)} kg m^2, arm "
        f"{v.arm_length:g} m, 4 x {v.max_motor_thrust:g} N, yaw coefficient "
        f"{v.yaw_moment_coefficient:g} m, motor lag {v.motor_time_constant:g} s, loop "
        f"{design.loop.rate_hz:g} Hz (docs/sih_vehicle.md: mapping and limits).",
        "SIH models no payload and no disturbance torque; its gyro noise is fixed in its source.",
    ]
    lines += [f"CLAMPED: {c}" for c in vehicle.clamped]
    return "".join(f"# {part}\n" for line in lines
                   for part in textwrap.wrap(line, 97, break_on_hyphens=False))


def params_file(design: Design, module: str, vehicle: SihVehicle | None = None) -> str:
    """The QGroundControl parameter file (``vehicle-id component-id name value type``, tab
    separated, ``#`` comments) of the design's SIH vehicle."""
    vehicle = vehicle if vehicle is not None else sih_vehicle(design)
    text = preamble(source_name(design), design.digest(), "#")
    text += _header(design, module, "a QGroundControl parameter file (Parameters > Tools > "
                    "Load from file; `designer fly --params` compares it with the vehicle). "
                    "IMU_INTEG_RATE and IMU_GYRO_RATEMAX take effect at the next boot.", vehicle)
    text += "#\n# Vehicle-Id\tComponent-Id\tName\tValue\tType\n"
    for p in vehicle.params:
        text += f"1\t1\t{p.name}\t{p.text()}\t{MAV_PARAM_TYPE[p.kind]}\n"
    return text


def airframe_lines(design: Design, module: str, vehicle: SihVehicle | None = None) -> str:
    """``param set`` lines to append to a copy of PX4's ``10040_sihsim_quadx`` airframe."""
    vehicle = vehicle if vehicle is not None else sih_vehicle(design)
    text = preamble(source_name(design), design.digest(), "#")
    text += _header(design, module, "lines for a SITL airframe file. Append them to a copy of "
                    "ROMFS/px4fmu_common/init.d-posix/airframes/10040_sihsim_quadx (they come "
                    "after its set-defaults). `param set`, not set-default: a value stored in "
                    "parameters.bson must not stay in force, and px4-rc.simulator's later "
                    "`param set-default IMU_INTEG_RATE 250` must not win.", vehicle)
    width = max(len(p.name) for p in vehicle.params)
    for p in vehicle.params:
        text += f"param set {p.name:<{width}} {p.text():<12} # {p.source}\n"
    return text


def render_sih(design: Design, law: Law | None = None) -> dict[str, str]:
    """``{"px4/<module>/sih/<module>.params": ..., "px4/<module>/sih/airframe": ...}`` for the
    paper's module (``law`` None: ``module.name``) or ``law``'s (its unique module name).
    SihError (a ValueError) for a vehicle SIH cannot represent."""
    module = design.module.name if law is None else law_module_names(law, design).module
    vehicle = sih_vehicle(design)
    base = f"px4/{module}/sih"
    return {f"{base}/{module}.params": params_file(design, module, vehicle),
            f"{base}/airframe": airframe_lines(design, module, vehicle)}
