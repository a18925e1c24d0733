"""Flight phases and control metrics of a PX4 log.

Definitions (times in s from the log start; every topic is held, zero-order, between samples):

* **armed**: ``vehicle_status.arming_state == 2`` (ARMED).
* **airborne**: armed and not ``vehicle_land_detected.landed`` (landed is assumed before its
  first sample).  Every metric below is evaluated over the airborne intervals only; without
  ``vehicle_status`` the window is "not landed", without the land detector "armed".
* **takeoff**, **hover**, **landing**: from ``vehicle_local_position`` z, vx, vy, vz and
  heading, interpolated on a 10 Hz grid over each airborne interval and smoothed by a centred
  1 s moving average; h is the height above the lift-off point, H its maximum.  *Takeoff* runs
  from lift-off until the climb rate falls below 0.15 m/s after h first reached H/2.
  *Landing* runs from the last time the sink rate rose above 0.15 m/s before h last fell
  below H/2, to touch-down (the end of the airborne interval).  A flight with H < 0.5 m has
  neither.  *Hover* is the airborne time between them where |vz| < 0.3 m/s, horizontal
  speed < 1 m/s, |yaw rate| < 10 deg/s and neither ``ground_contact`` nor ``maybe_landed``
  is set, in runs of at least 2 s.
* **attitude error**: the ZYX Euler angles (roll, pitch, yaw) of the error quaternion
  ``q_e = conj(q_d) * q`` (body frame, setpoint to estimate), with ``vehicle_attitude.q`` at its
  own timestamps and ``vehicle_attitude_setpoint.q_d`` held onto them (zero-order; samples
  whose setpoint is older than 1 s, as in acro mode, are left out); RMS and max of |e| per axis
  in degrees, and the RMS of the error rotation angle ``2 acos|w_e|``.
* **ISE**: ``sum_k e_k^2 dt_k`` per axis (rad^2 s), dt_k the interval to the next attitude
  sample, capped at 10 median intervals (logging dropouts).
* **IADU** of ``vehicle_torque_setpoint.xyz``: ``sum_k |u_k - u_(k-1)|`` per axis over
  consecutive airborne samples (normalised units; times the design's torque authority, N m);
  **torque TV/s** is IADU over the airborne time.
* **motor TV/s**: ``sum_m sum_k |u_m,k - u_m,(k-1)| / (n_motors T_airborne)`` over the rotors
  present in ``actuator_motors.control`` (a column that is NaN throughout is unused): the mean
  per-motor total variation per second.  **Saturated**: the fraction of airborne samples with
  any rotor within 0.001 of its range ([0, 1], [-1, 1] for a reversible motor).
* **oscillation**: per axis, the Welch PSD (Hann, 2 s windows, 50 % overlap, linear detrend
  per window) of the torque setpoint and of the attitude error (deg) over the hover runs
  resampled uniformly at their median rate (at least 3 windows, i.e. 4 s of hover, needed).
  A peak is a local maximum between 1 Hz and 0.8 Nyquist whose PSD is at least 10 times
  (10 dB) the broadband level, the median PSD of the bins 3 to 10 bins either side of it (its
  Hann main lobe excluded).  The dominant oscillation is the significant peak of largest
  amplitude, ``sqrt(2 sum P df)`` over its main lobe (+-2 bins): the amplitude of the
  equivalent sinusoid.  Frequency by log-parabolic interpolation; "none" without a peak.
* **logging rates**: each topic a metric needs (``vehicle_attitude``,
  ``vehicle_torque_setpoint``, ``actuator_motors``) at its median airborne sampling rate,
  against the rate loop's: the gyro's (``vehicle_imu_status.gyro_rate_hz``) capped by
  ``IMU_GYRO_RATEMAX``, for the attitude also by the estimator's ``IMU_INTEG_RATE`` (without
  them, the fastest of those topics).  A topic logged below 0.8 of it is a warning: its
  variations (IADU, TV/s) read low and its oscillations above half its rate are unseen (PX4's
  default SDLOG_PROFILE 131 logs the torque setpoint at 50 Hz and the motors at 10 Hz;
  docs/px4.md says how to log at full rate).
* **failsafe**: ``vehicle_status.failsafe``; **failure detector**: the bits of
  ``vehicle_status.failure_detector_status`` and the ``fd_*`` flags of
  ``failure_detector_status``; **messages**: logged messages of level warning or worse.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from designer.attitude import attitude_error, quat_mul
from designer.flightlog.reading import WARNING, FlightLog, Message
from designer.signals import (
    MIN_WINDOWS,
    WELCH_WINDOW,
    Interval,
    Spectrum,
    hold,
    in_intervals,
    spectrum,
    total_variation,
)

ARMED = 2
H_MIN = 0.5  # m, least height for a takeoff and a landing
V_CLIMB_END = 0.15  # m/s, climb (sink) rate ending a takeoff (starting a landing)
V_HOVER_Z, V_HOVER_XY = 0.3, 1.0  # m/s
YAW_RATE_HOVER = np.radians(10.0)  # rad/s
HOVER_MIN = 2.0  # s, shortest hover run
GRID_HZ, SMOOTH_S = 10.0, 1.0
SAT_MARGIN = 1e-3
SETPOINT_MAX_AGE = 1.0  # s: older held setpoints (e.g. acro, rate offboard) are not compared
SHORT_HOVER = f"hover < {(MIN_WINDOWS + 1) * WELCH_WINDOW / 2:g} s"
NAV_STATES = {
    0: "manual", 1: "altitude", 2: "position", 3: "mission", 4: "hold", 5: "rtl",
    6: "position slow", 10: "acro", 12: "descend", 13: "termination", 14: "offboard",
    15: "stabilized", 17: "takeoff", 18: "land", 19: "follow", 20: "precland", 21: "orbit",
    22: "vtol takeoff",
}
FD_BITS = ("roll", "pitch", "alt", "ext", "arm_escs", "battery", "imbalanced_prop", "motor")
SLOW_LOGGING = 0.8  # a metric's topic logged below this fraction of the loop's rate: a warning
RATE_TOPICS = {  # topic -> what reads wrong when it is logged slower than the loop
    "vehicle_attitude": "the attitude error's max and its oscillations above {nyq:g} Hz are "
                        "missed",
    "vehicle_torque_setpoint": "torque IADU and TV/s read low, oscillations above {nyq:g} Hz "
                               "unseen",
    "actuator_motors": "motor TV/s reads low, saturation can be missed",
}
FULL_RATE_HINT = ("log at full rate: SDLOG_PROFILE with its high-rate bit (16), e.g. 147, "
                  "then reboot (docs/px4.md)")


# ---------------------------------------------------------------- intervals

def state_intervals(t: np.ndarray, flag: np.ndarray, t_end: float) -> list[Interval]:
    """Intervals where a zero-order-held boolean event stream is true (until ``t_end``)."""
    flag = np.asarray(flag, dtype=bool)
    out: list[Interval] = []
    start = None
    for ti, f in zip(np.asarray(t, dtype=float), flag, strict=True):
        if f and start is None:
            start = ti
        elif not f and start is not None:
            out.append((start, ti))
            start = None
    if start is not None and t_end > start:
        out.append((start, t_end))
    return out


def intersect(a: list[Interval], b: list[Interval]) -> list[Interval]:
    """Intersection of two sorted lists of disjoint intervals."""
    out: list[Interval] = []
    i = j = 0
    while i < len(a) and j < len(b):
        lo, hi = max(a[i][0], b[j][0]), min(a[i][1], b[j][1])
        if hi > lo:
            out.append((lo, hi))
        if a[i][1] < b[j][1]:
            i += 1
        else:
            j += 1
    return out


def complement(a: list[Interval], t0: float, t1: float) -> list[Interval]:
    """[t0, t1] minus the intervals."""
    out, cur = [], t0
    for lo, hi in a:
        if lo > cur:
            out.append((cur, lo))
        cur = max(cur, hi)
    if t1 > cur:
        out.append((cur, t1))
    return out


def total(intervals: list[Interval]) -> float:
    return float(sum(hi - lo for lo, hi in intervals))


# ---------------------------------------------------------------- phases

@dataclass
class Phases:
    """Flight phases, each a list of (start, end) in s; None when not determinable."""

    armed: list[Interval] | None
    airborne: list[Interval]
    takeoff: list[Interval] | None
    hover: list[Interval] | None
    landing: list[Interval] | None
    modes: list[str] | None
    window: str  # how the airborne window was decided
    missing: dict[str, str] = field(default_factory=dict)  # phase -> reason


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last + 1) index pairs of the true runs of a boolean array."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def smooth(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average over n samples, normalised at the edges."""
    n = min(n, len(x))  # an airborne moment shorter than the window: its own mean
    if n <= 1:
        return np.asarray(x, dtype=float)
    k = np.ones(n)
    return np.convolve(x, k, mode="same") / np.convolve(np.ones_like(x), k, mode="same")


