"""Monte-Carlo robustness: N flights with randomised plants, vectorised, optionally 2 workers.

Each flight draws (uniformly, independently; ``MonteCarloSpec`` holds the ranges, around its
``base`` plant):

* plant inertia = design inertia x base inertia_scale x (1 + U(-30 %, +30 %)) per axis (the
  controllers keep the design's value);
* motor time constants: up U(``motor_tau_up``), down = ``motor_down_ratio`` x up;
* gyro noise = U(0, 2) x the base plant's (one factor per flight, the base's per-axis ratios
  kept) rad/s and attitude-estimate noise U(0, 2 x the base's) rad;
* the 117 g load at arm length in a random direction of the body x-y plane (load placement).

Around which plant (:func:`preset_spec`, used by ``designer simulate --plant P --montecarlo N``
and by ``designer tune --plant P``): ``rigid`` (the default realistic plant, whose 12.5 / 25 ms
motors are a generic small quad's, not one vehicle's) keeps the spec's own range of such
motors, up U(8, 20) ms and down 2 x up; any other preset is the base and its motor lag is
randomised +-20 % around the preset's (``sih``: 40-60 ms, down = up as in SIH), its noise
0-2 x its own (``euler``, ``ideal-rigid``: no lag, no noise; only inertia and load vary).

Flights are simulated in fixed chunks with seeds from one ``SeedSequence``, so results do not
depend on the number of workers, nor on where the chunks run: ``client`` (a
``dask.distributed.Client``, see :func:`dask_client`) sends every chunk to a Dask cluster (a
LocalCluster of processes on this machine, or an existing cluster by its scheduler address),
and the summary equals the in-process one (tested).  Any diverged or non-finite flight raises
:class:`designer.sim.simulate.Unstable` naming the flights and their parameters.

``backend="compiled"`` (default) runs every controller on the rigid plant through the numba
kernel :mod:`designer.sim.kernel` (same model, same noise, results equal to the numpy path to
~1e-11 or better), with ``workers`` threads over chunks; the Euler plant uses the numpy path
(``backend="numpy"``: everything), with ``workers`` processes.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import multiprocessing as mp
import re
import signal
import socket
import struct
import sys
import warnings
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from designer.design import AXES, Design
from designer.sim import kernel
from designer.sim.controllers import NAMES
from designer.sim.cstep import design_law
from designer.sim.metrics import label, write_csv
from designer.sim.plants import PlantConfig
from designer.sim.rival_tuning import (
    TuningSetup,
    ideal_setup,
    judged_setup,
    make_controller,
    tuned_omega,
)
from designer.sim.run import plant_config, with_design_law
from designer.sim.scenarios import LOAD_MASS, get_scenario
from designer.sim.simulate import ERROR_LIMIT, OMEGA_LIMIT, Unstable, simulate

CHUNK = 250  # flights per vectorised batch
CONNECT_TIMEOUT = "10s"  # for the Dask client, once probe_scheduler found a scheduler there
PROBE_TIMEOUT = 5.0  # s: to connect to a --scheduler address and read its greeting
SCHEDULER_FORM = re.compile(r"(?:(tcp|tls)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9][A-Za-z0-9.-]*):"
                            r"([0-9]{1,5})")
SCHEDULER_RULE = ("a Dask scheduler's address is [tcp:// or tls://]HOST:PORT, PORT in 1-65535, "
                  "e.g. "
                  "tcp://10.0.0.5:8786 (the port `dask scheduler` prints, not its dashboard's "
                  "http:// address)")
BACKENDS = ("compiled", "numpy")


@dataclass(frozen=True)
class MonteCarloSpec:
    """Ranges of the randomised plant parameters (see module docstring)."""

    scenario: str = "load"
    controllers: tuple[str, ...] = ("ctsmbaadc", "bssmc", "bssmc_sign", "tc", "tc_explicit",
                                    "anftsmc", "px4")
    inertia_spread: float = 0.30
    motor_tau_up: tuple[float, float] = (0.008, 0.020)  # s
    motor_down_ratio: float = 2.0
    gyro_noise_max_factor: float = 2.0
    att_noise_max_factor: float = 2.0
    load_mass: float = LOAD_MASS
    load_radius: float | None = None  # m; None: the design's arm length
    base: PlantConfig = PlantConfig()
    duration: float | None = None  # s, override the scenario's duration
    precision: str = "f32"  # of the generated C core CTSMBAADC flies (compiled backend)
    rival_tuning: str = "judged"  # the rivals' tuning flight: "judged" (base plant) or "ideal"
    preset: str | None = None  # the plant preset base is (preset_spec); None: a plant of its own


PRESET_LAG_SPREAD = 0.20  # a preset's motor lag is randomised +-20 % around its value


def preset_spec(plant: str = "rigid", **fields: object) -> MonteCarloSpec:
    """The Monte-Carlo around the plant preset ``plant`` of :func:`designer.sim.run.plant_config`
    (the rule in the module docstring); ``fields``: the other ``MonteCarloSpec`` fields."""
    base = plant_config(plant)
    fields = {"preset": plant, **fields}
    if plant == "rigid":  # base == PlantConfig(): the spec's own motor range
        return MonteCarloSpec(**fields)
    up = float(np.mean(base.motor_tau_up))
    down = float(np.mean(base.motor_tau_down))
    s = PRESET_LAG_SPREAD
    return MonteCarloSpec(base=base, motor_tau_up=((1.0 - s) * up, (1.0 + s) * up),
                          motor_down_ratio=down / up if up > 0 else 1.0, **fields)


def sample_parameters(design: Design, spec: MonteCarloSpec, n: int, seed: int) -> dict:
    """Per-flight plant parameters, each an (n, k) array."""
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    s = spec.inertia_spread
    radius = design.vehicle.arm_length if spec.load_radius is None else spec.load_radius
    ang = rng.uniform(0.0, 2.0 * math.pi, n)
    up = rng.uniform(*spec.motor_tau_up, n)
    inertia = np.asarray(spec.base.inertia_scale) * (1.0 + rng.uniform(-s, s, (n, 3)))
    g = np.asarray(spec.base.gyro_noise, dtype=float)
    g_max = float(np.max(g))
    gyro = rng.uniform(0.0, spec.gyro_noise_max_factor * g_max, n)[:, None]
    if g.ndim and g_max > 0:  # per-axis base noise: its ratios kept (a scalar: as drawn)
        gyro = gyro * (g / g_max)
    return {
        "inertia_scale": inertia,
        "motor_tau_up": up[:, None],
        "motor_tau_down": spec.motor_down_ratio * up[:, None],
        "gyro_noise": gyro,
        "att_noise": rng.uniform(0.0, spec.att_noise_max_factor * float(spec.base.att_noise),
                                 n)[:, None],
        "load_mass": np.full((n, 1), spec.load_mass),
        "load_position": np.stack([radius * np.cos(ang), radius * np.sin(ang), np.zeros(n)], -1),
    }


def tuning_setup(spec: MonteCarloSpec) -> TuningSetup:
    """Where the Monte-Carlo's rivals are tuned (equal-effort rule): its base plant and its
    scenario's whole window (with the duration override), or the ideal-plant rule."""
    if spec.rival_tuning == "ideal":
        return ideal_setup()
    sc = get_scenario(spec.scenario)
    if spec.duration is not None:
        sc = replace(sc, duration=spec.duration, metric_window=None)
    return judged_setup(spec.base, sc)


