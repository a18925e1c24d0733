"""A stock PX4 log's own inputs through the generated ``px4_cascade`` core, beside what PX4's
controllers computed from them: open loop, sample by sample.

PX4's mc_att_control turns each ``vehicle_attitude`` and the latest
``vehicle_attitude_setpoint`` (its ``q_d``, and ``yaw_sp_move_rate`` fed forward) into a
``vehicle_rates_setpoint``; mc_rate_control turns each ``vehicle_angular_velocity`` and the
rates set-point in effect into ``vehicle_torque_setpoint`` (normalised), keeping its integrator
(``rate_ctrl_status``).  :func:`match` feeds the same samples to the compiled f32 core of the
law (what the generated module flies), with the log's own ``MC_*`` gains (each row's
``Param.stock`` names), and measures per axis how far its rate set-point, torque and
integrator are from the logged ones over the airborne time (``vehicle_land_detected``: not
landed, not maybe landed, where PX4 holds its integrator).

Timing, as PX4 schedules the two modules in one tick (read from the logs: the rates
set-point carries its attitude's timestamp): the rate loop of a tick normally runs before the
attitude loop of that tick, so the rate set-point in effect is the previous tick's attitude's.
The core computes both loops in one step, so it is stepped at each body-rate sample with that
attitude; where its torque is off the logged one (:data:`OTHER_ORDER_TRY`), the tick is stepped
again with the same tick's attitude (PX4 ran the attitude loop first: the log does not record
the order), the better kept and counted.  A stretch starts from PX4's logged state after a tick
(its integrator from ``rate_ctrl_status``, the body rates, their logged derivative as the D
low-pass's state, the yaw torque as the yaw low-pass's) and ends at a sample the logger
dropped (PX4 stepped on it; the core cannot).  The core's torque scale and limit are set to 1:
its torque is PX4's normalised one and it saturates where PX4's allocator would at the latest
(PX4 flags saturation from the allocator's status, logged too slowly to replay).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from designer.design import Design, default_design
from designer.flightlog.metrics import _columns
from designer.flightlog.reading import FlightLog
from designer.laws import get
from designer.laws.frontend import core_param_vector
from designer.laws.px4_cascade import stock_values
from designer.sim.cstep import core

LAW = "px4_cascade"
NEEDED = ("vehicle_attitude", "vehicle_attitude_setpoint", "vehicle_angular_velocity",
          "vehicle_rates_setpoint", "vehicle_torque_setpoint", "rate_ctrl_status",
          "vehicle_land_detected")
MIN_STRETCH_S = 0.1  # s: shorter stretches between dropped samples are skipped
DT_CLAMP = (0.000125, 0.02)  # s: MulticopterRateControl's dt guard
# a tick whose torque is off by more than this (normalised) is stepped again with the same
# tick's attitude: where PX4 ran the attitude loop first (the log does not say), that one
# gives PX4's torque; the better of the two is kept and counted
OTHER_ORDER_TRY = 1e-5


@dataclass(frozen=True)
class Px4Match:
    """Per axis (roll, pitch, yaw): the core's error against the log, and the log's own RMS."""

    name: str
    seconds: float  # airborne time compared
    samples: int  # torque samples compared
    gaps: int  # airborne ticks after a sample the logger dropped (a stretch ends at each)
    other_order: int  # ticks where the attitude loop ran first (see OTHER_ORDER_TRY)
    gains: dict[str, tuple[float, ...]]  # the law's rows, from the log's parameters
    rate_sp_rms: np.ndarray  # rad/s
    rate_sp_max: np.ndarray
    rate_sp_scale: np.ndarray  # RMS of PX4's rate set-point
    torque_rms: np.ndarray  # normalised torque
    torque_max: np.ndarray
    torque_scale: np.ndarray
    integ_rms: np.ndarray  # rate integrator (normalised torque)
    integ_scale: np.ndarray
    t: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))  # s, compared ticks
    torque_core: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    torque_px4: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))


def _airborne(log: FlightLog, t: np.ndarray) -> np.ndarray:
    """Whether PX4's rate loop integrates at each time: neither landed nor maybe landed."""
    land = log.topic("vehicle_land_detected")
    assert land is not None
    k = np.searchsorted(land["t"], t, side="right") - 1
    held = np.asarray(land["landed"], dtype=bool) | np.asarray(land["maybe_landed"], dtype=bool)
    return (k >= 0) & ~held[np.clip(k, 0, None)]