def detect_phases(g: np.ndarray, z: np.ndarray, vz: np.ndarray, vxy: np.ndarray,
                  yaw_rate: np.ndarray, ground: np.ndarray | None = None
                  ) -> tuple[Interval | None, list[Interval], Interval | None]:
    """Takeoff, hover runs and landing of one airborne interval sampled on a uniform grid
    ``g`` (smoothed NED z and vz, horizontal speed, yaw rate; ``ground``: ground contact or
    maybe-landed held on the grid); the rules are in the module docstring."""
    dt = float(g[1] - g[0]) if g.size > 1 else 0.0
    end = float(g[-1]) + dt
    h = -(z - z[0])
    takeoff = landing = None
    lo, hi = 0, g.size
    if h.max() >= H_MIN:
        above = np.flatnonzero(h >= 0.5 * h.max())
        slow = np.flatnonzero(-vz[above[0]:] < V_CLIMB_END)
        lo = above[0] + slow[0] if slow.size else g.size
        takeoff = (float(g[0]), float(g[lo]) if lo < g.size else end)
        slow = np.flatnonzero(vz[lo:above[-1] + 1] < V_CLIMB_END)
        hi = lo + slow[-1] + 1 if slow.size else lo
        landing = (float(g[hi]), end) if hi < g.size else None
    still = (np.abs(vz) < V_HOVER_Z) & (vxy < V_HOVER_XY) & (np.abs(yaw_rate) < YAW_RATE_HOVER)
    if ground is not None:
        still &= ~ground
    still[:lo] = False
    still[hi:] = False
    hover = [(float(g[a]), float(g[b]) if b < g.size else end) for a, b in _runs(still)
             if (b - a) * dt >= HOVER_MIN]
    return takeoff, hover, landing