def _compiled(backend: str, controller: str, spec: MonteCarloSpec) -> bool:
    """Whether a job of this controller runs on the compiled kernel."""
    if backend != "compiled":
        return False
    return kernel.supported(controller, spec.base)


def _chunk_job(args) -> dict:
    design, spec, params, controller, seed, idx, compiled, omega = args
    if controller not in NAMES:  # a user law: registered here too (a Dask worker loads it)
        design_law(design)
    n = idx.size
    cfg = replace(spec.base, **{k: v[idx] for k, v in params.items()})
    sc = get_scenario(spec.scenario)
    if spec.duration is not None:
        sc = replace(sc, duration=spec.duration, metric_window=None)
    setup = tuning_setup(spec)
    if compiled:
        res = kernel.simulate_compiled(design, sc, cfg, n=n, seed=seed, check=False,
                                       controller=controller, precision=spec.precision,
                                       rival_omega=omega)
    else:
        ctrl = make_controller(controller, design, n, setup, omega=omega)
        res = simulate(design, sc, ctrl, cfg, n=n, seed=seed, record=False, check=False)
    a = res.acc
    return {
        "idx": idx, "unstable": res.extra["unstable"], "ise": a.ise, "iadu": a.iadu,
        "iadu_applied": a.iadu_applied, "max_error": a.max_error, "peak_torque": a.peak_torque,
        "time_saturated": a.time_saturated, "max_rate": a.max_rate,
    }


