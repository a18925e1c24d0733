"""The side-by-side table of ``designer log`` and its ``--out`` files (CSV, markdown, PNG)."""

from __future__ import annotations

import math
import os
import shutil
import tempfile
import textwrap
from pathlib import Path

import numpy as np

from designer.attitude import euler_from_quaternion
from designer.flightlog import metrics as metrics_module
from designer.flightlog.metrics import LogMetrics
from designer.signals import Interval, Oscillation, Spectrum, in_intervals

AXES = ("roll", "pitch", "yaw")
WIDTH = 100
LABEL_W = 18
MIN_CELL = 8  # columns of a log's cell at the narrowest (its words wrap within it)
NOTE = ("a / b / c = roll / pitch / yaw; over the airborne time (armed and not landed); attitude "
        "error = ZYX Euler angles of conj(q_d)*q; definitions in designer/flightlog/metrics.py")


def _g(x: float) -> str:
    """Three significant digits, no exponent for ordinary magnitudes."""
    if not math.isfinite(x):
        return str(x)
    if x != 0 and (abs(x) >= 1e5 or abs(x) < 1e-3):
        return f"{x:.2e}"
    return f"{x:#.3g}" if abs(x) < 100 else f"{x:.0f}"


def _na(reason: str) -> str:
    return f"n/a ({reason})"


def _intervals(iv: list[Interval] | None, reason: str = "") -> str:
    if iv is None:
        return _na(reason)
    if not iv:
        return "none"
    return ", ".join(f"{lo:.1f}-{hi:.1f}" for lo, hi in iv)


def _triplet(v: np.ndarray | str, scale: np.ndarray | float = 1.0) -> str:
    if isinstance(v, str):
        return _na(v)
    return " / ".join(_g(float(x)) for x in np.asarray(v) * scale)


def _osc(s: Spectrum | str, axis: int, unit: str, scale: float | None) -> str:
    if isinstance(s, str):
        return _na(s)
    p: Oscillation | None = s.peaks[axis]
    if p is None:
        return "none"
    text = f"{p.freq:.2f} Hz, {_g(p.amp)}{unit}"
    return text + (f" ({_g(p.amp * scale)} N m)" if scale is not None else "")


def unique_names(metrics: list[LogMetrics]) -> list[str]:
    """Column (and folder) names: the log names, suffixed -2, -3 ... when repeated."""
    seen: dict[str, int] = {}
    out = []
    for m in metrics:
        n = seen.get(m.log.name, 0) + 1
        seen[m.log.name] = n
        out.append(m.log.name if n == 1 else f"{m.log.name}-{n}")
    return out


def table_rows(m: LogMetrics, authority: np.ndarray | None = None) -> list[tuple[str, str]]:
    """(label, value) rows of one log, in table order."""
    ph = m.phases
    reason = ph.missing.get("phases", "")
    air = _intervals(ph.airborne)
    rows = [
        ("hardware", m.log.info.get("ver_hw", "n/a (not in the log)")),
        ("log length [s]", f"{m.log.duration:.1f}"),
        ("armed [s]", _intervals(ph.armed, ph.missing.get("armed", ""))),
        ("airborne [s]", f"{air} ({m.airborne_s:.1f})" if ph.airborne else "none"),
        ("takeoff [s]", _intervals(ph.takeoff, reason)),
        ("hover [s]", _intervals(ph.hover, reason)),
        ("landing [s]", _intervals(ph.landing, reason)),
        ("modes (armed)", _na("no vehicle_status.nav_state") if ph.modes is None
         else ", ".join(ph.modes) or "none"),
        ("err RMS [deg]", _triplet(m.err_rms, 180 / np.pi)),
        ("err RMS angle", _na(m.err_angle_rms) if isinstance(m.err_angle_rms, str)
         else f"{_g(np.degrees(m.err_angle_rms))} deg"),
        ("err max [deg]", _triplet(m.err_max, 180 / np.pi)),
        ("ISE [rad2 s]", _triplet(m.ise)),
        ("torque IADU", _triplet(m.iadu)),
    ]
    if authority is not None:
        rows.append(("torque IADU [N m]", _triplet(m.iadu, authority)))
    rows.append(("torque TV [/s]", _triplet(m.torque_tv)))
    if authority is not None:
        rows.append(("torque TV [N m/s]", _triplet(m.torque_tv, authority)))
    n_mot = 0 if m.motors is None else m.motors.shape[1]
    rows += [
        ("motor TV [/s]", _na(m.motor_tv) if isinstance(m.motor_tv, str)
         else f"{_g(m.motor_tv)} (mean of {n_mot} motors)"),
        ("motor saturated", _na(m.motor_sat) if isinstance(m.motor_sat, str)
         else f"{100 * m.motor_sat:.1f} % of samples"),
    ]
    for i, ax in enumerate(AXES):
        scale = None if authority is None else float(authority[i])
        rows.append((f"osc torque {ax}", _osc(m.spectra.get("torque", "n/a"), i, "", scale)))
    for i, ax in enumerate(AXES):
        rows.append((f"osc error {ax}", _osc(m.spectra.get("error", "n/a"), i, " deg", None)))
    fs = m.failsafe
    rows.append(("failsafe", _na(fs) if isinstance(fs, str) else
                 ("no" if not fs else "yes " + _intervals(fs) + " s")))
    ff = m.failure_flags
    rows.append(("failure detector", _na(ff) if isinstance(ff, str) else
                 (", ".join(ff) if ff else "none")))
    counts: dict[str, int] = {}
    for w in m.warnings:
        counts[w.level] = counts.get(w.level, 0) + 1
    rows.append(("warnings, errors", ", ".join(f"{n} {lv}{'s' if n > 1 else ''}"
                                               for lv, n in counts.items()) or "none"))
    short = {"vehicle_attitude": "attitude", "vehicle_torque_setpoint": "torque",
             "actuator_motors": "motors"}
    rows.append(("logged at [Hz]", ", ".join(f"{short[k]} {v:.3g}" for k, v in m.rates.items())
                 or "n/a (no attitude, torque or motor topic)"))
    rows.append(("slow logging", "none" if not m.slow_logging else "SLOW: " + ", ".join(
        w.split(" ", 1)[0] for w in m.slow_logging) + " (below the control loop's rate; "
        "their variations read low)"))
    return rows