def flight_phases(log: FlightLog) -> Phases:
    """Armed, airborne, takeoff, hover and landing intervals of a log."""
    t_end = log.duration
    missing: dict[str, str] = {}
    vs, ld = log.topic("vehicle_status"), log.topic("vehicle_land_detected")
    armed = modes = None
    if vs is not None and "arming_state" in vs:
        armed = state_intervals(vs["t"], vs["arming_state"] == ARMED, t_end)
        if "nav_state" in vs:
            modes = []
            in_armed = in_intervals(vs["t"], armed)
            for n in vs["nav_state"][in_armed]:
                name = NAV_STATES.get(int(n), f"nav {int(n)}")
                if not modes or modes[-1] != name:
                    modes.append(name)
    else:
        missing["armed"] = "no topic vehicle_status"
    ground = None
    if ld is not None and "landed" in ld:
        flying = state_intervals(ld["t"], ld["landed"] == 0, t_end)
        contact = np.zeros(len(ld["t"]), dtype=bool)
        for k in ("ground_contact", "maybe_landed"):
            contact |= np.asarray(ld.get(k, contact), dtype=bool)
        ground = state_intervals(ld["t"], contact, t_end)
    else:
        flying = None
        missing["landed"] = "no topic vehicle_land_detected"
    armed = None if armed is None else [(max(lo, 0.0), hi) for lo, hi in armed if hi > 0]
    if armed is not None and flying is not None:
        airborne, window = intersect(armed, flying), "armed and not landed"
    elif armed is not None:
        airborne, window = armed, "armed (no topic vehicle_land_detected)"
    elif flying is not None:
        airborne, window = flying, "not landed (no topic vehicle_status)"
    else:
        airborne = [(0.0, t_end)]
        window = "whole log (no topics vehicle_status, vehicle_land_detected)"
    takeoff = hover = landing = None
    lp = log.topic("vehicle_local_position")
    if lp is None or not {"z", "vx", "vy", "vz"} <= lp.keys():
        missing["phases"] = "no topic vehicle_local_position"
    else:
        takeoff, hover, landing = [], [], []
        heading = np.unwrap(np.nan_to_num(lp.get("heading", np.zeros_like(lp["vz"]))))
        n_smooth = int(round(SMOOTH_S * GRID_HZ))
        for a, b in airborne:
            g = np.arange(a, b, 1.0 / GRID_HZ)
            if g.size < 2:
                continue
            z, vz, vx, vy, yaw = (smooth(np.interp(g, lp["t"], np.nan_to_num(x)), n_smooth)
                                  for x in (lp["z"], lp["vz"], lp["vx"], lp["vy"], heading))
            to, hv, la = detect_phases(g, z, vz, np.hypot(vx, vy), np.gradient(yaw, g),
                                       None if ground is None else in_intervals(g, ground))
            takeoff += [(to[0], min(to[1], b))] if to else []
            hover += [(lo, min(hi, b)) for lo, hi in hv]
            landing += [(la[0], b)] if la else []
    return Phases(armed, airborne, takeoff, hover, landing, modes, window, missing)


