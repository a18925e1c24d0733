"""Actuator feasibility: can the motors of the design's frame make what the controller asks?

Three rules, from :mod:`designer.geometry` (the X quad through PX4's normalised allocator):

* thrust-to-weight: the motors lift the vehicle (FAIL at <= 1) with a margin for control
  (WARN below :data:`TW_WARN`);
* ``torque_max`` <= the torque authority (the torque of a normalised 1): beyond it the
  published setpoint exceeds 1 and the allocator clips it (FAIL; the C core refuses it too);
* ``torque_max`` <= the torque the motors make at hover thrust without one of them leaving
  its range: beyond it a saturated command saturates motors in hover (WARN).
"""

from __future__ import annotations

import math

from designer.analysis.result import CheckResult, Verdict
from designer.design import AXES, Design
from designer.geometry import G, hover_torque, thrust_to_weight, torque_authority

NAME = "Actuators"
TW_WARN = 1.5  # below this, little thrust is left for attitude control at hover
RULE = (f"thrust/weight > 1 (WARN < {TW_WARN}); torque_max <= torque authority (FAIL) "
        "and <= hover torque (WARN)")


def _axes(values: list[float]) -> str:
    return "/".join(f"{v:.3g}" for v in values)


def check_actuators(design: Design) -> CheckResult:
    """Actuators: thrust/weight > 1 (WARN < 1.5); `torque_max` <= the frame's torque authority
    through PX4's allocator (FAIL) and <= what the motors make at hover (WARN)."""
    v = design.vehicle
    numbers = (v.mass, v.arm_length, v.max_motor_thrust, v.yaw_moment_coefficient)
    if not all(math.isfinite(x) and x > 0 for x in numbers):
        return CheckResult(NAME, Verdict.FAIL, "not run: mass, arm, thrust or moment <= 0",
                           RULE, "fix the positivity failures first")
    tw = thrust_to_weight(v)
    auth = [float(x) for x in torque_authority(v)]
    hover = [float(x) for x in hover_torque(v)]
    tmax = list(v.torque_max)
    value = (f"T/W {tw:.2f}; torque_max {_axes(tmax)} N m vs authority {_axes(auth)}, "
             f"hover {_axes(hover)}")
    if tw <= 1.0:
        need = v.mass * G / 4
        return CheckResult(NAME, Verdict.FAIL, value, RULE,
                           f"the motors cannot lift the vehicle: raise vehicle.max_motor_thrust "
                           f"above {need:.3g} N or lower vehicle.mass")
    over = [a for a in range(3) if tmax[a] > auth[a] * (1 + 1e-9)]
    if over:
        keys = ", ".join(f"vehicle.torque_max[{a}] ({AXES[a]}) = {tmax[a]:g} > {auth[a]:.4g}"
                         for a in over)
        return CheckResult(NAME, Verdict.FAIL, value, RULE,
                           f"{keys}: the allocator cannot make more than the authority; "
                           "lower torque_max or check arm_length / max_motor_thrust")
    warn = []
    if tw < TW_WARN:
        warn.append(f"thrust/weight {tw:.2f} < {TW_WARN}")
    warn += [f"vehicle.torque_max[{a}] ({AXES[a]}) {tmax[a]:g} > hover torque {hover[a]:.3g}"
             for a in range(3) if tmax[a] > hover[a]]
    if warn:
        return CheckResult(NAME, Verdict.WARN, value, RULE,
                           "; ".join(warn) + ": saturated commands saturate motors at hover")
    return CheckResult(NAME, Verdict.PASS, value, RULE)