def format_table(metrics: list[LogMetrics], authority: np.ndarray | None = None,
                 width: int = WIDTH) -> str:
    """Plain-text table, one column per log; cells wrap within their column."""
    names = unique_names(metrics)
    per_log = [table_rows(m, authority) for m in metrics]
    labels = [r[0] for r in per_log[0]]
    lab_w = max(LABEL_W, max(len(x) for x in labels))
    cell_w = max(MIN_CELL, (width - lab_w - 2 * len(metrics)) // len(metrics))
    content = max([len(n) for n in names] + [len(r[1]) for rows in per_log for r in rows])
    cell_w = min(cell_w, content)
    lines = ["  ".join(["METRIC".ljust(lab_w)] + [n[:cell_w].ljust(cell_w) for n in names])
             .rstrip(), "  ".join(["-" * lab_w] + ["-" * cell_w] * len(names))]
    for i, label in enumerate(labels):
        cells = [textwrap.wrap(rows[i][1], cell_w, break_on_hyphens=False) or [""]
                 for rows in per_log]
        for k in range(max(len(c) for c in cells)):
            parts = [(label if k == 0 else "").ljust(lab_w)]
            parts += [(c[k] if k < len(c) else "").ljust(cell_w) for c in cells]
            lines.append("  ".join(parts).rstrip())
    return "\n".join(lines)


def format_messages(metrics: list[LogMetrics], limit: int = 20, width: int = WIDTH) -> str:
    """The logged messages of level warning or worse, per log, wrapped within ``width``."""
    out = []
    for name, m in zip(unique_names(metrics), metrics, strict=True):
        if not m.warnings:
            continue
        out.append(f"{name}: messages of level warning or worse")
        for w in m.warnings[:limit]:
            out += textwrap.wrap(f"{w.t:8.2f} s  {w.level:<8} {w.text}", max(20, width - 2),
                                 initial_indent="  ", subsequent_indent=" " * 23)
        if len(m.warnings) > limit:
            out.append(f"  ... and {len(m.warnings) - limit} more")
    return "\n".join(out)


def format_slow_logging(metrics: list[LogMetrics], width: int = WIDTH) -> str:
    """Per log, each metric topic logged slower than the control loop (the warnings)."""
    out = []
    for name, m in zip(unique_names(metrics), metrics, strict=True):
        for w in m.slow_logging:
            out += textwrap.wrap(f"{name}: {w}", width, subsequent_indent="  ")
    return "\n".join(out)


def report_text(metrics: list[LogMetrics], authority: np.ndarray | None = None,
                width: int = WIDTH) -> str:
    """What ``designer log`` prints, within ``width`` columns."""
    parts = [format_table(metrics, authority, width), textwrap.fill(NOTE, width)]
    for extra in (format_slow_logging(metrics, width), format_messages(metrics, width=width)):
        if extra:
            parts.append(extra)
    return "\n\n".join(parts)


# ---------------------------------------------------------------- --out

def markdown(metrics: list[LogMetrics], authority: np.ndarray | None = None) -> str:
    """summary.md: the table, the messages, the files and the definitions."""
    names = unique_names(metrics)
    per_log = [table_rows(m, authority) for m in metrics]
    esc = str.maketrans({"|": "\\|"})
    lines = ["# Flight logs", "", "| metric | " + " | ".join(names) + " |",
             "| --- |" + " --- |" * len(names)]
    for i, (label, _) in enumerate(per_log[0]):
        lines.append(f"| {label} | " + " | ".join(r[i][1].translate(esc) for r in per_log) + " |")
    lines += ["", NOTE + ".", ""]
    for name, m in zip(names, metrics, strict=True):
        lines += [f"## {name}", "", f"`{m.log.path}`", ""]
        lines += [f"**Logged slower than the control loop:** {w}." for w in m.slow_logging]
        lines += [""] if m.slow_logging else []
        lines += [f"![attitude]({name}/attitude.png)", f"![torque]({name}/torque.png)",
                  f"![spectrum]({name}/spectrum.png)", ""]
        if m.warnings:
            lines += ["| t [s] | level | message |", "| --- | --- | --- |"]
            lines += [f"| {w.t:.2f} | {w.level} | {w.text.translate(esc)} |" for w in m.warnings]
            lines.append("")
    lines += ["## Definitions", "", (metrics_module.__doc__ or "").strip(), ""]
    return "\n".join(lines)


def _phase_labels(m: LogMetrics, t: np.ndarray) -> np.ndarray:
    lab = np.full(t.shape, "ground", dtype=object)
    lab[in_intervals(t, m.phases.airborne)] = "airborne"
    for name in ("takeoff", "hover", "landing"):
        iv = getattr(m.phases, name)
        if iv:
            lab[in_intervals(t, iv)] = name
    return lab


def _write_csv(path: Path, header: list[str], cols: list[np.ndarray]) -> None:
    text = [",".join(header)]
    for row in zip(*cols, strict=True):
        text.append(",".join(x if isinstance(x, str) else f"{x:.9g}" for x in row))
    path.write_text("\n".join(text) + "\n", encoding="utf-8")


def _write_log_files(m: LogMetrics, d: Path, authority: np.ndarray | None) -> None:
    d.mkdir(parents=True)
    ph = m.phases
    rows = [(k, lo, hi) for k in ("armed", "airborne", "takeoff", "hover", "landing")
            for lo, hi in (getattr(ph, k) or [])]
    (d / "phases.csv").write_text("phase,start_s,end_s\n" + "".join(
        f"{k},{lo:.3f},{hi:.3f}\n" for k, lo, hi in rows), encoding="utf-8")
    if not isinstance(m.att, str):
        a = m.att
        eu, eu_sp = np.degrees(euler_from_quaternion(a.q)), np.degrees(euler_from_quaternion(a.q_d))
        err = np.degrees(a.err)
        _write_csv(d / "attitude.csv",
                   ["t_s", "phase"] + [f"{ax}_deg" for ax in AXES] + [f"{ax}_sp_deg" for ax in AXES]
                   + [f"err_{ax}_deg" for ax in AXES],
                   [a.t, _phase_labels(m, a.t), *eu.T, *eu_sp.T, *err.T])
    if m.torque is not None:
        cols = [m.torque_t, _phase_labels(m, m.torque_t), *m.torque.T]
        head = ["t_s", "phase"] + [f"{ax}_norm" for ax in AXES]
        if authority is not None:
            cols += list((m.torque * authority).T)
            head += [f"{ax}_Nm" for ax in AXES]
        _write_csv(d / "torque.csv", head, cols)
    if m.motors is not None and m.motors.shape[1]:
        _write_csv(d / "motors.csv", ["t_s", "phase"] + [f"motor{i}" for i in
                                                         range(m.motors.shape[1])],
                   [m.motors_t, _phase_labels(m, m.motors_t), *m.motors.T])
    specs = {k: s for k, s in m.spectra.items() if isinstance(s, Spectrum)}
    if specs:
        f = next(iter(specs.values())).f
        head, cols = ["f_Hz"], [f]
        for k, s in specs.items():
            if s.f.shape == f.shape:
                head += [f"psd_{k}_{ax}" for ax in AXES]
                cols += list(s.psd.T)
        _write_csv(d / "spectrum.csv", head, cols)
    _plots(m, d)


def _shade(ax, m: LogMetrics) -> None:
    for lo, hi in m.phases.airborne:
        ax.axvspan(lo, hi, color="0.93", lw=0)
    for lo, hi in m.phases.hover or []:
        ax.axvspan(lo, hi, color="#dde9f7", lw=0)


def _plots(m: LogMetrics, d: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    title = f"{m.log.name} (grey: airborne, blue: hover)"
    fig, axs = plt.subplots(3, 1, sharex=True, figsize=(9, 7))
    if isinstance(m.att, str):
        axs[0].text(0.5, 0.5, _na(m.att), ha="center", transform=axs[0].transAxes)
    else:
        eu = np.degrees(euler_from_quaternion(m.att.q))
        sp = np.degrees(euler_from_quaternion(m.att.q_d))
        for i, ax in enumerate(axs):
            _shade(ax, m)
            ax.plot(m.att.t, eu[:, i], lw=0.8, label="estimate")
            ax.plot(m.att.t, sp[:, i], lw=0.8, ls="--", label="setpoint")
            ax.set_ylabel(f"{AXES[i]} [deg]")
        axs[0].legend(loc="upper right", fontsize=8)
    axs[-1].set_xlabel("t [s]")
    fig.suptitle(f"attitude vs setpoint: {title}")
    fig.savefig(d / "attitude.png", dpi=110, bbox_inches="tight")
    plt.close(fig)

    fig, axs = plt.subplots(3, 1, sharex=True, figsize=(9, 7))
    if m.torque is None:
        axs[0].text(0.5, 0.5, _na("no topic vehicle_torque_setpoint"), ha="center",
                    transform=axs[0].transAxes)
    else:
        for i, ax in enumerate(axs):
            _shade(ax, m)
            ax.plot(m.torque_t, m.torque[:, i], lw=0.6)
            ax.set_ylabel(f"{AXES[i]} [norm]")
    axs[-1].set_xlabel("t [s]")
    fig.suptitle(f"vehicle_torque_setpoint: {title}")
    fig.savefig(d / "torque.png", dpi=110, bbox_inches="tight")
    plt.close(fig)

    fig, axs = plt.subplots(3, 2, sharex=True, figsize=(10, 7))
    for col, (key, unit) in enumerate((("torque", "norm"), ("error", "deg"))):
        s = m.spectra.get(key, "n/a")
        axs[0, col].set_title(f"{'torque setpoint' if key == 'torque' else 'attitude error'}"
                              f" over hover, PSD [{unit}^2/Hz]", fontsize=9)
        if isinstance(s, str):
            axs[0, col].text(0.5, 0.5, _na(s), ha="center", transform=axs[0, col].transAxes)
            continue
        for i in range(3):
            ax = axs[i, col]
            ax.loglog(s.f[1:], s.psd[1:, i], lw=0.8)
            pk = s.peaks[i]
            if pk is not None:
                k = int(np.argmin(np.abs(s.f - pk.freq)))
                ax.plot([pk.freq], [s.psd[k, i]], "rv")
                ax.annotate(f"{pk.freq:.2f} Hz", (pk.freq, s.psd[k, i]), fontsize=8,
                            xytext=(4, 4), textcoords="offset points", color="r")
            ax.axvline(1.0, color="0.7", lw=0.6)
            ax.set_ylabel(AXES[i])
    for ax in axs[-1]:
        ax.set_xlabel("f [Hz]")
    fig.suptitle(f"spectra (Welch, 2 s windows; peak marked when significant): {m.log.name}")
    fig.savefig(d / "spectrum.png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def write_outputs(metrics: list[LogMetrics], out: Path,
                  authority: np.ndarray | None = None) -> list[Path]:
    """Write ``out/summary.md`` and ``out/<log>/`` (CSV, PNG): built in a temporary folder,
    then each entry renamed into place (other files in ``out`` are left alone)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        for name, m in zip(unique_names(metrics), metrics, strict=True):
            _write_log_files(m, tmp / name, authority)
        (tmp / "summary.md").write_text(markdown(metrics, authority), encoding="utf-8")
        out.mkdir(exist_ok=True)
        written = []
        for entry in sorted(tmp.iterdir()):
            target = out / entry.name
            if target.is_dir() and not target.is_symlink():
                old = Path(tempfile.mkdtemp(prefix=f".{entry.name}.old-", dir=out))
                os.rmdir(old)
                os.rename(target, old)
                os.rename(entry, target)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(entry, target)
            written.append(target)
        return written
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