class SchedulerError(OSError):
    """A --scheduler address that is malformed, or where no Dask scheduler answers (exit 2)."""


def scheduler_address(text: str) -> str:
    """``text`` as ``scheme://host:port`` (tcp when no scheme is given); SchedulerError naming
    the rule (:data:`SCHEDULER_RULE`) unless it has that form with a port in 1-65535."""
    m = SCHEDULER_FORM.fullmatch(text.strip())
    if not m or not 1 <= int(m.group(3)) <= 65535:
        raise SchedulerError(f"{text!r}: {SCHEDULER_RULE}")
    return f"{m.group(1) or 'tcp'}://{m.group(2)}:{int(m.group(3))}"


def _recv(sock: socket.socket, n: int) -> bytes:
    out = b""
    while len(out) < n:
        chunk = sock.recv(n - len(out))
        if not chunk:
            raise SchedulerError("closed the connection without the greeting a Dask scheduler "
                                 "sends")
        out += chunk
    return out


def probe_scheduler(address: str, timeout: float | None = None) -> None:
    """Refuse (SchedulerError, within ``timeout`` per step) an address where no Dask scheduler
    answers: nothing listening, no answer, or a peer whose first message is not the small
    framed handshake a Dask server sends on every new connection (8-byte length, frame count
    and lengths, a msgpack map naming its Python version).  A tls:// address is only connected
    to (its greeting is encrypted); the client's own timeout covers the rest."""
    timeout = PROBE_TIMEOUT if timeout is None else timeout
    addr = scheduler_address(address)
    scheme, _, rest = addr.partition("://")
    host, _, port = rest.rpartition(":")
    host = host.strip("[]")
    try:
        sock = socket.create_connection((host, int(port)), timeout=timeout)
    except socket.gaierror as exc:
        raise SchedulerError(f"cannot resolve host {host!r} ({exc.strerror})") from None
    except TimeoutError:
        raise SchedulerError(f"no connection within {timeout:g} s") from None
    except OSError as exc:
        raise SchedulerError(f"cannot connect ({exc.strerror or exc}): is `dask scheduler` "
                             "running there?") from None
    with sock:
        if scheme != "tcp":
            return
        try:
            (size,) = struct.unpack("<Q", _recv(sock, 8))
            if not 16 <= size <= 2**16:
                raise SchedulerError(f"not a Dask scheduler (its first message announces "
                                     f"{size} bytes, not a handshake)")
            body = _recv(sock, size)
        except TimeoutError:
            raise SchedulerError(f"something listens there but sent no Dask greeting within "
                                 f"{timeout:g} s (not a Dask scheduler?)") from None
        except OSError as exc:
            if isinstance(exc, SchedulerError):
                raise
            raise SchedulerError(f"connection failed ({exc.strerror or exc})") from None
    (n_frames,) = struct.unpack_from("<Q", body)
    if not 1 <= n_frames <= 16 or 8 * (1 + n_frames) > size:
        raise SchedulerError("not a Dask scheduler (its first message is not framed as Dask "
                             "frames)")
    lengths = struct.unpack_from(f"<{n_frames}Q", body, 8)
    start = 8 * (1 + n_frames)
    try:
        import msgpack

        info = msgpack.unpackb(body[start:start + lengths[0]])
    except Exception:  # noqa: BLE001 - any undecodable bytes: not a Dask peer
        info = None
    if not isinstance(info, dict) or "python" not in info:
        raise SchedulerError("not a Dask scheduler (its greeting is not Dask's handshake)")


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored in the processes started meanwhile (they inherit it): a Ctrl-C then
    reaches only this process, which stops the LocalCluster itself, quietly (one pressed in
    the second or two the cluster takes to start is not seen)."""
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: nothing to change
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int = 1) -> Iterator:
    """A ``dask.distributed.Client``: of the cluster whose scheduler is at ``scheduler``
    (``tcp://host:8786``, started with ``dask scheduler``; :func:`probe_scheduler` first, so
    that a wrong address is a SchedulerError within seconds), else of a LocalCluster of
    ``workers`` single-threaded worker processes on this machine, its scheduler on loopback and
    no dashboard, which ignore SIGINT (a Ctrl-C interrupts this process only); closed (and the
    LocalCluster stopped) on exit."""
    from distributed import Client, LocalCluster

    if scheduler:
        probe_scheduler(scheduler)
        try:
            client = Client(scheduler_address(scheduler), timeout=CONNECT_TIMEOUT)
        except (OSError, ValueError) as exc:
            raise SchedulerError(str(exc)) from None
        try:
            yield client
        finally:
            client.close()
        return
    with _sigint_ignored(), warnings.catch_warnings():
        # its scheduler's HTTP server takes another port when 8787 is taken (another cluster
        # on this machine): nothing the user needs to hear
        warnings.filterwarnings("ignore", message="Port 8787 is already in use")
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None,
                               silence_logs=logging.ERROR)
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


# seconds a Ctrl-C lets the tasks in flight run on before the cluster is stopped
STOP_GRACE = 30.0


def settle(client, futures: list) -> None:  # noqa: ANN001 - a dask Client and its futures
    """After a Ctrl-C: wait (at most :data:`STOP_GRACE`) for the tasks in flight, which the
    workers finish anyway (they ignore SIGINT), then cancel what is left.  Cancelling them
    mid-run instead leaves the client's gather tasks failing with nobody to hear it ("Task
    exception was never retrieved", a traceback each) and the cluster's workers killed with
    their semaphores leaked."""
    from distributed import wait

    with contextlib.suppress(Exception, KeyboardInterrupt):
        wait(futures, timeout=STOP_GRACE)
    client.cancel(futures)


def _dask_map(client, fn, items: list, on_done) -> list:
    """``[fn(x) for x in items]`` on a Dask cluster, in order; ``on_done()`` per result."""
    from distributed import as_completed

    futures = client.map(fn, items, pure=False)
    try:
        for _ in as_completed(futures):
            on_done()
        return client.gather(futures)
    except KeyboardInterrupt:
        settle(client, futures)
        raise
    finally:
        client.cancel(futures)


def run_montecarlo(
    design: Design,
    n: int,
    seed: int,
    out_dir: Path | None = None,
    progress: bool = False,
    spec: MonteCarloSpec | None = None,
    workers: int = 1,
    backend: str = "compiled",
    client=None,  # noqa: ANN001 - a dask.distributed.Client
    drop_diverged: bool = False,
    stem: str = "montecarlo",
) -> dict:
    """Simulate N randomised flights per controller; return (and write) the summary.

    ``backend``: "compiled" (numba kernel where available, see the module docstring) or
    "numpy"; ``workers``: threads (compiled jobs) and processes (numpy jobs); ``client``: a
    ``dask.distributed.Client`` to which every chunk is sent instead (``workers`` unused; same
    result).

    The summary maps controller -> metric -> axis -> {p50, p95, max, worst_flight}; it also
    holds the sampled parameters' ranges.  Raises Unstable if any flight diverged, unless
    ``drop_diverged``: then the summary's ``diverged`` lists each controller's diverged flights
    and the statistics are over its other flights (none left: no statistics).
    Writes ``<stem>.json``, ``<stem>.csv`` and ``<stem>.md`` (``montecarlo.*``) when
    ``out_dir``.
    """
    spec = spec or MonteCarloSpec()
    if n < 1:
        raise ValueError(f"n = {n}: must be >= 1")
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r}: must be one of {', '.join(BACKENDS)}")
    params = sample_parameters(design, spec, n, seed)
    controllers = with_design_law(design, spec.controllers)  # and the design's user law
    setup = tuning_setup(spec)  # the rivals' gains (and a user law's omega by their rule):
    omegas = {c: tuned_omega(design, c, setup) for c in controllers}  # once, before forking
    chunks = [np.arange(i, min(i + CHUNK, n)) for i in range(0, n, CHUNK)]
    seeds = np.random.SeedSequence(seed).spawn(len(chunks) + 1)[1:]
    jobs = [(design, spec, params, c, int(seeds[j].generate_state(1)[0]), idx,
             _compiled(backend, c, spec), omegas[c])
            for c in controllers for j, idx in enumerate(chunks)]
    bar = tqdm(total=len(jobs), desc="monte-carlo", unit="batch", file=sys.stderr,
               disable=not (progress and sys.stderr.isatty()))
    outs: list[dict | None] = [None] * len(jobs)
    slow = [i for i, j in enumerate(jobs) if not j[6]]
    fast = [i for i, j in enumerate(jobs) if j[6]]

    def collect(idx: list[int], mapper) -> None:
        for i, o in zip(idx, mapper(_chunk_job, [jobs[i] for i in idx]), strict=True):
            outs[i] = o
            bar.update(1)

    if client is not None:  # every chunk a task of the Dask cluster, results in job order
        outs = _dask_map(client, _chunk_job, jobs, lambda: bar.update(1))
        slow = fast = []
    # numpy jobs first: fork the process pool before any compiled (threaded) work
    if workers > 1 and len(slow) > 1:
        with mp.get_context("fork").Pool(workers) as pool:
            collect(slow, pool.imap)
    else:
        collect(slow, map)
    if workers > 1 and len(fast) > 1:  # the kernel and the noise draws release the GIL
        with ThreadPoolExecutor(workers) as ex:
            collect(fast, ex.map)
    else:
        collect(fast, map)
    bar.close()
    per: dict[str, dict[str, np.ndarray]] = {}
    bad: dict[str, np.ndarray] = {}
    for c_i, c in enumerate(controllers):
        part = outs[c_i * len(chunks):(c_i + 1) * len(chunks)]
        per[c] = {k: np.concatenate([p[k] for p in part]) for k in part[0] if k not in
                  ("idx", "unstable")}
        bad[c] = np.concatenate([p["idx"][p["unstable"]] for p in part]).astype(int)
    failed = {c: b for c, b in bad.items() if b.size}
    if failed and drop_diverged:
        for c, b in failed.items():
            keep = np.setdiff1d(np.arange(n), b)
            per[c] = {k: v[keep] for k, v in per[c].items()} if keep.size else {}
    elif failed:
        msg = "; ".join(
            f"{c}: {b.size} of {n} flights diverged (beyond {OMEGA_LIMIT:g} rad/s or "
            f"{math.degrees(ERROR_LIMIT):g} deg of error), e.g. flight {b[0]} (largest |body "
            f"rate| {float(per[c]['max_rate'][b[0]]):.3g} rad/s) with "
            + ", ".join(f"{k}={np.round(v[b[0]], 4).tolist()}" for k, v in params.items())
            for c, b in failed.items()
        )
        raise Unstable(f"Monte-Carlo ({spec.scenario}, seed {seed}): {msg}")
    summary = _summarise(per, params, spec, n, seed)
    if drop_diverged:
        summary["diverged"] = {c: bad[c].tolist() for c in controllers}
    if out_dir is not None:
        _write(Path(out_dir), summary, stem)
    return summary


def _summarise(per, params, spec, n, seed) -> dict:
    out: dict = {"n": n, "seed": seed, "scenario": spec.scenario, "controllers": {},
                 "parameters": {k: {"min": np.min(v, axis=0).tolist(),
                                    "max": np.max(v, axis=0).tolist()} for k, v in params.items()},
                 "spec": {k: v for k, v in asdict(spec).items() if k != "base"}}
    for c, m in per.items():
        cm = {}
        for k, v in m.items():
            if v.ndim == 1:
                v = v[:, None]
            if k in ("max_error",):
                v = np.rad2deg(v)
                k = "max_error_deg"
            cm[k] = {
                (AXES[i] if v.shape[1] == 3 else "all"): {
                    "p50": float(np.percentile(v[:, i], 50)),
                    "p95": float(np.percentile(v[:, i], 95)),
                    "max": float(np.max(v[:, i])),
                    "worst_flight": int(np.argmax(v[:, i])),
                } for i in range(v.shape[1])
            }
        out["controllers"][c] = cm
    return out


def _write(out_dir: Path, summary: dict, stem: str = "montecarlo") -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / f"{stem}.json").write_text(json.dumps(summary, indent=1), encoding="utf-8")
    rows = []
    for c, cm in summary["controllers"].items():
        for k, axes in cm.items():
            for ax, st in axes.items():
                rows.append({"controller": c, "metric": k, "axis": ax, **st})
    write_csv(out_dir / f"{stem}.csv", rows)
    lag = [round(1e3 * t, 6) for t in summary["spec"]["motor_tau_up"]]
    preset = summary["spec"].get("preset")
    around = f"the {preset} plant preset's" if preset else "the base plant's"
    lines = [f"### Monte-Carlo: {summary['n']} flights, scenario {summary['scenario']}, "
             f"seed {summary['seed']}", "",
             "Per flight: inertia ×(1 ± 30 %) per axis, motor lag up "
             f"{lag[0]:g}–{lag[1]:g} ms (down {summary['spec']['motor_down_ratio']:g}×), gyro "
             f"and attitude noise 0–2× {around}, 117 g load at arm length in a random "
             "direction.",
             "", "| controller | metric | roll p50 / p95 / max | pitch p50 / p95 / max | "
             "yaw p50 / p95 / max |", "|---|---|---|---|---|"]
    for c, cm in summary["controllers"].items():
        for k in ("ise", "iadu", "iadu_applied", "max_error_deg", "time_saturated"):
            if k not in cm:
                continue
            cells = [" / ".join(f"{cm[k][ax][q]:.3g}" for q in ("p50", "p95", "max"))
                     for ax in AXES]
            lines.append(f"| {label(c)} | {k} | " + " | ".join(cells) + " |")
    gone = {c: b for c, b in summary.get("diverged", {}).items() if b}
    if gone:
        lines += ["", "Diverged (left out of the statistics): " + "; ".join(
            f"{label(c)} {len(b)} of {summary['n']} (flights "
            f"{', '.join(map(str, b[:10]))}{', ...' if len(b) > 10 else ''})"
            for c, b in gone.items()) + "."]
    (out_dir / f"{stem}.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