def _stretches(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index runs of True."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0], strict=True))


def _same_tick(t: np.ndarray, t_status: np.ndarray) -> np.ndarray:
    """For each sample time t, the index of the status sample published in its tick (the
    nearest one, within half the median period), or -1."""
    out = np.full(t.size, -1)
    if t.size < 2 or t_status.size == 0:
        return out
    right = np.minimum(np.searchsorted(t_status, t), t_status.size - 1)
    left = np.maximum(right - 1, 0)
    n = np.where(np.abs(t_status[left] - t) <= np.abs(t_status[right] - t), left, right)
    near = np.abs(t_status[n] - t) <= 0.5 * _period(t)
    out[near] = n[near]
    return out


def _off(out: dict[str, np.ndarray], logged: np.ndarray) -> float:
    """The largest difference of the core's torque from the logged one (normalised)."""
    return float(np.max(np.abs(out["torque_cmd"] - logged)))


def _period(t: np.ndarray) -> float:
    """The median interval of a topic's times (its own units; inf for one sample)."""
    return float(np.median(np.diff(t))) if t.size > 1 else math.inf


def _design() -> Design:
    """A design whose dt range is PX4's rate loop's guard (the law is not model-based: nothing
    else of the design enters, the torque scale and limit are set to 1)."""
    d = default_design()
    return dataclasses.replace(d, loop=dataclasses.replace(d.loop, dt_min=DT_CLAMP[0],
                                                           dt_max=DT_CLAMP[1]))


def match(log: FlightLog) -> Px4Match | str:
    """The comparison of :mod:`this module <designer.flightlog.px4_match>`, or why it cannot
    be made on this log (a sentence)."""
    absent = [n for n in NEEDED if log.topic(n) is None]
    if absent:
        what = ("PX4's stock controllers did not fly it (no rate_ctrl_status)"
                if "rate_ctrl_status" in absent else "not logged")
        return f"{', '.join(absent)}: {what}"
    gains = stock_values(log.params, "the log's parameters")
    if isinstance(gains, str):
        return gains
    att, sp = log.topics["vehicle_attitude"], log.topics["vehicle_attitude_setpoint"]
    av, rsp = log.topics["vehicle_angular_velocity"], log.topics["vehicle_rates_setpoint"]
    tsp, rcs = log.topics["vehicle_torque_setpoint"], log.topics["rate_ctrl_status"]
    if "xyz_derivative[0]" not in av or "timestamp_sample" not in tsp:
        return "vehicle_angular_velocity without xyz_derivative, or vehicle_torque_setpoint " \
               "without timestamp_sample (a PX4 older than these fields)"
    law = get(LAW)
    design = _design()
    compiled = core("px4", design, "f32")
    vector = core_param_vector(law, design, gains)
    for row in ("torque_scale", "torque_max", "torque_authority"):  # normalised, limit 1
        at = compiled.layouts.params.offset(row)
        vector[at:at + 3] = [1.0, 1.0, 1.0]
    ctl = compiled.controller_context()
    code = ctl.init(vector)
    if code != 0:
        return f"the generated core refuses the log's gains: {ctl.status_name(code)}"

    q, q_d = _columns(att, "q", 4), _columns(sp, "q_d", 4)
    yaw_ff = np.asarray(sp["yaw_sp_move_rate"], dtype=float)
    omega, omega_dot = _columns(av, "xyz", 3), _columns(av, "xyz_derivative", 3)
    av_ts = np.asarray(av["timestamp_sample"], dtype=np.int64)
    torque = _columns(tsp, "xyz", 3)
    tq_ts = np.asarray(tsp["timestamp_sample"], dtype=np.int64)
    # per body-rate sample (a tick of PX4's rate loop): its logged torque, or -1
    k = np.clip(np.searchsorted(tq_ts, av_ts), 0, tq_ts.size - 1)
    torque_of = np.where(tq_ts[k] == av_ts, k, -1)
    # the attitude the rate set-point in effect came from (published strictly before the
    # tick's body rates) and the set-point in effect for that attitude
    k_att = np.searchsorted(att["t"], av["t"], side="left") - 1
    k_sp = np.searchsorted(sp["t"], att["t"], side="right") - 1
    sp_of = np.where(k_att >= 0, k_sp[np.clip(k_att, 0, None)], -1)
    # a sample the logger dropped: of the body rates (PX4 stepped on it, the core cannot), or
    # of the attitude or set-point in effect (older than 1.5 of its topic's periods: a newer
    # one was published); the stretch ends there and the next starts from PX4's state again
    dropped = np.concatenate([[True], np.diff(av_ts) > 1.5 * _period(av_ts)])
    ok = (k_att >= 0) & (sp_of >= 0)
    t_att, t_sp = att["t"][np.maximum(k_att, 0)], sp["t"][np.maximum(sp_of, 0)]
    dropped |= ok & (av["t"] - t_att > 1.5 * _period(att["t"]))
    dropped |= ok & (t_att - t_sp > 1.5 * _period(sp["t"]))
    air = _airborne(log, av["t"]) & ok
    gaps = int(np.sum(dropped & air))
    air &= ~dropped

    steps: list[int] = []  # body-rate samples stepped
    attitudes: list[int] = []  # the attitude sample each step's rate set-point came from
    ours: list[np.ndarray] = []  # rate_sp, torque, integrator after the step
    seconds, other_order = 0.0, 0
    st = law.state
    integ_log = np.stack([rcs["rollspeed_integ"], rcs["pitchspeed_integ"],
                          rcs["yawspeed_integ"]], -1).astype(float)
    status_of = _same_tick(av["t"], rcs["t"])  # rate_ctrl_status of each tick, or -1

    def step(i_att: int, j: int, dt: float) -> dict[str, np.ndarray]:
        """The core's step at body-rate sample j with attitude sample i_att in effect."""
        i_sp = int(k_sp[i_att])
        ff = float(yaw_ff[i_sp])
        finite = math.isfinite(ff)  # AttitudeControl feeds a finite yaw speed only
        return ctl.step(q[i_att], omega[j], q_d[i_sp], dt, ff_mask=4 if finite else 0,
                        rate_ff=(0.0, 0.0, ff if finite else 0.0))

    for a, b in _stretches(air):
        # start after the first tick whose integrator and torque are logged: the state after
        # it is PX4's
        seeded = np.nonzero((status_of[a:b] >= 0) & (torque_of[a:b] >= 0))[0]
        if seeded.size == 0:
            continue
        s0 = a + int(seeded[0])
        a = s0 + 1
        if a >= b or av["t"][b - 1] - av["t"][a] < MIN_STRETCH_S:
            continue
        seconds += float(av["t"][b - 1] - av["t"][a])
        x = np.zeros(st.size)
        x[st.offset("integ"):st.offset("integ") + 3] = integ_log[status_of[s0]]
        x[st.offset("omega_prev"):st.offset("omega_prev") + 3] = omega[s0]
        x[st.offset("acc_f"):st.offset("acc_f") + 3] = omega_dot[s0]
        x[st.offset("yaw_f")] = torque[torque_of[s0], 2]
        ctl.x = x
        ctl.initialized = True
        for j in range(a, b):
            dt = min(max((av_ts[j] - av_ts[j - 1]) * 1e-6, DT_CLAMP[0]), DT_CLAMP[1])
            x_before, used = ctl.x, int(k_att[j])
            out = step(used, j, dt)
            same = used + 1  # this tick's attitude, where its loop ran first
            if (ctl.last_status == 0 and torque_of[j] >= 0 and same < att["t"].size
                    and att["t"][same] <= av["t"][j]
                    and _off(out, torque[torque_of[j]]) > OTHER_ORDER_TRY):
                x_after, first = ctl.x, out
                ctl.x, ctl.initialized = x_before, True
                out = step(same, j, dt)
                if _off(out, torque[torque_of[j]]) < _off(first, torque[torque_of[j]]):
                    other_order, used = other_order + 1, same
                else:
                    ctl.x, out = x_after, first
            if ctl.last_status != 0:
                return (f"the generated core returned {ctl.status_name(ctl.last_status)} at "
                        f"t = {av['t'][j]:.3f} s")
            steps.append(j)
            attitudes.append(used)
            ours.append(np.concatenate([out["rate_sp"], out["torque_cmd"],
                                        ctl.x[st.offset("integ"):st.offset("integ") + 3]]))
    if not steps:
        if not np.any(air & (status_of >= 0)):
            return ("no rate_ctrl_status while airborne: PX4's stock rate controller did not fly "
                    "it (another controller did, e.g. a generated module)")
        return f"no airborne stretch of {MIN_STRETCH_S:g} s with every input logged"
    j_steps, y = np.array(steps), np.array(ours)
    # PX4's rate set-point of each step's attitude (it carries the attitude's timestamp)
    rate_log = np.stack([rsp["roll"], rsp["pitch"], rsp["yaw"]], -1).astype(float)
    t_used = att["t"][np.array(attitudes)]
    k_r = np.clip(np.searchsorted(rsp["t"], t_used), 0, rsp["t"].size - 1)
    has_r = rsp["t"][k_r] == t_used
    e_rate = y[has_r, 0:3] - rate_log[k_r[has_r]]
    tq = torque_of[j_steps]
    logged = tq >= 0
    core_tq, px4_tq = y[logged, 3:6], torque[tq[logged]]
    e_tq = core_tq - px4_tq
    at = status_of[j_steps]
    e_int = y[at >= 0, 6:9] - integ_log[at[at >= 0]]

    def rms(v: np.ndarray) -> np.ndarray:
        return np.sqrt(np.mean(np.square(v), axis=0)) if len(v) else np.full(3, np.nan)

    def peak(v: np.ndarray) -> np.ndarray:
        return np.max(np.abs(v), axis=0) if len(v) else np.full(3, np.nan)

    return Px4Match(
        name=log.name, seconds=seconds, samples=int(np.sum(logged)), gaps=gaps,
        other_order=other_order, gains=gains,
        rate_sp_rms=rms(e_rate), rate_sp_max=peak(e_rate),
        rate_sp_scale=rms(rate_log[k_r[has_r]]), torque_rms=rms(e_tq), torque_max=peak(e_tq),
        torque_scale=rms(px4_tq), integ_rms=rms(e_int),
        integ_scale=rms(integ_log[at[at >= 0]]), t=av["t"][j_steps][logged],
        torque_core=core_tq, torque_px4=px4_tq)


def _g(v: float) -> str:
    return f"{v:.3g}"


def _rows(m: Px4Match) -> list[tuple[str, np.ndarray, np.ndarray | None]]:
    deg = 180.0 / math.pi
    return [("rate set-point error RMS (deg/s)", m.rate_sp_rms * deg, m.rate_sp_scale * deg),
            ("rate set-point error, largest (deg/s)", m.rate_sp_max * deg, None),
            ("torque error RMS (normalised)", m.torque_rms, m.torque_scale),
            ("torque error, largest (normalised)", m.torque_max, None),
            ("rate integrator error RMS", m.integ_rms, m.integ_scale)]


def markdown(matches: Sequence[Px4Match]) -> str:
    """Each log's comparison as a markdown table: per axis the error, and beside it PX4's own
    RMS and the error as a share of it."""
    out = [f"# {LAW} against PX4's stock controllers, open loop",
           "",
           "Each log's attitude, attitude set-points and body rates through the generated f32 "
           f"core of `{LAW}` with the log's own MC_* gains, beside the rate set-point, torque "
           "set-point and rate integrator PX4's mc_att_control and mc_rate_control logged "
           "(designer.flightlog.px4_match).", ""]
    for m in matches:
        notes = [f"split at {m.gaps} ticks after a sample the logger dropped" if m.gaps else "",
                 f"{m.other_order} ticks where the attitude loop ran first" if m.other_order
                 else ""]
        note = "; ".join(n for n in notes if n)
        out.append(f"## {m.name}: {m.seconds:.1f} s airborne, {m.samples} rate-loop samples"
                   + (f" ({note})" if note else ""))
        out += ["", "| | roll | pitch | yaw | PX4's RMS (roll / pitch / yaw) | error / PX4's RMS |",
                "| --- | ---: | ---: | ---: | --- | --- |"]
        for label, err, scale in _rows(m):
            cells = " | ".join(_g(v) for v in err)
            if scale is None:
                out.append(f"| {label} | {cells} | | |")
                continue
            share = " / ".join(f"{100 * e / x:.3g} %" if x > 0 else "-"
                               for e, x in zip(err, scale, strict=True))
            out.append(f"| {label} | {cells} | {' / '.join(_g(v) for v in scale)} | {share} |")
        out.append("")
    return "\n".join(out)


def plot(m: Px4Match, path: Path) -> None:
    """PX4's logged torque and the core's over the compared ticks (left) and their difference
    (right, |core - PX4| on a log scale), one row per axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(3, 2, sharex=True, figsize=(11, 7))
    diff = np.abs(m.torque_core - m.torque_px4)
    for i, name in enumerate(("roll", "pitch", "yaw")):
        axs[i, 0].plot(m.t, m.torque_px4[:, i], ".", ms=1.5, label="PX4 (logged)")
        axs[i, 0].plot(m.t, m.torque_core[:, i], ".", ms=0.8, label=f"{LAW} core")
        axs[i, 0].set_ylabel(f"{name} [norm]")
        axs[i, 1].semilogy(m.t, np.maximum(diff[:, i], 1e-12), ".", ms=1.5, color="C3")
        axs[i, 1].set_ylabel(f"|difference| {name}")
    axs[0, 0].legend(loc="upper right", fontsize=8, markerscale=6)
    for ax in axs[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"{m.name}: torque set-point, PX4's stock controllers and the generated "
                 f"{LAW} core on the same inputs (open loop)")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def command(logs: Sequence[FlightLog], out: Path | None, err: Callable[[str], None]) -> int:
    """``designer log --px4-match``: each log compared (stdout; with ``--out`` DIR/px4_match.md
    and DIR/px4_match_<log>.png); 2 with nothing written when a log cannot be compared (each
    reason on stderr)."""
    results = [(log, match(log)) for log in logs]
    refused = [(log, m) for log, m in results if isinstance(m, str)]
    for log, why in refused:
        err(f"{log.path}: cannot --px4-match: {why}")
    if refused:
        return 2
    text = markdown([m for _, m in results if not isinstance(m, str)])
    print(text, end="")
    if out is not None:
        try:
            out.mkdir(parents=True, exist_ok=True)
            (out / "px4_match.md").write_text(text, encoding="utf-8")
            for _, m in results:
                assert not isinstance(m, str)
                plot(m, out / f"px4_match_{m.name}.png")
        except OSError as exc:
            err(f"--out {out}: cannot write ({exc.strerror or exc})")
            return 2
        err(f"wrote {out / 'px4_match.md'} and a px4_match_<log>.png per log")
    return 0
