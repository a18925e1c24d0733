"""PX4's stock multicopter cascade (AttitudeControl + RateControl), with PX4's defaults.

Attitude (AttitudeControl::update, without the yaw-speed feed-forward): the reduced attitude
qd_red that turns the body z axis onto the set-point's (the set-point itself when that tilt
error is near 180 deg), the yaw part of the remaining rotation scaled by the yaw weight
(q_mix canonical, cos(w acos(q_mix_w)), sin(w asin(q_mix_z))), the rate set-point
2 imag(canonical(q^-1 qd)) kp with kp_yaw = MC_YAW_P / MC_YAW_WEIGHT; plus the reference's
Euler rates eta_d' as body rates at the measured attitude, W(eta)^-1 eta_d' (stock PX4 feeds
the yaw speed alone, as q^-1's dcm_z times yawspeed: the yaw column here, PX4's arithmetic),
then clamped to the rate limits.

Rate (RateControl::update): out = P e + I_int - D a_f, e = rate_sp - omega, a_f the angular
acceleration (omega - omega_prev) / h of the (gyro-low-passed) body rates through a
first-order low-pass of factor h / (h + 1 / (2 pi IMU_DGYRO_CUTOFF)), as PX4's
vehicle_angular_velocity makes xyz_derivative (AlphaFilter::setCutoffFreq); the yaw output
through MC_YAW_TQ_CUTOFF's AlphaFilter; the integral updated after the output, its error
zeroed where the previous sample saturated in that direction, scaled by i_factor = max(0, 1 -
(e / 400 deg/s)^2), clamped to the integrator limit.  The torque is clamp(out, -1, 1) times
what a normalised unit makes through PX4's allocator (``designer.geometry.torque_authority``,
what the generated modules divide by, so the module publishes PX4's own normalised torque),
saturated at torque_max; ``torque_cmd`` is out times that torque.  The yaw D gain is not a
parameter: PX4's MC_YAWRATE_D default, 0 (a log with another value is refused by
:func:`stock_values`).  The I and D gains and the integrator limits may be 0, as PX4's
MC_*RATE_I, MC_*RATE_D and MC_*_INT_LIM (their min 0): a cascade with the D term off flies.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from designer.design import Design
from designer.geometry import torque_authority
from designer.law import TINY, Layout
from designer.laws.base import (
    DEG,
    TORQUE_MAX,
    TORQUE_OUTPUTS,
    Blocks,
    Law,
    acos,
    either,
    select,
)
from designer.parameters import AXIS_SUFFIXES, Param

_NAME = "px4_cascade"

# PX4 multicopter defaults (mc_att_control_params.yaml, mc_rate_control_params.yaml,
# imu_gyro_parameters.yaml; designer.sim.controllers.PX4Params)
DEFAULTS: dict[str, tuple[float, ...]] = {
    "att_p": (4.0, 4.0, 2.8),
    "yaw_weight": (0.4,),
    "rate_max": (220.0, 220.0, 200.0),
    "rate_p": (0.15, 0.15, 0.2),
    "rate_i": (0.2, 0.2, 0.1),
    "rate_d": (0.003, 0.003),
    "rate_k": (1.0, 1.0, 1.0),
    "int_lim": (0.3, 0.3, 0.3),
    "dgyro_cutoff": (20.0,),
    "yaw_tq_cutoff": (2.0,),
}
I_RANGE = 400.0 * DEG  # RateControl's i_factor scale, 400 deg/s
YAW_WEIGHT_MIN = 1e-4  # AttitudeControl divides the yaw gain by the weight above this
TILT_FLIP = 1.0 - 1e-5  # |qd_red x| or |y| beyond: the tilt error is near 180 deg
ANTIPARALLEL = -1.0 + 1e-6  # e_z . e_z_d below: the shortest rotation is pi about x or y


def _p(name: str, size: int, doc: str, lo: float, hi: float, px4: str, title: str, long: str,
       unit: str | None, decimal: int, suffixes: tuple[str, ...] = AXIS_SUFFIXES) -> Param:
    return Param(name, size, doc, f"{_NAME}.{name}", None, lo, hi, px4, suffixes, title, long,
                 unit, decimal, stock=STOCK[name])


# PX4's own parameter of each element of a row (what a stock log's parameters give), and the
# stock terms the law has not: they must be PX4's default 0 for the law to be PX4's cascade
STOCK: dict[str, tuple[str, ...]] = {
    "att_p": ("MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P"),
    "yaw_weight": ("MC_YAW_WEIGHT",),
    "rate_max": ("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX"),
    "rate_p": ("MC_ROLLRATE_P", "MC_PITCHRATE_P", "MC_YAWRATE_P"),
    "rate_i": ("MC_ROLLRATE_I", "MC_PITCHRATE_I", "MC_YAWRATE_I"),
    "rate_d": ("MC_ROLLRATE_D", "MC_PITCHRATE_D"),
    "rate_k": ("MC_ROLLRATE_K", "MC_PITCHRATE_K", "MC_YAWRATE_K"),
    "int_lim": ("MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM"),
    "dgyro_cutoff": ("IMU_DGYRO_CUTOFF",),
    "yaw_tq_cutoff": ("MC_YAW_TQ_CUTOFF",),
}
STOCK_ZERO = ("MC_YAWRATE_D", "MC_ROLLRATE_FF", "MC_PITCHRATE_FF", "MC_YAWRATE_FF")


def stock_values(params: Mapping[str, float], what: str = "the parameters"
                 ) -> dict[str, tuple[float, ...]] | str:
    """The law's rows from PX4's own parameters (a stock log's), read through each row's
    ``Param.stock`` names, or why not: one of them missing, or a stock term the law has not
    (:data:`STOCK_ZERO`) set to other than PX4's default 0."""
    rows = [p for p in _PARAMS if p.stock]
    missing = [n for p in rows for n in p.stock if n not in params]
    if missing:
        return f"{what} have no value of {', '.join(missing)} (PX4's stock controllers' gains)"
    nonzero = [f"{n} = {params[n]:g}" for n in STOCK_ZERO if params.get(n, 0.0) != 0.0]
    if nonzero:
        return (f"{', '.join(nonzero)}: {_NAME} has no such term (it must be PX4's default 0 "
                "for the law to be that controller)")
    return {p.name: tuple(float(params[n]) for n in p.stock) for p in rows}


_PARAMS = (
    _p("att_p", 3, "attitude P gains MC_ROLL_P, MC_PITCH_P, MC_YAW_P (1/s)", 1e-3, 100.0,
       "ATT_P", "Attitude P gain, {i}", "Proportional gain of the attitude loop "
       "(MC_ROLL_P, MC_PITCH_P, MC_YAW_P).", "1/s", 2),
    _p("yaw_weight", 1, "MC_YAW_WEIGHT", 0.01, 1.0, "YAW_W", "Yaw weight",
       "Weight of yaw against roll and pitch in the attitude error (MC_YAW_WEIGHT).", None, 2,
       ("",)),
    _p("rate_max", 3, "rate set-point limits MC_*RATE_MAX (deg/s)", 1.0, 3600.0, "RATE_MAX",
       "Rate limit, {i}", "Limit of the body-rate set-point (MC_ROLLRATE_MAX ...).", "deg/s",
       1),
    _p("rate_p", 3, "rate P gains MC_*RATE_P", 1e-4, 10.0, "RATE_P", "Rate P gain, {i}",
       "Proportional gain of the rate loop (MC_ROLLRATE_P ...).", None, 3),
    _p("rate_i", 3, "rate I gains MC_*RATE_I", 0.0, 10.0, "RATE_I", "Rate I gain, {i}",
       "Integral gain of the rate loop (MC_ROLLRATE_I ...).", None, 3),
    _p("rate_d", 2, "rate D gains MC_ROLLRATE_D, MC_PITCHRATE_D", 0.0, 1.0, "RATE_D",
       "Rate D gain, {i}", "Derivative gain of the rate loop on the low-passed angular "
       "acceleration (MC_ROLLRATE_D, MC_PITCHRATE_D).", None, 4, AXIS_SUFFIXES[:2]),
    _p("rate_k", 3, "rate controller gains MC_*RATE_K", 0.01, 10.0, "RATE_K",
       "Rate controller gain, {i}", "Overall gain K of the rate PID (MC_ROLLRATE_K ...).", None,
       3),
    _p("int_lim", 3, "integrator limits MC_RR/PR/YR_INT_LIM", 0.0, 10.0, "INT_LIM",
       "Integrator limit, {i}", "Limit of the rate integrator (MC_RR_INT_LIM ...).", None, 2),
    _p("dgyro_cutoff", 1, "D-term low-pass cutoff IMU_DGYRO_CUTOFF (Hz)", 0.1, 1000.0,
       "DGYRO_CUT", "D-term low-pass cutoff", "Cutoff of the angular acceleration low-pass "
       "of the D term (IMU_DGYRO_CUTOFF).", "Hz", 1, ("",)),
    _p("yaw_tq_cutoff", 1, "yaw torque low-pass cutoff MC_YAW_TQ_CUTOFF (Hz)", 0.01, 1000.0,
       "YAW_TQ_CUT", "Yaw torque low-pass cutoff", "Cutoff of the low-pass on the yaw "
       "torque (MC_YAW_TQ_CUTOFF).", "Hz", 2, ("",)),
    TORQUE_MAX,
    Param("torque_scale", 3, "N m per unit of normalised torque (PX4's allocator)",
          "the torque authority (from the vehicle's rotors through PX4's mixer)", None, 1e-4,
          1e3, "TQ_SCALE", AXIS_SUFFIXES, "Torque per normalised unit, {i}", "What a "
          "normalised torque of 1 makes through PX4's allocator with the vehicle's rotors "
          "(the torque authority the module divides by).", "Nm", 4),
)

_STATE = Layout((
    ("integ", 3, "rate integrator (normalised torque)"),
    ("omega_prev", 3, "previous body rates (rad/s)"),
    ("acc_f", 3, "low-passed angular acceleration (rad/s^2)"),
    ("sat_pos", 3, "1 where the previous torque saturated positive"),
    ("sat_neg", 3, "1 where the previous torque saturated negative"),
    ("yaw_f", 1, "low-passed yaw output (normalised torque)"),
))
_OUTPUTS = Layout(TORQUE_OUTPUTS + (("rate_sp", 3, "body-rate set-point (rad/s)"),))
_DERIVED = Layout((
    ("kp", 3, "attitude gains, yaw divided by the yaw weight"), ("yaw_w", 1, ""),
    ("rate_max", 3, "rad/s"), ("P", 3, "K P"), ("I", 3, "K I"), ("D", 2, "K D (roll, pitch)"),
    ("int_lim", 3, ""), ("tau_d", 1, "1 / (2 pi IMU_DGYRO_CUTOFF)"),
    ("tau_y", 1, "1 / (2 pi MC_YAW_TQ_CUTOFF)"), ("torque_max", 3, ""), ("scale", 3, ""),
))


def _values(design: Design, given: Mapping[str, Sequence[float]]) -> dict[str, Sequence[float]]:
    out: dict[str, Sequence[float]] = {k: tuple(given.get(k, v)) for k, v in DEFAULTS.items()}
    out["torque_scale"] = tuple(float(x) for x in torque_authority(design.vehicle))
    return out


def _derive(B: Any, p: Blocks) -> Blocks:
    (yw,) = p["yaw_weight"]
    k = p["rate_k"]
    return {
        "kp": [p["att_p"][0], p["att_p"][1], p["att_p"][2] / yw],
        "yaw_w": [yw],
        "rate_max": [x * DEG for x in p["rate_max"]],
        "P": [k[i] * p["rate_p"][i] for i in range(3)],
        "I": [k[i] * p["rate_i"][i] for i in range(3)],
        "D": [k[i] * p["rate_d"][i] for i in range(2)],
        "int_lim": p["int_lim"],
        "tau_d": [1.0 / (2.0 * math.pi * p["dgyro_cutoff"][0])],
        "tau_y": [1.0 / (2.0 * math.pi * p["yaw_tq_cutoff"][0])],
        "torque_max": p["torque_max"],
        "scale": p["torque_scale"],
    }


def _options(design: Design) -> dict[str, Any]:
    return {"yaw_torque_filter": True}  # MC_YAW_TQ_CUTOFF > 0 (its range)


def _init(B: Any, opts: dict[str, Any], sig: Blocks) -> Blocks:
    z = [0.0 * w for w in sig["omega"]]
    return {"integ": list(z), "omega_prev": list(sig["omega"]), "acc_f": list(z),
            "sat_pos": list(z), "sat_neg": list(z), "yaw_f": [z[0]]}


# ----------------------------------------------------------------------------- quaternions


def qmul(a: Sequence[Any], b: Sequence[Any]) -> list[Any]:
    """Hamilton product a b, w, x, y, z (designer.attitude.quat_mul's order)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return [aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw]


def conj(q: Sequence[Any]) -> list[Any]:
    return [q[0], -q[1], -q[2], -q[3]]


def dcm_z(q: Sequence[Any]) -> list[Any]:
    """Third column of R(q): the body z axis in world coordinates."""
    w, x, y, z = q
    return [2 * (w * y + x * z), 2 * (y * z - w * x), w * w - x * x - y * y + z * z]


def cross(a: Sequence[Any], b: Sequence[Any]) -> list[Any]:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def canonical(B: Any, q: Sequence[Any]) -> list[Any]:
    """q or -q, whichever has w >= 0."""
    s = 1 - 2 * B.gt(0.0, q[0])
    return [x * s for x in q]


def quat_between(B: Any, a: Sequence[Any], b: Sequence[Any]) -> list[Any]:
    """The shortest rotation taking unit vector a to b (PX4's Quatf(src, dst)); pi about an
    axis orthogonal to a (x, or y where |a_x| >= 0.9) when they are antiparallel."""
    cr = cross(a, b)
    dt = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    use_x = B.gt(0.9, B.fabs(a[0]))
    alt = cross(a, [use_x, 1 - use_x, 0.0])
    anti = B.gt(ANTIPARALLEL, dt)
    q = [select(anti, 0.0, 1.0 + dt)] + [select(anti, alt[i], cr[i]) for i in range(3)]
    n = B.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return [x / n for x in q]


def attitude_rates(B: Any, q: Sequence[Any], qd: Sequence[Any], kp: Sequence[Any],
                   yaw_w: Any) -> list[Any]:
    """AttitudeControl::update without the yaw-speed feed-forward and the limits: the rate
    set-point (rad/s) of attitude q towards qd."""
    qb = quat_between(B, dcm_z(q), dcm_z(qd))
    flip = either(B.gt(B.fabs(qb[1]), TILT_FLIP), B.gt(B.fabs(qb[2]), TILT_FLIP))
    red = qmul(qb, q)
    qd_red = [select(flip, qd[i], red[i]) for i in range(4)]
    q_mix = canonical(B, qmul(conj(qd_red), qd))
    w0 = B.fmin(B.fmax(q_mix[0], -1.0), 1.0)
    w3 = B.fmin(B.fmax(q_mix[3], -1.0), 1.0)
    yaw_q = [B.cos(yaw_w * acos(B, w0)), 0.0, 0.0, B.sin(yaw_w * B.asin(w3))]
    qe = canonical(B, qmul(conj(q), qmul(qd_red, yaw_q)))
    return [2.0 * qe[1 + i] * kp[i] for i in range(3)]


def body_rates_at(B: Any, q: Sequence[Any], eta_dot: Sequence[Any]) -> list[Any]:
    """omega = W(eta)^-1 eta' for the ZYX angles eta of q, from q's products: the yaw column
    (-sin pitch, sin roll cos pitch, cos roll cos pitch) is q^-1's dcm_z, the world z axis in
    the body frame (AttitudeControl's yaw-speed feed-forward, PX4's arithmetic), the pitch
    column (0, cos roll, -sin roll) from 2(wx + yz) and 1 - 2(x^2 + y^2), cos pitch (sin roll,
    cos roll)."""
    w, x, y, z = q
    a = 2 * (w * x + y * z)
    b = 1 - 2 * (x * x + y * y)
    n = B.fmax(B.sqrt(a * a + b * b), TINY)
    z_b = dcm_z(conj(q))
    dr, dp, dy = eta_dot
    return [dr + z_b[0] * dy, b / n * dp + z_b[1] * dy, -(a / n) * dp + z_b[2] * dy]


# ----------------------------------------------------------------------------- step


def _step(B: Any, opts: dict[str, Any], x: Blocks, sig: Blocks, h: Any,
          p: Blocks) -> tuple[Blocks, Blocks]:
    att = attitude_rates(B, sig["q"], sig["q_d"], p["kp"], p["yaw_w"][0])
    ff = body_rates_at(B, sig["q"], sig["eta_d_dot"])
    alpha = h / (h + p["tau_d"][0])  # AlphaFilter::setCutoffFreq
    nxt: Blocks = {k: [] for k, _, _ in _STATE.blocks}
    out: Blocks = {k: [] for k, _, _ in _OUTPUTS.blocks}
    for i in range(3):
        rmax = p["rate_max"][i]
        rate_sp = B.fmin(B.fmax(att[i] + ff[i], -rmax), rmax)
        om = sig["omega"][i]
        raw = (om - x["omega_prev"][i]) / h
        acc_f = x["acc_f"][i] + alpha * (raw - x["acc_f"][i])
        err = rate_sp - om
        u = p["P"][i] * err + x["integ"][i]
        if i < 2:
            u = u - p["D"][i] * acc_f
        if i == 2 and opts["yaw_torque_filter"]:
            yaw_f = x["yaw_f"][0] + h / (h + p["tau_y"][0]) * (u - x["yaw_f"][0])
            nxt["yaw_f"].append(yaw_f)
            u = yaw_f
        elif i == 2:
            nxt["yaw_f"].append(x["yaw_f"][0])
        # RateControl::updateIntegral: anti-windup on saturation, i_factor, limit
        hold = either(x["sat_pos"][i] * B.gt(err, 0.0), x["sat_neg"][i] * B.gt(0.0, err))
        err_i = (1 - hold) * err
        ratio = err_i / I_RANGE
        i_factor = B.fmax(0.0, 1.0 - ratio * ratio)
        lim = p["int_lim"][i]
        integ = B.fmin(B.fmax(x["integ"][i] + i_factor * p["I"][i] * err_i * h, -lim), lim)
        scale, tmax = p["scale"][i], p["torque_max"][i]
        cmd = u * scale
        torque = B.fmin(B.fmax(B.fmin(B.fmax(u, -1.0), 1.0) * scale, -tmax), tmax)
        nxt["integ"].append(integ)
        nxt["omega_prev"].append(om)
        nxt["acc_f"].append(acc_f)
        nxt["sat_pos"].append(1 - B.gt(tmax, cmd))
        nxt["sat_neg"].append(1 - B.gt(cmd, -tmax))
        out["torque"].append(torque)
        out["torque_cmd"].append(cmd)
        out["rate_sp"].append(rate_sp)
    return nxt, out


PX4_CASCADE = Law(name=_NAME, title="PX4 attitude P + rate PID cascade", params=_PARAMS,
                  state=_STATE, outputs=_OUTPUTS, options=_options, init=_init, step=_step,
                  values=_values, derive=_derive, derived=_DERIVED)
