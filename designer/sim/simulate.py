"""The closed loop: plant + sensors + controller + scenario, N flights at once.

At every controller sample k (t_k = k h): measure, look up the reference, compute the torque,
hold it for one period while the plant integrates.  Metrics are accumulated on line (so a
Monte-Carlo batch needs no (K, N, 3) storage); with ``record=True`` the full trajectories are
kept for plots.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field, replace

import numpy as np
from tqdm import tqdm

from designer.attitude import quaternion_from_euler, wrap_angle
from designer.design import Design
from designer.sim.controllers import Controller, RefSample
from designer.sim.plants import PlantConfig, gyro_coefficients, make_plant, rate_products
from designer.sim.scenarios import Scenario

OMEGA_LIMIT = 35.0  # rad/s: a body rate beyond this is a diverged flight
ERROR_LIMIT = np.pi / 2  # rad: an attitude error beyond this is a diverged flight


class Unstable(RuntimeError):
    """A simulated flight diverged or produced a non-finite number."""


@dataclass
class Accumulated:
    """On-line metrics over the scenario's window, each (N, 3) unless noted."""

    ise: np.ndarray  # rad^2 s
    iadu: np.ndarray  # N m, total variation of the controller's saturated torque
    iadu_applied: np.ndarray  # N m, total variation of the torque the motors produced
    peak_torque: np.ndarray  # N m, max |u|
    time_saturated: np.ndarray  # s with |u_cmd| >= torque_max
    max_error: np.ndarray  # rad, max |e| over the window
    max_error_late: np.ndarray  # rad, max |e| over the last 20 % of the run
    last_outside: np.ndarray  # s, last time |e| > settle band (settling time)
    max_rate: np.ndarray  # (N,) rad/s, max |omega| over the run


@dataclass
class Trajectory:
    """Recorded signals; arrays (K, N, 3) unless noted."""

    t: np.ndarray  # (K,)
    eta: np.ndarray  # true attitude
    eta_dot: np.ndarray  # true Euler rates
    eta_d: np.ndarray  # (K, 3)
    eta_d_dot: np.ndarray  # (K, 3)
    torque: np.ndarray  # controller output (saturated), N m
    torque_cmd: np.ndarray  # controller demand before saturation
    applied: np.ndarray  # torque produced by the motors (equal to torque on ideal plants)
    d_hat: np.ndarray | None  # observer estimate (CTSMBAADC), rad/s^2
    d_true: np.ndarray  # lumped disturbance of the controller's model eq. 3, rad/s^2
    d_ext: np.ndarray  # external part: (load + disturbance torque) / J, rad/s^2

    @property
    def error(self) -> np.ndarray:
        return wrap_angle(self.eta - self.eta_d[:, None, :])


@dataclass
class SimResult:
    scenario: Scenario
    controller: str
    config: PlantConfig
    n: int
    seed: int
    acc: Accumulated
    traj: Trajectory | None = None
    extra: dict = field(default_factory=dict)


def effective_config(scenario: Scenario, config: PlantConfig) -> PlantConfig:
    """The scenario's load applies unless the plant config already sets a load mass; the
    fields the scenario needs (:meth:`Scenario.plant_overrides`) apply."""
    over = scenario.plant_overrides()
    if over:
        config = replace(config, **over)
    if scenario.load is not None and not np.any(config.load_mass):
        return replace(config, load_mass=scenario.load.mass, load_position=scenario.load.position)
    return config


