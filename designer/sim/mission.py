"""The ``mission`` scenario: the SIH flights' auto mission as the attitude loop sees it.

``designer fly --experiment mission`` flies, in PX4 SIH: on the ground, takeoff to 5 m, hover
15 s, a reposition 5 m north with a +90 deg yaw turn, hover 10 s, land, on the ground.  PX4's
position controller then makes the attitude set-points.  The simulator has no position loop, so
:func:`mission` builds what it hands the attitude loop, phase by phase:

* **landed** before the takeoff and after the touchdown: the module layer's ``landed`` input
  set (the core gives zero torque and re-initialises), the vehicle at rest on the ground (the
  compiled kernel holds its body rates at zero);
* **takeoff** and **landing**: level set-points for the climb at ``MPC_TKO_SPEED`` and the
  descent at ``MPC_LAND_SPEED`` (PX4 main's defaults, 1.5 and 0.7 m/s, 5 m);
* **move**: the tilt of PX4's auto trajectory to a target 5 m north (:func:`approach`: the
  speed set-point ``MPC_XY_TRAJ_P`` 0.5 /s x the distance left, at most ``MPC_XY_CRUISE``
  5 m/s, tracked within ``MPC_ACC_HOR`` 3 m/s^2 and ``MPC_JERK_AUTO`` 4 m/s^3: a quick start
  and a slow creep to the target, as flown), rotated into the yawing body, with the yaw turn
  at ``MPC_YAWRAUTO_ACC`` 20 deg/s^2 up to ``MPC_YAWRAUTO_MAX`` 60 deg/s, its rate as
  ``yaw_sp_move_rate``; the move ends 0.3 m from the target (``designer fly``'s test), the
  creep goes on in the hold after it;
* on every airborne phase, the **wander** of PX4's position loop (it closes on the EKF's
  noisy estimates): a random roll and pitch set-point with the spectrum of the SIH logs'
  hovers, given per octave band (:data:`WANDER_EDGES`, :data:`WANDER_RMS`, measured by
  :func:`wander_spectrum`; tests/test_mission.py re-measures them from ../shared/data/ulog);
  the yaw set-point does not wander (it is held in the logs' hovers).

The set-points reach the core through the PX4 feed (:mod:`designer.sim.feed`) at
:data:`SETPOINT_RATE_HZ`, the rate of PX4's position controller in SIH (one set-point per
``vehicle_local_position``).  :func:`phase_metrics` gives each phase's attitude-error RMS and
peak and the normalised torque's variation per second, as ``designer log --replay`` does for a
flight.  Not modelled: the position loop's response to the attitude actually flown (the
set-points are open loop), ground effect, the thrust.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from designer.attitude import attitude_error, quaternion_from_euler
from designer.design import Design
from designer.geometry import torque_authority
from designer.signals import Interval, hold, in_intervals, total_variation
from designer.sim.scenarios import Scenario

DEG = math.pi / 180.0
G = 9.80665
SETPOINT_RATE_HZ = 125.0  # PX4's position controller in SIH: one set-point per local position
ALTITUDE = 5.0  # m, designer fly's TAKEOFF_ALT
# PX4 main's defaults (parameter reference of 02e73e3b)
TKO_SPEED, LAND_SPEED = 1.5, 0.7  # m/s: MPC_TKO_SPEED, MPC_LAND_SPEED
ACC_HOR, JERK_AUTO, XY_CRUISE = 3.0, 4.0, 5.0  # MPC_ACC_HOR, MPC_JERK_AUTO, MPC_XY_CRUISE
XY_TRAJ_P = 0.5  # 1/s, MPC_XY_TRAJ_P: the auto trajectory's speed per metre left
ARRIVED = 0.3  # m from the target: designer fly's "moved" (then it holds 10 s)
YAW_ACC, YAW_MAX = 20.0 * DEG, 60.0 * DEG  # MPC_YAWRAUTO_ACC, MPC_YAWRAUTO_MAX
# designer fly's mission: the holds around the move, the ground before and after
GROUND, HOVER_BEFORE, HOVER_AFTER = 2.0, 15.0, 10.0  # s
SETTLE = 1.5  # s after a climb, a move or a descent before the next phase (PX4's settling)
MOVE, YAW_TURN = 5.0, 90.0 * DEG  # m north, rad
# the position loop's set-point wander: RMS per octave band (deg; roll, pitch) between the
# edges (Hz), the median of the six hovers of the three SIH logs (wander_spectrum)
WANDER_EDGES = (0.0625, 0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 31.25, 62.5)
WANDER_RMS = (
    (0.55, 0.57, 0.48, 0.31, 0.30, 0.30, 0.28, 0.24, 0.17, 0.13),
    (0.22, 0.21, 0.21, 0.16, 0.11, 0.09, 0.08, 0.07, 0.05, 0.04),
)
PHASES = ("takeoff", "hover", "move", "landing")


def band_rms(x: np.ndarray, fs: float, edges: tuple[float, ...] = WANDER_EDGES) -> np.ndarray:
    """RMS of the columns of ``x`` (sampled at ``fs``) in each band [edges[i], edges[i+1]):
    the periodogram of the linearly detrended, Hann-windowed columns (the window's power
    restored), summed over the band: (bands, columns)."""
    x = np.asarray(x, float)
    n = x.shape[0]
    s = np.arange(n) - (n - 1) / 2.0
    x = x - x.mean(axis=0) - np.outer(s, (s @ (x - x.mean(axis=0))) / (s @ s))
    w = np.hanning(n)
    f = np.fft.rfftfreq(n, 1.0 / fs)
    p = np.abs(np.fft.rfft(x * w[:, None], axis=0)) ** 2 * (2.0 / n ** 2 / np.mean(w ** 2))
    if n % 2 == 0:
        p[-1] /= 2.0
    return np.array([np.sqrt(p[(f >= lo) & (f < hi)].sum(axis=0))
                     for lo, hi in zip(edges[:-1], edges[1:], strict=True)])


def wander_spectrum(t: np.ndarray, eta_d: np.ndarray, hovers: list[Interval],
                    fs: float = SETPOINT_RATE_HZ) -> np.ndarray:
    """(hovers, bands, 2): the roll and pitch set-point's RMS per band of :data:`WANDER_EDGES`
    in degrees over each hover interval, the set-point held on a grid of ``fs``."""
    return np.array([band_rms(np.degrees(hold(t, eta_d[:, :2], np.arange(lo, hi, 1.0 / fs),
                                              first_held=True)), fs) for lo, hi in hovers])


def wander(k: int, fs: float, seed: int, rms_deg: tuple = WANDER_RMS,
           edges: tuple[float, ...] = WANDER_EDGES) -> np.ndarray:
    """(k, 2) rad: a random roll and pitch set-point with the given RMS per band (random
    phases, each band's power exact over the k samples at ``fs``)."""
    rng = np.random.default_rng([seed, 0x3155])
    f = np.fft.rfftfreq(k, 1.0 / fs)
    spec = np.zeros((f.size, 2), dtype=complex)
    for b, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
        m = (f >= lo) & (f < hi) & (f > 0) & (f < fs / 2)
        if not m.any():
            continue
        c = rng.normal(size=(m.sum(), 2)) + 1j * rng.normal(size=(m.sum(), 2))
        power = (np.abs(c) ** 2).sum(axis=0) * 2.0 / k ** 2  # the band's mean square
        spec[m] = c * np.array([rms_deg[a][b] for a in range(2)]) * DEG / np.sqrt(power)
    return np.fft.irfft(spec, n=k, axis=0)


def s_curve(distance: float, a_max: float, j_max: float, v_max: float, h: float
            ) -> np.ndarray:
    """Acceleration samples (step h) of a jerk-limited rest-to-rest move of ``distance``:
    jerk +-j_max, acceleration within a_max, the cruise speed the largest <= v_max that fits."""
    def legs(v: float) -> tuple[float, float]:  # (jerk time, constant-acceleration time)
        a = min(a_max, math.sqrt(v * j_max))
        return a / j_max, max(0.0, v / a - a / j_max)

    def ramp_distance(v: float) -> float:
        tj, ta = legs(v)
        return v * (ta + 2.0 * tj)  # speeding up and slowing down (symmetric)

    lo, hi = 0.0, v_max
    if ramp_distance(v_max) > distance:
        for _ in range(100):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if ramp_distance(mid) <= distance else (lo, mid)
        v = lo
    else:
        v = v_max
    tj, ta = legs(v)
    cruise = (distance - ramp_distance(v)) / v
    up = [(tj, j_max), (ta, 0.0), (tj, -j_max)]
    seq = up + [(cruise, 0.0)] + [(d, -j) for d, j in up]
    ends = np.cumsum([d for d, _ in seq])
    t = np.arange(int(math.ceil(ends[-1] / h)) + 1) * h
    acc = np.zeros_like(t)
    start = 0.0
    base = 0.0
    for (d, j), end in zip(seq, ends, strict=True):  # exact integral of the piecewise jerk
        m = (t >= start) & (t < end)
        acc[m] = base + j * (t[m] - start)
        base += j * d
        start = end
    return acc


def approach(distance: float, a_max: float, j_max: float, v_max: float, traj_p: float,
             h: float) -> tuple[np.ndarray, int]:
    """(acceleration samples of step h, the sample where ``distance - ARRIVED`` is passed):
    PX4's auto trajectory to a target ``distance`` ahead, as modelled here: the speed
    set-point min(v_max, traj_p x the distance left), tracked time-optimally within the
    acceleration a_max and the jerk j_max (the acceleration aimed at is
    sqrt(2 j_max |speed error|), so it reaches the speed as it reaches zero); it ends within
    5 cm of the target and 5 cm/s."""
    x = v = a = 0.0
    acc, arrived = [], -1
    for k in range(int(60.0 / h)):
        left = distance - x
        if arrived < 0 and left < ARRIVED:
            arrived = k
        if left < 0.05 and abs(v) < 0.05:
            break
        e = min(v_max, traj_p * left) - v
        aim = math.copysign(min(a_max, math.sqrt(2.0 * j_max * abs(e))), e)
        a += min(max(aim - a, -j_max * h), j_max * h)
        v += a * h
        x += v * h
        acc.append(a)
    return np.array(acc), arrived


def yaw_turn(angle: float, acc: float, rate_max: float, h: float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(yaw, rate, acceleration) samples of a rest-to-rest turn by ``angle`` with acceleration
    +-acc and the rate within rate_max."""
    w = min(rate_max, math.sqrt(abs(angle) * acc))
    ta = w / acc
    tc = max(0.0, abs(angle) / w - ta)
    T = 2.0 * ta + tc
    t = np.arange(int(math.ceil(T / h)) + 1) * h
    a = np.where(t < ta, acc, np.where(t < ta + tc, 0.0, np.where(t < T, -acc, 0.0)))
    rate = np.clip(np.minimum(acc * t, np.minimum(w, acc * (T - t))), 0.0, None)
    yaw = np.empty_like(t)
    yaw[0] = 0.0
    yaw[1:] = np.cumsum(0.5 * (rate[1:] + rate[:-1]) * h)
    yaw = np.minimum(yaw, abs(angle))
    s = math.copysign(1.0, angle)
    return s * yaw, s * rate, s * a


@dataclass(frozen=True)
class MissionScenario(Scenario):
    """The mission: a sampled reference, the landed samples, the phases (name, start, stop)."""

    phases: tuple[tuple[str, float, float], ...] = ()
    seed: int = 0  # the wander's
    setpoint_rate_hz: float = SETPOINT_RATE_HZ
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def intervals(self, name: str) -> list[Interval]:
        return [(a, b) for n, a, b in self.phases if n == name]

    def landed(self, design: Design) -> np.ndarray | None:
        """(K,) bool: the samples on the ground."""
        return in_intervals(self.times(design), self.intervals("landed"))

    def plant_overrides(self) -> dict[str, object]:
        return {"feed": "px4", "setpoint_rate_hz": self.setpoint_rate_hz}

    def reference(self, design: Design) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        key = (design.digest(), design.dt)
        if key not in self._cache:
            self._cache[key] = _profile(self, design)
        return self._cache[key]


def _placed(k: int, start: float, h: float, x: np.ndarray, sign: float = 1.0) -> np.ndarray:
    """(k,): ``sign`` x the samples ``x`` from the sample of time ``start`` on, zero elsewhere
    (cut at k)."""
    out = np.zeros(k)
    i = int(round(start / h))
    n = max(0, min(x.size, k - i))
    out[i:i + n] = sign * x[:n]
    return out


def _profile(sc: MissionScenario, design: Design) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    h = design.dt
    k = sc.times(design).size
    eta, rate, acc = np.zeros((k, 3)), np.zeros((k, 3)), np.zeros((k, 3))
    (move0, _), = sc.intervals("move")
    an = _placed(k, move0, h, approach(MOVE, ACC_HOR, JERK_AUTO, XY_CRUISE, XY_TRAJ_P, h)[0])
    yaw, yrate, yacc = yaw_turn(YAW_TURN, YAW_ACC, YAW_MAX, h)
    rate[:, 2], acc[:, 2] = _placed(k, move0, h, yrate), _placed(k, move0, h, yacc)
    yaw_all = _placed(k, move0, h, yaw)
    yaw_all[int(round(move0 / h)) + yaw.size:] = yaw[-1]
    ax = an * np.cos(yaw_all)  # the world's north acceleration in the yawed frame
    ay = -an * np.sin(yaw_all)
    pitch = -np.arctan2(ax, G)
    roll = np.arctan2(ay * np.cos(pitch), G)
    air = ~sc.landed(design)
    w = wander(k, 1.0 / h, sc.seed) * air[:, None]
    eta[:, 0], eta[:, 1], eta[:, 2] = roll + w[:, 0], pitch + w[:, 1], yaw_all
    eta[:, 2] = np.arctan2(np.sin(eta[:, 2]), np.cos(eta[:, 2]))
    return eta, rate, acc


def _seconds(samples: int, h: float) -> float:
    return samples * h + SETTLE


def mission(seed: int = 0) -> MissionScenario:
    """The SIH flights' mission (module docstring), its wander drawn with ``seed``."""
    h = 1e-3
    climb = _seconds(s_curve(ALTITUDE, ACC_HOR, JERK_AUTO, TKO_SPEED, h).size, h)
    descent = _seconds(s_curve(ALTITUDE, ACC_HOR, JERK_AUTO, LAND_SPEED, h).size, h)
    move = max(approach(MOVE, ACC_HOR, JERK_AUTO, XY_CRUISE, XY_TRAJ_P, h)[1],
               yaw_turn(YAW_TURN, YAW_ACC, YAW_MAX, h)[0].size) * h  # then the 10 s hold
    spans = [("landed", GROUND), ("takeoff", climb), ("hover", HOVER_BEFORE), ("move", move),
             ("hover", HOVER_AFTER), ("landing", descent), ("landed", GROUND)]
    phases, t = [], 0.0
    for name, d in spans:
        phases.append((name, t, t + d))
        t += d
    return MissionScenario(
        name="mission", duration=t, initial_attitude=(0.0, 0.0, 0.0), filter=False,
        metric_window=(GROUND, t - GROUND), phases=tuple(phases), seed=seed,
        description="the SIH flights' mission: on the ground, takeoff to 5 m, hover 15 s, "
        "5 m north with a +90 deg yaw turn, hover 10 s, land, on the ground; the position "
        "loop's set-point wander of the SIH logs; through the PX4 feed")


def kinematics(sc: MissionScenario, h: float) -> dict[str, np.ndarray]:
    """The mission's translation on a grid of step h (``t``, NED ``z``, ``vz``, horizontal
    speed ``vxy``, ``yaw_rate``): the climb, the move and the descent as jerk-limited moves
    (the vertical ones with the horizontal acceleration and jerk limits and PX4's climb and
    descent speeds), for finding its phases by the rule a flight's are found."""
    k = int(round(sc.duration / h))
    starts = {n: a for n, a, _ in reversed(sc.phases)}  # each name's first start
    az = (_placed(k, starts["takeoff"], h, s_curve(ALTITUDE, ACC_HOR, JERK_AUTO, TKO_SPEED, h),
                  -1.0)
          + _placed(k, starts["landing"], h, s_curve(ALTITUDE, ACC_HOR, JERK_AUTO, LAND_SPEED,
                                                     h)))
    axy = _placed(k, starts["move"], h,
                  approach(MOVE, ACC_HOR, JERK_AUTO, XY_CRUISE, XY_TRAJ_P, h)[0])
    yr = _placed(k, starts["move"], h, yaw_turn(YAW_TURN, YAW_ACC, YAW_MAX, h)[1])
    t = np.arange(k) * h
    vz, vxy = np.cumsum(az) * h, np.cumsum(axy) * h
    return {"t": t, "z": np.cumsum(vz) * h, "vz": vz, "vxy": np.abs(vxy), "yaw_rate": yr}


def flight_record(res: Any, design: Design, eta_d: np.ndarray, t0: float = 0.0
                  ) -> dict[str, np.ndarray]:
    """Flight 0 of a recorded SimResult as the phase metrics read it: ``t`` (shifted by t0), the
    attitude ``err`` against ``eta_d`` and the ``torque`` in PX4's normalised units."""
    rec = res.extra["record"]
    err = attitude_error(quaternion_from_euler(rec["eta"][:, 0]), quaternion_from_euler(eta_d))
    torque = rec["torque"][:, 0] / np.asarray(torque_authority(design.vehicle))
    return {"t": t0 + res.extra["t"], "err": err, "torque": torque}


def phase_metrics(t: np.ndarray, err: np.ndarray, t_tq: np.ndarray, tq: np.ndarray,
                  iv: list[Interval]) -> dict[str, np.ndarray] | None:
    """Over the intervals ``iv``: attitude-error RMS and peak (per axis), the torque's total
    variation per second, the seconds; None when they hold fewer than two samples."""
    dur = sum(b - a for a, b in iv)
    m = in_intervals(t, iv)
    if dur <= 0 or m.sum() < 2:
        return None
    return {"err_rms": np.sqrt(np.mean(err[m] ** 2, axis=0)),
            "err_max": np.abs(err[m]).max(axis=0),
            "torque_tv": total_variation(t_tq, tq, iv) / dur, "seconds": np.array(dur)}
