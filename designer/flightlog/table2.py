"""Table II from flight logs: the paper's ISE and IADU per axis over each experiment's window.

A log flown by ``designer fly`` (docs/sih_vehicle.md) holds one attitude experiment in its
OFFBOARD interval (``vehicle_status.nav_state`` 14): 2 s at the experiment's initial attitude
(``designer.fly.LEAD``), the experiment's profile, 2 s level.  Its window is found from the
logged set-point, not from the driver's clock:

* **which experiment, where**: the logged ``vehicle_attitude_setpoint.q_d`` roll and pitch are
  compared with each built-in scenario's raw reference (:mod:`designer.sim.scenarios`: the
  initial attitude before t = 0, then its steps and sinusoids), shifted by tau over the
  offboard interval (5 ms grid, then at the set-point samples near the best, the latest of
  equal fits: a raw step then starts the window at the first set-point sample after it), from
  ``LEAD_SKIP`` after the lead starts to the profile's end; the experiment and tau with the
  least RMS difference win (``--experiment`` fixes the experiment).  A fit worse than
  :data:`FIT_MAX` is reported as no experiment.  Yaw is left out of the fit: the driver flies
  it relative to the heading.
* **window**: [tau, tau + speed duration), the simulator's metric window (``Scenario.window``)
  as flown, ended early at a set-point that is not the profile's (:func:`profile_end`).
* **error**: e = wrap(eta - eta_d) per axis, eta the ZYX Euler angles of the attitude, eta_d
  those of the logged set-point, both on the loop's uniform grid tau + k h (h = 1 / loop rate:
  the design's ``loop.rate_hz``, else the log's gyro rate capped by IMU_GYRO_RATEMAX).  The
  attitude is SIH's ground truth (``vehicle_attitude_groundtruth``, interpolated) when logged,
  as the simulator's errors are of the true attitude, else the estimate (``vehicle_attitude``,
  held; with the ground truth the estimate's ISE is given beside it: what the controller saw);
  the set-point is held.
* **ISE** and **IADU**: :func:`designer.sim.metrics.ise` of that error with step h, and
  :func:`designer.sim.metrics.iadu` of the logged ``vehicle_torque_setpoint.xyz`` samples in
  the window (times the design's torque authority: N m, as the simulator's), i.e. the same
  code as the simulated Table II.
* **controller**: ``stock`` when ``rate_ctrl_status`` (published by PX4's mc_rate_control) is
  logged within the window, else the generated ``<law>_att_control`` module that logged
  messages (its ``status``), as the law's name (ctsm_att_control: ``ctsmbaadc``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from designer.attitude import euler_from_quaternion, wrap_angle
from designer.cache import write_text_atomic
from designer.flightlog.metrics import ARMED, _columns, loop_rate, state_intervals
from designer.flightlog.reading import FlightLog
from designer.signals import hold
from designer.sim import metrics as sim_metrics
from designer.sim.scenarios import BUILTIN, Scenario

OFFBOARD = 14  # vehicle_status.nav_state
EXPERIMENTS = ("stabilisation", "tracking", "load")
LEAD = 2.0  # s the driver holds the initial attitude before t = 0 (designer.fly.LEAD)
LEAD_SKIP = 0.1  # s at the lead's start left out of the fit: when it starts jitters by a set-point
FIT_STEP = 0.005  # s, the grid of the shift tau
SPEED_MAX = 0.05  # the profile's speed searched within 1 +- this
END_CHECK = 2.0  # s before the profile's end where a set-point off the profile ends the window
FIT_TIE = 1e-6  # rad: fits closer than this are equal (float32 set-points), the first kept
FIT_MAX = math.radians(1.0)  # rad, largest RMS set-point difference accepted as a match
AXES = ("roll", "pitch", "yaw")
MODULES = {"ctsm_att_control": "ctsmbaadc"}  # else <law>_att_control -> <law>
_MODULE_MSG = re.compile(r"^\[(\w+)_att_control\]")
GROUPS_NOTE = ("mean (min-max) over the repeats; rank among the controllers of the experiment "
               "by the mean (1 = smallest)")


@dataclass
class FlownRow:
    """One experiment of one log; ``reason`` says why there are no numbers."""

    log: str
    controller: str
    experiment: str = ""
    window: tuple[float, float] | None = None  # s from the log start
    fit_rms: float = math.nan  # rad, set-point vs the scenario's reference
    speed: float = 1.0  # log (simulated) seconds per experiment second: fit_window
    sp_gap: float = math.nan  # s, the longest interval between set-points in the window
    attitude: str = ""  # "ground truth" | "estimate"
    ise: np.ndarray | None = None  # rad^2 s, (3,)
    ise_estimate: np.ndarray | None = None  # the same of the estimate, when ise is the truth's
    iadu: np.ndarray | None = None  # N m (normalised without the authority), (3,)
    unit: str = "N m"
    reason: str = ""


@dataclass
class Group:
    """The repeats of one controller in one experiment."""

    experiment: str
    controller: str
    rows: list[FlownRow] = field(default_factory=list)

    def values(self, metric: str) -> np.ndarray:
        return np.array([getattr(r, metric) for r in self.rows])  # (n, 3)


def scenario_target(sc: Scenario, t: np.ndarray) -> np.ndarray:
    """The raw reference (K, 3) of a scenario at times t (s from its t = 0): its initial
    attitude before 0, then its steps (absolute, held) plus its sinusoids, as the driver flies
    it (``designer.fly.Experiment.target``)."""
    t = np.asarray(t, dtype=float)
    out = np.zeros(t.shape + (3,))
    for s in sorted(sc.steps, key=lambda s: s.time):
        out[t >= s.time - 1e-12, s.axis] = s.value
    for s in sc.sinusoids:
        out[:, s.axis] += s.offset + s.amplitude * np.sin(2 * np.pi * s.frequency * t + s.phase)
    out[t < 0] = np.asarray(sc.initial_attitude)
    return out


def offboard_intervals(log: FlightLog) -> list[tuple[float, float]]:
    """Armed OFFBOARD intervals of a log."""
    vs = log.topic("vehicle_status")
    if vs is None or "nav_state" not in vs:
        return []
    flag = vs["nav_state"] == OFFBOARD
    if "arming_state" in vs:
        flag &= vs["arming_state"] == ARMED
    return state_intervals(vs["t"], flag, log.duration)


def fit_window(t_sp: np.ndarray, eta_sp: np.ndarray, interval: tuple[float, float],
               sc: Scenario, refine: bool = True) -> tuple[float, float, float]:
    """(tau, speed, RMS roll/pitch difference in rad) of the scenario's reference fitted to
    the logged set-points within an offboard interval: at t = tau + speed (t_exp), so speed is
    log seconds per experiment second (the driver times the profile by the wall clock, PX4's
    lockstep SIH logs simulated time, which lags it when the machine is loaded); (nan, 1,
    inf) when the interval is too short.  Without ``refine`` only tau at speed 1."""
    lo, hi = interval
    m = (t_sp >= lo) & (t_sp < hi)
    ts, rp = t_sp[m], eta_sp[m, :2]
    best = (math.nan, 1.0, math.inf)

    def search(taus: np.ndarray, speeds: np.ndarray, latest: bool = False) -> None:
        nonlocal best
        for speed in speeds:  # ordered by |speed - 1|: of equal fits the one nearest 1 wins
            for tau in taus:
                sel = (ts >= tau - speed * (LEAD - LEAD_SKIP)) & (ts < tau + speed * sc.duration)
                if sel.sum() < 10:
                    continue
                d = wrap_angle(rp[sel] - scenario_target(sc, (ts[sel] - tau) / speed)[:, :2])
                rms = float(np.sqrt(np.mean(d**2)))
                if rms < best[2] - FIT_TIE or (latest and abs(rms - best[2]) <= FIT_TIE
                                                and speed == best[1]):
                    best = (float(tau), float(speed), rms)

    def around(x: float, half: float, step: float) -> np.ndarray:
        k = int(round(half / step))
        return x + step * np.arange(-k, k + 1)

    def nearest_one(x: np.ndarray) -> np.ndarray:
        return x[np.argsort(np.abs(x - 1.0), kind="stable")]

    search(np.arange(lo, hi - sc.duration + 1e-9, FIT_STEP), np.array([1.0]))
    if not refine or not math.isfinite(best[0]):
        return best
    search(around(best[0], 0.5, 0.02), nearest_one(around(1.0, SPEED_MAX, 0.005)))
    search(around(best[0], 0.03, 0.002), nearest_one(around(best[1], 0.005, 0.0005)))
    # then at the set-point samples near tau, the latest of equal fits: a step fits every
    # tau after the last old sample up to the first new one, where the step took effect
    near = ts[np.abs(ts - best[0]) <= 10 * FIT_STEP]
    search(np.sort(np.concatenate([near, near - 1e-4, [best[0]]])), np.array([best[1]]), True)
    return best


def profile_end(t_sp: np.ndarray, eta_sp: np.ndarray, tau: float, speed: float,
                sc: Scenario) -> float:
    """The window's end, tau + speed * duration, or before it the first logged set-point of
    the last END_CHECK s that is not the profile's on any axis (yaw too, with the heading
    offset the driver added: the circular mean of the difference) by more than FIT_MAX: the
    driver's level set-point after the profile (the tracking's yaw steps from 15 deg to 0
    there, which roll and pitch, both 0 at its end, cannot tell the fit)."""
    end = tau + speed * sc.duration
    sel = (t_sp >= tau) & (t_sp < end)
    if sel.sum() < 2:
        return end
    ts, eta = t_sp[sel], eta_sp[sel]
    ref = scenario_target(sc, (ts - tau) / speed)
    off = float(np.angle(np.mean(np.exp(1j * (eta[:, 2] - ref[:, 2])))))
    dev = np.abs(wrap_angle(eta - ref - np.array([0.0, 0.0, off]))).max(axis=1)
    bad = (dev > FIT_MAX) & (ts > end - END_CHECK)
    return float(ts[bad][0]) if bad.any() else end


def controller_of(log: FlightLog, window: tuple[float, float]) -> str:
    """``stock`` (mc_rate_control's rate_ctrl_status logged in the window), the generated
    module's law, or ``unknown``."""
    rc = log.topic("rate_ctrl_status")
    if rc is not None and np.any((rc["t"] >= window[0]) & (rc["t"] < window[1])):
        return "stock"
    for msg in log.messages:
        hit = _MODULE_MSG.match(msg.text)
        if hit and not hit.group(1).startswith(("mc_", "fw_", "vtol_")):
            name = f"{hit.group(1)}_att_control"
            return MODULES.get(name, hit.group(1))
    return "unknown"


def _attitude(log: FlightLog, t: np.ndarray, truth: bool = True
              ) -> tuple[np.ndarray, str] | str:
    """Euler angles (K, 3) of the attitude at times t, and which attitude (the ground truth
    when logged, unless not ``truth``); or the reason."""
    gt = log.topic("vehicle_attitude_groundtruth")
    if truth and gt is not None and "q[0]" in gt and gt["t"].size > 1:
        q = _columns(gt, "q", 4)
        ok = np.isfinite(q).all(1)
        tg, q = gt["t"][ok], q[ok]
        q[1:] *= np.where(np.sum(q[1:] * q[:-1], axis=1) < 0, -1.0, 1.0)[:, None].cumprod(0)
        qi = np.stack([np.interp(t, tg, q[:, i]) for i in range(4)], axis=-1)
        qi /= np.linalg.norm(qi, axis=1, keepdims=True)
        return euler_from_quaternion(qi), "ground truth"
    att = log.topic("vehicle_attitude")
    if att is None or "q[0]" not in att:
        return "no topic vehicle_attitude"
    q = np.stack([hold(att["t"], c, t) for c in _columns(att, "q", 4).T], axis=-1)
    return euler_from_quaternion(q), "estimate"


def flown_rows(log: FlightLog, authority: np.ndarray | None = None,
               rate_hz: float | None = None, experiment: str | None = None) -> list[FlownRow]:
    """One :class:`FlownRow` per offboard interval of a log (one with a reason if none)."""
    intervals = offboard_intervals(log)
    if not intervals:
        return [FlownRow(log.name, "unknown", reason="no OFFBOARD interval (not an attitude "
                         "experiment of designer fly)")]
    sp = log.topic("vehicle_attitude_setpoint")
    if sp is None or "q_d[0]" not in sp:
        return [FlownRow(log.name, "unknown", reason="no topic vehicle_attitude_setpoint")]
    q_sp = _columns(sp, "q_d", 4)
    ok = np.isfinite(q_sp).all(1) & (np.linalg.norm(q_sp, axis=1) > 0.5)
    t_sp, eta_sp = sp["t"][ok], euler_from_quaternion(q_sp[ok])
    if rate_hz is None:
        loop = loop_rate(log, {})
        if loop is None:
            return [FlownRow(log.name, "unknown", reason="no loop rate (no vehicle_imu_status, "
                             "IMU_GYRO_RATEMAX or design)")]
        rate_hz = loop[0]
    h = 1.0 / rate_hz
    names = (experiment,) if experiment else EXPERIMENTS
    rows = []
    for iv in intervals:
        coarse = {n: fit_window(t_sp, eta_sp, iv, BUILTIN[n](), refine=False) for n in names}
        name = min(coarse, key=lambda n: coarse[n][2])
        tau, speed, rms = fit_window(t_sp, eta_sp, iv, BUILTIN[name]())
        row = FlownRow(log.name, "unknown", name, fit_rms=rms, speed=speed)
        if not rms <= FIT_MAX:
            row.reason = (f"offboard {iv[0]:.1f}-{iv[1]:.1f} s: the set-points match no "
                          f"experiment ({name} best, RMS {math.degrees(rms):.2g} deg)")
            rows.append(row)
            continue
        sc = BUILTIN[name]()
        w0, w1 = sc.window()
        row.window = (tau + speed * w0, min(tau + speed * w1,
                                            profile_end(t_sp, eta_sp, tau, speed, sc)))
        row.controller = controller_of(log, row.window)
        inside = t_sp[(t_sp >= row.window[0]) & (t_sp < row.window[1])]
        row.sp_gap = float(np.diff(inside).max()) if inside.size > 1 else math.inf
        t = row.window[0] + np.arange(int(round((row.window[1] - row.window[0]) * rate_hz))) * h
        t = t[t < row.window[1]]
        att = _attitude(log, t)
        if isinstance(att, str):
            row.reason = att
            rows.append(row)
            continue
        eta, row.attitude = att
        eta_d = np.stack([hold(t_sp, eta_sp[:, i], t) for i in range(3)], axis=-1)
        row.ise = sim_metrics.ise(wrap_angle(eta - eta_d), h)
        est = _attitude(log, t, truth=False) if row.attitude == "ground truth" else None
        if isinstance(est, tuple):
            row.ise_estimate = sim_metrics.ise(wrap_angle(est[0] - eta_d), h)
        tq = log.topic("vehicle_torque_setpoint")
        if tq is None:
            row.reason = "no topic vehicle_torque_setpoint"
        else:
            m = (tq["t"] >= row.window[0]) & (tq["t"] < row.window[1])
            u = _columns(tq, "xyz", 3)[m]
            row.iadu = sim_metrics.iadu(u * (1.0 if authority is None else authority))
            row.unit = "N m" if authority is not None else "normalised"
        rows.append(row)
    return rows


def groups(rows: list[FlownRow]) -> list[Group]:
    """The rows with numbers, grouped by experiment then controller (first-seen order)."""
    out: dict[tuple[str, str], Group] = {}
    for r in rows:
        if r.ise is None or r.iadu is None:
            continue
        out.setdefault((r.experiment, r.controller), Group(r.experiment, r.controller)).rows \
            .append(r)
    order = {e: i for i, e in enumerate(EXPERIMENTS)}
    return sorted(out.values(), key=lambda g: order.get(g.experiment, 99))


def group_ranks(gs: list[Group]) -> dict[tuple[str, str, str, int], int]:
    """(experiment, controller, metric, axis) -> rank of the mean among that experiment's
    controllers (:func:`designer.sim.metrics.ranks`)."""
    out = {}
    for exp in {g.experiment for g in gs}:
        mine = [g for g in gs if g.experiment == exp]
        for metric in ("ise", "iadu"):
            for ax in range(3):
                r = sim_metrics.ranks({g.controller: float(g.values(metric)[:, ax].mean())
                                       for g in mine})
                out.update({(exp, c, metric, ax): k for c, k in r.items()})
    return out


def _g(x: float) -> str:
    return f"{x:.4g}"


def _cell(v: np.ndarray) -> str:
    """mean (min-max) of a column of repeats; the value alone for one."""
    if v.size == 1:
        return _g(float(v[0]))
    return f"{_g(float(v.mean()))} ({_g(float(v.min()))}-{_g(float(v.max()))})"


def table_rows(gs: list[Group]) -> list[dict]:
    """One dict per (experiment, controller): n, and per metric and axis the mean, min, max
    and rank (the CSV; :func:`markdown` prints it)."""
    rk = group_ranks(gs)
    out = []
    for g in gs:
        row: dict = {"experiment": g.experiment, "controller": g.controller, "n": len(g.rows)}
        est = [r.ise_estimate for r in g.rows]
        if all(e is not None for e in est):
            for ax, name in enumerate(AXES):
                col = [float(e[ax]) for e in est]
                row[f"ise_estimate_{name}"] = float(np.mean(col))
                row[f"ise_estimate_{name}_min"] = min(col)
                row[f"ise_estimate_{name}_max"] = max(col)
        for metric in ("ise", "iadu"):
            v = g.values(metric)
            for ax, name in enumerate(AXES):
                key = f"{metric}_{name}"
                row[key] = float(v[:, ax].mean())
                row[f"{key}_min"], row[f"{key}_max"] = float(v[:, ax].min()), float(v[:, ax].max())
                row[f"{key}_rank"] = rk[(g.experiment, g.controller, metric, ax)]
        out.append(row)
    return out


def markdown(rows: list[FlownRow]) -> str:
    """The flown Table II (markdown): one table per experiment, then every log's row."""
    gs = groups(rows)
    rk = group_ranks(gs)
    unit = next((r.unit for r in rows if r.iadu is not None), "N m")
    lines = []
    for exp in dict.fromkeys(g.experiment for g in gs):
        lines += [f"### {exp}", "",
                  "| controller | n | " + " | ".join(f"ISE {a} (rad² s)" for a in AXES) + " | "
                  + " | ".join(f"IADU {a} ({unit})" for a in AXES) + " |",
                  "|---|---|" + "---|" * 6]
        for g in (g for g in gs if g.experiment == exp):
            cells = [f"{_cell(g.values(m)[:, ax])} ({rk[(exp, g.controller, m, ax)]})"
                     for m in ("ise", "iadu") for ax in range(3)]
            lines.append(f"| {g.controller} | {len(g.rows)} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += [f"Cells: {GROUPS_NOTE}.", "", "| log | controller | experiment | window [s] | "
              "set-point fit [deg] | speed | set-point gap [s] | attitude | ISE r / p / y | "
              "IADU r / p / y | ISE of the estimate |", "|" + "---|" * 11]
    for r in rows:
        if r.ise is None or r.iadu is None:
            lines.append(f"| {r.log} | {r.controller} | {r.experiment or '-'} | | | | | | "
                         f"n/a ({r.reason}) | | |")
            continue
        w = r.window or (math.nan, math.nan)
        est = "-" if r.ise_estimate is None else " / ".join(_g(x) for x in r.ise_estimate)
        lines.append(f"| {r.log} | {r.controller} | {r.experiment} | {w[0]:.2f}-{w[1]:.2f} | "
                     f"{math.degrees(r.fit_rms):.3f} | {r.speed:.4f} | {r.sp_gap:.3f} | "
                     f"{r.attitude} | "
                     + " / ".join(_g(x) for x in r.ise) + " | "
                     + " / ".join(_g(x) for x in r.iadu) + f" | {est} |")
    return "\n".join(lines) + "\n"


def text(rows: list[FlownRow]) -> str:
    """What ``designer log --table2`` prints: the markdown tables (plain text reads them)."""
    return markdown(rows) + ("\nISE = sum e^2 h of e = wrap(eta - eta_d) on the loop's grid, "
                             "IADU = sum |u_k - u_(k-1)| of the torque set-point, over the "
                             "experiment's window (designer/flightlog/table2.py)\n")


def command(logs: list[FlightLog], authority: np.ndarray | None, rate_hz: float | None,
            experiment: str | None, out: Path | None, err: Callable[[str], None]) -> int:
    """``designer log --table2``: print the flown Table II; with ``out`` also write
    ``out/table2.md`` and ``out/table2.csv`` (one row per experiment and controller).
    Exit status 0, or 2 when ``out`` cannot be written."""
    rows = [r for log in logs for r in flown_rows(log, authority, rate_hz, experiment)]
    for r in rows:
        if r.reason:
            err(f"{r.log}: {r.reason}")
    if authority is None:
        err("no --design: IADU in PX4's normalised torque units (give --design for N m)")
    page = text(rows)
    print(page, end="")
    if out is not None:
        try:
            out.mkdir(parents=True, exist_ok=True)
            write_text_atomic(out / "table2.md", "# Table II, flown\n\n" + markdown(rows))
            sim_metrics.write_csv(out / "table2.csv", table_rows(groups(rows)))
        except OSError as exc:
            err(f"--out {out}: cannot write ({exc.strerror or exc})")
            return 2
        err(f"wrote {out / 'table2.md'}, {out / 'table2.csv'}")
    return 0
