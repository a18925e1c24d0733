"""Performance indexes and the Table II-shaped comparison.

Definitions (per axis, over the scenario's metric window [t_i, t_f), samples t_k = k h):

* ISE  = sum_k e_k^2 h, rad^2 s, with e = wrap(eta - eta_d) of the *true* attitude;
* IADU = sum_k |u_k - u_(k-1)|, N m: the total variation of the controller's saturated torque,
  i.e. the integral of |du/dt| for a piecewise-constant signal.  ``iadu_applied`` is the same
  for the torque the motors actually produce (after allocation, clipping and motor lag);
* settling time: the end of the last sample with |e| above the band (0.1 deg unless stated);
* overshoot: the largest excursion past the target opposite to the initial error, % of it;
* peak torque: max |u|; time saturated: total time with |u_cmd| >= torque_max.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from designer import laws
from designer.design import AXES

# Mechali et al., Table II (load experiment): ISE (rad^2 s) and IADU per axis.
PAPER_TABLE2: dict[str, dict[str, tuple[float, float, float]]] = {
    "tc": {"ise": (0.089, 0.076, 0.04527), "iadu": (3.290, 3.394, 3.116)},
    "bssmc": {"ise": (0.109, 0.092, 0.04537), "iadu": (7.921, 3.183, 1.209)},
    "anftsmc": {"ise": (0.097, 0.068, 0.02768), "iadu": (3.028, 2.694, 1.182)},
    "ctsmbaadc": {"ise": (0.066, 0.064, 0.02512), "iadu": (1.425, 1.610, 0.535)},
}
# the paper's row each simulated controller is compared with: both discretisations of TC and
# both forms of BSSMC are the paper's law of that name
PAPER_ROW = {"tc": "tc", "tc_explicit": "tc", "bssmc": "bssmc", "bssmc_sign": "bssmc",
             "anftsmc": "anftsmc", "ctsmbaadc": "ctsmbaadc"}
LABELS = {
    "ctsmbaadc": "CTSMBAADC", "ctsmbaadc_ff": "CTSMBAADC + feed-forward",
    "bssmc": "BSSMC (boundary layer)", "bssmc_sign": "BSSMC (sign)", "tc": "TC (implicit)",
    "tc_explicit": "TC (explicit)", "anftsmc": "ANFTSMC", "px4": "PX4 cascade",
}


def label(controller: str) -> str:
    """How tables, figures and reports name a controller: :data:`LABELS`, a user law's title
    and name (registered with :func:`designer.laws.register`: ``"PD law (pd)"``), else the
    name itself."""
    if controller in LABELS:
        return LABELS[controller]
    law = laws.USER_LAWS.get(controller)
    title = " ".join(str(law.title).split()) if law is not None else ""
    return f"{title} ({controller})" if title else controller


def ise(e: np.ndarray, h: float) -> np.ndarray:
    """Integral of the squared error, rectangle rule over axis 0."""
    return np.sum(np.asarray(e) ** 2, axis=0) * h


def iadu(u: np.ndarray) -> np.ndarray:
    """Total variation of a sampled signal over axis 0."""
    return np.sum(np.abs(np.diff(np.asarray(u), axis=0)), axis=0)


def settling_time(t: np.ndarray, e: np.ndarray, band: float | np.ndarray) -> np.ndarray:
    """End of the last sample (over axis 0) with |e| > band; t[0] if never outside."""
    h = t[1] - t[0] if t.size > 1 else 0.0
    outside = np.abs(e) > band
    k = e.shape[0]
    last = k - 1 - np.argmax(outside[::-1], axis=0)
    return np.where(outside.any(axis=0), t[0] + (last + 1) * h, t[0])


def overshoot(e: np.ndarray, e0: np.ndarray | None = None) -> np.ndarray:
    """Largest excursion of e past 0 opposite to its initial sign, in % of |e0|."""
    e = np.asarray(e)
    e0 = e[0] if e0 is None else np.asarray(e0)
    past = np.max(-np.sign(e0) * e, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.abs(e0) > 0, 100.0 * np.maximum(past, 0.0) / np.abs(e0), 0.0)


def step_metrics(t: np.ndarray, e: np.ndarray, steps: Iterable, duration: float,
                 band: float) -> dict[str, np.ndarray]:
    """Per-step settling time (s after the step) and overshoot (%) averaged over the steps of
    each axis, for an error e (K, 3) of one flight; nan where an axis has no step."""
    ts = [[] for _ in range(3)]
    ov = [[] for _ in range(3)]
    by_axis: dict[int, list] = {}
    for s in steps:
        by_axis.setdefault(s.axis, []).append(s.time)
    all_times = sorted({s.time for s in steps} | {duration})
    for ax, times in by_axis.items():
        for t0 in times:
            t1 = min(x for x in all_times if x > t0 + 1e-9)
            sl = (t >= t0 - 1e-12) & (t < t1 - 1e-12)
            seg = e[sl, ax]
            if seg.size < 2:
                continue
            ts[ax].append(float(settling_time(t[sl], seg, band)) - t0)
            ov[ax].append(float(overshoot(seg)))
    nan = math.nan
    return {
        "step_settling": np.array([np.mean(x) if x else nan for x in ts]),
        "step_overshoot": np.array([np.mean(x) if x else nan for x in ov]),
    }


# ----------------------------------------------------------------------------- tables


def ranks(values: Mapping[str, float]) -> dict[str, int]:
    """Rank 1 = smallest; ties share the smaller rank; nan ranks last."""
    order = sorted(values, key=lambda k: (math.isnan(values[k]), values[k]))
    out, prev, r = {}, None, 0
    for i, k in enumerate(order):
        if prev is None or values[k] != values[prev]:
            r = i + 1
        out[k] = r
        prev = k
    return out


def table2_rows(results: Mapping[str, Mapping[str, np.ndarray]], paper: bool = True) -> list[dict]:
    """Rows of the Table II-shaped comparison.

    ``results`` maps controller -> {"ise": (3,), "iadu": (3,), "iadu_applied": (3,)}.  Each row
    has the simulated value and its rank among the simulated controllers, and (``paper``: the
    load experiment) the paper's value and rank among its four where the paper reports one
    (:data:`PAPER_ROW`: the same law's row).
    """
    rows = []
    metrics = ("ise", "iadu", "iadu_applied")
    sim_rank = {
        (m, ax): ranks({c: float(r[m][ax]) for c, r in results.items()})
        for m in metrics for ax in range(3)
    }
    paper_rank = {
        (m, ax): ranks({c: PAPER_TABLE2[c][m][ax] for c in PAPER_TABLE2})
        for m in ("ise", "iadu") for ax in range(3)
    }
    for c, r in results.items():
        row: dict = {"controller": c, "label": label(c)}
        for m in metrics:
            for ax, name in enumerate(AXES):
                key = f"{m}_{name}"
                row[key] = float(r[m][ax])
                row[f"{key}_rank"] = sim_rank[(m, ax)][c]
                if m in ("ise", "iadu"):
                    pc = PAPER_ROW.get(c)
                    ref = PAPER_TABLE2[pc][m] if paper and pc else None
                    row[f"{key}_paper"] = ref[ax] if ref else None
                    row[f"{key}_paper_rank"] = paper_rank[(m, ax)][pc] if ref else None
        rows.append(row)
    return rows


def _fmt(x: float | None, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.{digits}g}"


def table2_markdown(rows: list[dict], title: str = "") -> str:
    """Markdown: simulated value (rank) / paper value (rank) for ISE and IADU per axis."""
    head = ["Controller"]
    for m, unit in (("ISE", "rad²s"), ("IADU", "N m"), ("IADU motors", "N m")):
        head += [f"{m} {ax} ({unit})" for ax in ("φ", "θ", "ψ")]
    lines = [f"### {title}", ""] if title else []
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["label"]]
        for m in ("ise", "iadu", "iadu_applied"):
            for ax in AXES:
                k = f"{m}_{ax}"
                cell = f"{_fmt(r[k])} ({r[k + '_rank']})"
                if r.get(k + "_paper") is not None:
                    cell += f" / paper {_fmt(r[k + '_paper'])} ({r[k + '_paper_rank']})"
                cells.append(cell)
        lines.append("| " + " | ".join(cells) + " |")
    has_paper = any(r.get("ise_roll_paper") is not None for r in rows)
    lines += ["", "Cells: simulated value (rank among the simulated controllers)"
              + (" / the paper's Table II value (rank among its four controllers)"
                 if has_paper else "")
              + ".  IADU = total variation of the controller's torque; IADU motors = of the "
              "torque the motors produce."]
    return "\n".join(lines) + "\n"


def write_csv(path: Path, rows: list[dict]) -> Path:
    """Rows (list of dicts with the same keys, in order of first appearance) to CSV."""
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in keys})
    return path
