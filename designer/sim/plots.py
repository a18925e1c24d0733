"""Figures equivalent to the paper's Figs. 2-8 (matplotlib, Agg backend, PNG and SVG).

For a scenario and the trajectories of one or more controllers (flight 0 of each):

* ``<scenario>_states``: attitude vs reference (Figs. 2, 3, 5);
* ``<scenario>_errors``: e = eta - eta_d (Figs. 4, 6);
* ``<scenario>_disturbance``: CTSMBAADC's d_hat vs the true lumped disturbance of the model
  eq. 3 and its external part (load / disturbance torque over J), rad/s^2 (Fig. 7);
* ``<scenario>_controls``: the controllers' torques, N m (Fig. 8).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from designer import laws
from designer.sim.metrics import label
from designer.sim.simulate import Trajectory

AXIS_LABELS = ("roll φ", "pitch θ", "yaw ψ")
COLORS = {
    "ctsmbaadc": "#d62728", "ctsmbaadc_ff": "#8c564b", "bssmc": "#1f77b4",
    "bssmc_sign": "#17becf", "tc": "#2ca02c",
    "anftsmc": "#9467bd", "px4": "#ff7f0e",
}
USER_COLORS = ("#e377c2", "#bcbd22", "#7f7f7f")  # user laws, in the order they were registered
MAX_POINTS = 6000


def _pyplot():  # noqa: ANN202 - the matplotlib.pyplot module
    """matplotlib's pyplot on the Agg backend, loaded when a figure is drawn: importing it
    takes about half a second, which the checks and the tuner (they fly this package but draw
    nothing) need not pay."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def color(name: str) -> str | None:
    """A controller's line colour: :data:`COLORS`, a registered user law's from
    :data:`USER_COLORS`, else None (matplotlib's cycle)."""
    if name in COLORS:
        return COLORS[name]
    users = [n for n in laws.USER_LAWS if n not in COLORS]
    return USER_COLORS[users.index(name) % len(USER_COLORS)] if name in users else None


def _dec(n: int) -> slice:
    return slice(None, None, max(1, n // MAX_POINTS))


def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    if width <= 1:
        return x
    k = np.ones(width) / width
    return np.apply_along_axis(lambda c: np.convolve(c, k, mode="same"), 0, x)


def _save(fig, out_dir: Path, stem: str, formats: Sequence[str]) -> list[Path]:
    paths = []
    for fmt in formats:
        p = out_dir / f"{stem}.{fmt}"
        fig.savefig(p, dpi=130 if fmt == "png" else None, bbox_inches="tight")
        paths.append(p)
    _pyplot().close(fig)
    return paths


def _axes(title: str, ylabel: str):
    fig, axs = _pyplot().subplots(3, 1, figsize=(9, 7.5), sharex=True)
    fig.suptitle(title)
    for ax, name in zip(axs, AXIS_LABELS, strict=True):
        ax.set_ylabel(f"{name} {ylabel}")
        ax.grid(True, alpha=0.3)
    axs[-1].set_xlabel("time (s)")
    return fig, axs


def write_figures(
    trajs: Mapping[str, Trajectory], scenario: str, out_dir: Path,
    formats: Sequence[str] = ("png", "svg"),
) -> list[Path]:
    """Write the four figures of one scenario into ``out_dir``; returns the files written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    first = next(iter(trajs.values()))
    t = first.t
    sl = _dec(t.size)
    deg = np.rad2deg

    fig, axs = _axes(f"{scenario}: attitude vs reference", "(deg)")
    for i, ax in enumerate(axs):
        ax.plot(t[sl], deg(first.eta_d[sl, i]), "k--", lw=1.2, label="reference")
        for name, tr in trajs.items():
            ax.plot(t[sl], deg(tr.eta[sl, 0, i]), lw=1.0, color=color(name),
                    label=label(name))
    axs[0].legend(loc="upper right", fontsize=8, ncol=3)
    paths += _save(fig, out_dir, f"{scenario}_states", formats)

    fig, axs = _axes(f"{scenario}: attitude error e = η − η_d", "(deg)")
    for i, ax in enumerate(axs):
        for name, tr in trajs.items():
            ax.plot(t[sl], deg(tr.error[sl, 0, i]), lw=1.0, color=color(name),
                    label=label(name))
    axs[0].legend(loc="upper right", fontsize=8, ncol=3)
    paths += _save(fig, out_dir, f"{scenario}_errors", formats)

    dtraj = next((tr for tr in trajs.values() if tr.d_hat is not None), None)
    if dtraj is not None:
        h = t[1] - t[0]
        width = max(1, int(round(0.02 / h)))
        fig, axs = _axes(f"{scenario}: disturbance estimate (CTSMBAADC)", "(rad/s²)")
        for i, ax in enumerate(axs):
            ax.plot(t[sl], dtraj.d_true[sl, 0, i], color="0.75", lw=0.6,
                    label="true lumped d (eq. 3), per sample")
            ax.plot(t[sl], _smooth(dtraj.d_true[:, 0, i], width)[sl], color="0.3", lw=1.0,
                    label="true lumped d, 20 ms mean")
            ax.plot(t[sl], dtraj.d_ext[sl, 0, i], "b--", lw=1.0, label="external (load) / J")
            ax.plot(t[sl], dtraj.d_hat[sl, 0, i], color=COLORS["ctsmbaadc"], lw=1.2,
                    label="d̂ = γ1 (FTDO)")
            lo, hi = np.percentile(dtraj.d_true[:, 0, i], [1, 99])
            pad = 0.2 * (hi - lo) + 0.5
            ax.set_ylim(min(lo, dtraj.d_hat[:, 0, i].min()) - pad,
                        max(hi, dtraj.d_hat[:, 0, i].max()) + pad)
        axs[0].legend(loc="upper right", fontsize=7, ncol=2)
        paths += _save(fig, out_dir, f"{scenario}_disturbance", formats)

    fig, axs = _axes(f"{scenario}: control torque u (after saturation)", "(N m)")
    for i, ax in enumerate(axs):
        for name, tr in trajs.items():
            ax.plot(t[sl], tr.torque[sl, 0, i], lw=0.8, color=color(name),
                    label=label(name), alpha=0.85)
    axs[0].legend(loc="upper right", fontsize=8, ncol=3)
    paths += _save(fig, out_dir, f"{scenario}_controls", formats)
    return paths