def simulate(
    design: Design,
    scenario: Scenario,
    controller: Controller,
    config: PlantConfig,
    n: int = 1,
    seed: int = 0,
    record: bool = True,
    check: bool = True,
    progress: bool | tqdm = False,
    settle_band: np.ndarray | float | None = None,
) -> SimResult:
    """Run one scenario for N flights; raise :class:`Unstable` if ``check`` and one diverges.

    ``progress``: True for a tqdm bar on stderr (only when it is a terminal), or an existing
    tqdm bar to advance by one per sample.  ``settle_band`` (rad, per axis) defaults to 0.1 deg.
    """
    cfg = effective_config(scenario, config)
    rng = np.random.default_rng(seed)
    plant = make_plant(design, cfg, n, rng, np.array(scenario.initial_attitude))
    h = design.dt
    t = scenario.times(design)
    K = t.size
    eta_d, eta_d_dot, eta_d_ddot = scenario.reference(design)
    t0, t1 = scenario.window()
    in_win = (t >= t0 - 1e-12) & (t < t1 - 1e-12)
    late = t >= 0.8 * scenario.duration
    band = np.deg2rad(0.1) if settle_band is None else np.asarray(settle_band)
    tmax = np.array(design.vehicle.torque_max)
    z = np.zeros((n, 3))
    acc = Accumulated(z.copy(), z.copy(), z.copy(), z.copy(), z.copy(), z.copy(), z.copy(),
                      z.copy(), np.zeros(n))
    if record:
        shp = (K, n, 3)
        rec = {k: np.empty(shp) for k in ("eta", "eta_dot", "torque", "torque_cmd", "applied")}
        rec_dhat = None
    dist_times = bool(scenario.disturbances)
    u_prev = None
    a_prev = None
    bad = np.zeros(n, dtype=bool)
    meas = plant.measure()
    controller.reset(meas)
    own_bar = not isinstance(progress, tqdm)
    bar = (tqdm(total=K, desc=f"{scenario.name}/{controller.name}", unit="step",
                disable=not (progress and sys.stderr.isatty()), file=sys.stderr, leave=False)
           if own_bar else progress)
    for k in range(K):
        if k % 100 == 0 and k:
            bar.update(100)
        if k > 0:
            meas = plant.measure()
        ref = RefSample(eta_d[k], eta_d_dot[k], eta_d_ddot[k])
        u = controller.step(meas, ref, h)
        eta_t, rate_t = plant.truth()
        e = wrap_angle(eta_t - eta_d[k])
        ae = np.abs(e)
        if in_win[k]:
            acc.ise += e * e * h
            if u_prev is not None:
                acc.iadu += np.abs(u - u_prev)
            np.maximum(acc.peak_torque, np.abs(u), out=acc.peak_torque)
            cmd = controller.last.get("torque_cmd", u)
            acc.time_saturated += (np.abs(cmd) >= tmax - 1e-12) * h
            np.maximum(acc.max_error, ae, out=acc.max_error)
            u_prev = u
        if late[k]:
            np.maximum(acc.max_error_late, ae, out=acc.max_error_late)
        acc.last_outside = np.where(ae > band, t[k] + h, acc.last_outside)
        omega = getattr(plant, "omega", None)
        rate_abs = np.abs(rate_t if omega is None else omega).max(axis=-1)
        np.maximum(acc.max_rate, rate_abs, out=acc.max_rate)
        if record:
            rec["eta"][k], rec["eta_dot"][k], rec["torque"][k] = eta_t, rate_t, u
            rec["torque_cmd"][k] = controller.last.get("torque_cmd", u)
            if "d_hat" in controller.last:
                if rec_dhat is None:
                    rec_dhat = np.zeros((K, n, 3))
                rec_dhat[k] = controller.last["d_hat"]
        ext = scenario.disturbance(t[k]) if dist_times else 0.0
        plant.advance(u, ext)
        if in_win[k]:
            app = plant.applied
            if a_prev is not None:
                acc.iadu_applied += np.abs(app - a_prev)
            a_prev = app
        if record:
            rec["applied"][k] = plant.applied
        if k % 50 == 0 or k == K - 1:
            bad |= ~np.all(np.isfinite(u), axis=-1) | ~np.all(np.isfinite(eta_t), axis=-1)
            bad |= (rate_abs > OMEGA_LIMIT) | (ae.max(axis=-1) > ERROR_LIMIT)
            if bad.all():
                break
    bar.update(K - 100 * ((K - 1) // 100) if K > 1 else K)
    if own_bar:
        bar.close()
    res = SimResult(scenario, controller.name, cfg, n, seed, acc)
    res.extra["unstable"] = np.flatnonzero(bad)
    if check and bad.any():
        idx = np.flatnonzero(bad)
        raise Unstable(
            f"{scenario.name}/{controller.name}: {idx.size} of {n} flights diverged or gave "
            f"NaN (first: {idx[:10].tolist()}, seed {seed}); max |omega| = "
            f"{np.nanmax(acc.max_rate):.3g} rad/s"
        )
    if record:
        _, rate_end = plant.truth()
        res.traj = trajectory(design, scenario, plant, rec, rec_dhat, rate_end)
    return res


def trajectory(design: Design, scenario: Scenario, plant, rec: dict[str, np.ndarray],
               d_hat: np.ndarray | None, rate_end: np.ndarray) -> Trajectory:
    """The Trajectory of recorded (K, N, 3) signals ``eta``, ``eta_dot`` (true), ``torque``,
    ``torque_cmd`` and ``applied``: adds the reference, the lumped disturbance of the model
    (from the true Euler rates, ``rate_end`` those after the last sample) and the external
    one (``plant.load_torque`` and the scenario's torques)."""
    h = design.dt
    t = scenario.times(design)
    eta_d, eta_d_dot, _ = scenario.reference(design)
    J = np.array(design.vehicle.inertia)
    rd = rec["eta_dot"]
    nxt = np.concatenate([rd[1:], rate_end[None]], axis=0)
    d_true = (nxt - rd) / h - gyro_coefficients(J) * rate_products(rd) - rec["torque"] / J
    ext = np.array([scenario.disturbance(tk) for tk in t])[:, None, :]
    q = quaternion_from_euler(rec["eta"])
    d_ext = (plant.load_torque(q) + ext) / J
    return Trajectory(
        t, rec["eta"], rd, eta_d, eta_d_dot, rec["torque"], rec["torque_cmd"], rec["applied"],
        d_hat, d_true, d_ext,
    )