# ---------------------------------------------------------------- attitude

def _columns(topic: dict[str, np.ndarray], name: str, n: int) -> np.ndarray:
    return np.stack([np.asarray(topic[f"{name}[{i}]"], dtype=float) for i in range(n)], axis=-1)


@dataclass
class AttitudeSeries:
    """Estimate and held setpoint at the attitude timestamps (finite samples only)."""

    t: np.ndarray
    q: np.ndarray
    q_d: np.ndarray
    err: np.ndarray  # rad, (N, 3)


def attitude_series(log: FlightLog) -> AttitudeSeries | str:
    """The attitude-error series, or the reason it cannot be formed."""
    att, sp = log.topic("vehicle_attitude"), log.topic("vehicle_attitude_setpoint")
    if att is None:
        return "no topic vehicle_attitude"
    if sp is None or "q_d[0]" not in sp:
        return "no topic vehicle_attitude_setpoint"
    t = att["t"]
    q = _columns(att, "q", 4)
    q_d = np.stack([hold(sp["t"], c, t) for c in _columns(sp, "q_d", 4).T], axis=-1)
    age = t - hold(sp["t"], sp["t"], t)
    ok = np.isfinite(q).all(1) & np.isfinite(q_d).all(1) & (np.linalg.norm(q_d, axis=1) > 0.5)
    ok &= age <= SETPOINT_MAX_AGE
    if not ok.any():
        return "no finite, current vehicle_attitude_setpoint.q_d"
    return AttitudeSeries(t[ok], q[ok], q_d[ok], attitude_error(q[ok], q_d[ok]))


# ---------------------------------------------------------------- logging rates

def _median_rate(t: np.ndarray, air: list[Interval]) -> float | None:
    """Median sampling rate (Hz) of a topic over the airborne time (else the whole log)."""
    m = in_intervals(t, air) if air else np.zeros(t.size, dtype=bool)
    ts = t[m] if m.sum() >= 3 else t
    dt = np.diff(ts)
    dt = dt[dt > 0]
    return float(1.0 / np.median(dt)) if dt.size else None


def loop_rate(log: FlightLog, rates: dict[str, float]) -> tuple[float, str] | None:
    """The rate loop's rate (Hz) and where it comes from: the gyro's rate capped by
    IMU_GYRO_RATEMAX (PX4 runs its rate loop on every vehicle_angular_velocity sample), else
    the fastest logged metric topic (``rates``); None when nothing tells."""
    imu = log.topic("vehicle_imu_status")
    gyro = None
    if imu is not None and "gyro_rate_hz" in imu:
        g = np.asarray(imu["gyro_rate_hz"], dtype=float)
        g = g[np.isfinite(g) & (g > 0)]
        gyro = float(np.median(g)) if g.size else None
    cap = log.params.get("IMU_GYRO_RATEMAX")
    cap = cap if cap is not None and cap > 0 else None
    if gyro is not None and cap is not None:
        return (min(gyro, cap), f"gyro {gyro:.4g} Hz" + (f", IMU_GYRO_RATEMAX {cap:g}"
                                                        if cap < gyro else ""))
    if gyro is not None:
        return gyro, f"gyro {gyro:.4g} Hz"
    if cap is not None:
        return cap, f"IMU_GYRO_RATEMAX {cap:g}, an upper bound"
    if rates:
        return max(rates.values()), "the fastest logged control topic"
    return None


def logging_warnings(log: FlightLog, air: list[Interval]) -> tuple[dict[str, float], list[str]]:
    """Each metric topic's logged rate, and a warning per topic logged below SLOW_LOGGING of
    the loop's rate (:func:`loop_rate`; the attitude's also capped by IMU_INTEG_RATE)."""
    rates = {}
    for name in RATE_TOPICS:
        tp = log.topic(name)
        r = None if tp is None else _median_rate(tp["t"], air)
        if r is not None:
            rates[name] = r
    loop = loop_rate(log, rates)
    if loop is None:
        return rates, []
    out = []
    for name, r in rates.items():
        ref, why = loop
        est = log.params.get("IMU_INTEG_RATE")
        if name == "vehicle_attitude" and est is not None and 0 < est < ref:
            ref, why = est, f"{why}; the estimator's IMU_INTEG_RATE {est:g}"
        if r < SLOW_LOGGING * ref:
            profile = log.params.get("SDLOG_PROFILE")
            out.append(f"{name} logged at {r:.3g} Hz, below the {ref:.4g} Hz loop ({why}"
                       + (f"; SDLOG_PROFILE {profile:g}" if profile is not None else "")
                       + f"): {RATE_TOPICS[name].format(nyq=round(r / 2, 1))}; "
                       + FULL_RATE_HINT)
    return rates, out


# ---------------------------------------------------------------- per log

@dataclass
class LogMetrics:
    """Everything ``designer log`` prints for one log; a str in place of a value is the
    reason it is not available."""

    log: FlightLog
    phases: Phases
    airborne_s: float
    att: AttitudeSeries | str
    err_rms: np.ndarray | str = "n/a"  # rad, per axis
    err_max: np.ndarray | str = "n/a"
    err_angle_rms: float | str = "n/a"
    ise: np.ndarray | str = "n/a"  # rad^2 s
    torque_t: np.ndarray | None = None
    torque: np.ndarray | None = None
    iadu: np.ndarray | str = "n/a"  # normalised
    torque_tv: np.ndarray | str = "n/a"  # normalised / s
    motors_t: np.ndarray | None = None
    motors: np.ndarray | None = None
    motor_tv: float | str = "n/a"
    motor_sat: float | str = "n/a"
    spectra: dict[str, Spectrum | str] = field(default_factory=dict)  # "torque", "error"
    failsafe: list[Interval] | str = "n/a"
    failure_flags: list[str] | str = "n/a"
    warnings: list[Message] = field(default_factory=list)
    rates: dict[str, float] = field(default_factory=dict)  # Hz, the metric topics' logged rates
    slow_logging: list[str] = field(default_factory=list)  # logging_warnings


def compute_metrics(log: FlightLog) -> LogMetrics:
    """Phases and metrics of one log; missing topics give reasons, never exceptions."""
    ph = flight_phases(log)
    air = ph.airborne
    air_s = total(air)
    lm = LogMetrics(log=log, phases=ph, airborne_s=air_s, att=attitude_series(log))
    no_air = "not airborne" if air_s <= 0 else None
    hover = ph.hover
    if ph.hover is None:
        spec_missing = ph.missing["phases"]
    elif total(hover) == 0:
        spec_missing = "no hover"
    else:
        spec_missing = None
    lm.spectra = {}

    if isinstance(lm.att, str) or no_air:
        for k in ("err_rms", "err_max", "err_angle_rms", "ise"):
            setattr(lm, k, lm.att if isinstance(lm.att, str) else no_air)
        lm.spectra["error"] = lm.att if isinstance(lm.att, str) else no_air
    else:
        a = lm.att
        m = in_intervals(a.t, air)
        if not m.any():
            for k in ("err_rms", "err_max", "err_angle_rms", "ise"):
                setattr(lm, k, "no attitude sample airborne")
        else:
            e = a.err[m]
            lm.err_rms = np.sqrt(np.mean(e**2, axis=0))
            lm.err_max = np.abs(e).max(axis=0)
            w = np.abs(quat_mul(a.q_d[m] * np.array([1.0, -1, -1, -1]), a.q[m])[:, 0])
            lm.err_angle_rms = float(np.sqrt(np.mean((2 * np.arccos(np.clip(w, 0, 1)))**2)))
            dt = np.diff(a.t)
            cap = 10 * float(np.median(dt)) if dt.size else 0.0
            dt = np.minimum(np.append(dt, np.median(dt) if dt.size else 0.0), cap)
            lm.ise = np.sum(e**2 * dt[m, None], axis=0)
        s = spectrum(a.t, np.degrees(a.err), hover) if spec_missing is None else None
        lm.spectra["error"] = spec_missing or s or SHORT_HOVER

    tq = log.topic("vehicle_torque_setpoint")
    if tq is None:
        lm.iadu = lm.torque_tv = "no topic vehicle_torque_setpoint"
        lm.spectra["torque"] = lm.iadu
    else:
        lm.torque_t, lm.torque = tq["t"], _columns(tq, "xyz", 3)
        if no_air:
            lm.iadu = lm.torque_tv = lm.spectra["torque"] = no_air
        else:
            lm.iadu = total_variation(lm.torque_t, lm.torque, air)
            lm.torque_tv = lm.iadu / air_s
            s = spectrum(lm.torque_t, lm.torque, hover) if spec_missing is None else None
            lm.spectra["torque"] = spec_missing or s or SHORT_HOVER

    am = log.topic("actuator_motors")
    if am is None:
        lm.motor_tv = lm.motor_sat = "no topic actuator_motors"
    else:
        n_all = sum(1 for k in am if k.startswith("control["))
        u = _columns(am, "control", n_all)
        used = ~np.isnan(u).all(axis=0)
        lm.motors_t, lm.motors = am["t"], u[:, used]
        if not used.any():
            lm.motor_tv = lm.motor_sat = "actuator_motors: no rotor in use"
        elif no_air:
            lm.motor_tv = lm.motor_sat = no_air
        else:
            lm.motor_tv = float(total_variation(lm.motors_t, lm.motors, air).sum()
                                / (used.sum() * air_s))
            rev = np.asarray(am.get("reversible_flags", np.zeros(len(am["t"]))), dtype=np.int64)
            bits = np.flatnonzero(used)
            lo = np.where((rev[:, None] >> bits[None, :]) & 1, -1.0, 0.0)
            m = in_intervals(lm.motors_t, air)
            x = lm.motors[m]
            sat = (x <= lo[m] + SAT_MARGIN) | (x >= 1.0 - SAT_MARGIN)
            lm.motor_sat = float(sat.any(axis=1).mean()) if m.any() else "no sample airborne"

    vs = log.topic("vehicle_status")
    flags: set[str] = set()
    if vs is not None:
        if "failsafe" in vs:
            lm.failsafe = state_intervals(vs["t"], vs["failsafe"] != 0, log.duration)
        if "failure_detector_status" in vs:
            bits = int(np.bitwise_or.reduce(vs["failure_detector_status"].astype(np.int64)))
            flags |= {name for i, name in enumerate(FD_BITS) if bits >> i & 1}
    else:
        lm.failsafe = "no topic vehicle_status"
    fd = log.topic("failure_detector_status")
    if fd is not None:
        flags |= {k[3:] for k, v in fd.items() if k.startswith("fd_") and np.any(v)}
    if vs is None and fd is None:
        lm.failure_flags = "no topics vehicle_status, failure_detector_status"
    else:
        lm.failure_flags = sorted(flags)
    lm.warnings = [m for m in log.messages if m.severity <= WARNING]
    lm.rates, lm.slow_logging = logging_warnings(log, air)
    return lm
