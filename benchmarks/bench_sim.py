"""Closed-loop simulation throughput: controller + realistic plant, flight-steps per second.

    python benchmarks/bench_sim.py                 # 1000 flights x 2 s at 1 kHz
    python benchmarks/bench_sim.py --duration 20   # the Monte-Carlo target size (20 M steps)
    python benchmarks/bench_sim.py --repeat 3      # each controller's figure the best of 3
    python benchmarks/bench_sim.py --dask          # Dask LocalCluster, 1 vs 2 workers
    python benchmarks/bench_sim.py --quick         # CI: every section at small sizes
    python benchmarks/bench_sim.py --quick --no-dask   # the same without the Dask scaling
    python benchmarks/bench_sim.py --quick --dask      # and the Dask scaling alone

Ways of running the same closed loop (CTSMBAADC + rigid-body plant with motors, sensors and
noise, 4 integration sub-steps per period):

* plain Python: one flight of the same closed loop in scalar Python, no numpy in the loop
  (:func:`scalar_flight`: the rigid-plant model written out with floats and tuples, the law
  being designer.law's own definition evaluated with Python floats, ``ScalarOps``); checked
  against the numpy path on a noise-free flight (ISE and IADU agree to 1.6e-14) and reported
  per flight-step: the honest naive baseline (the law's options from designer.law's own
  translation, :func:`law_options`; also checked on a design with every option on);
* naive numpy: one flight at a time (batch of 1) through the vectorised numpy code, i.e. numpy's
  per-call overhead on (1, 3) arrays; measured on a few flights;
* vectorised (numpy), 1 core: all N flights in one batch;
* vectorised (numpy), 2 workers: N/2 flights in each of two processes (multiprocessing);
* compiled (numba kernel, designer.sim.kernel), 1 core: serial kernel, CTSMBAADC being the
  generated float32 C step called per flight-step, noise drawn in blocks between kernel calls;
* compiled, 2 threads (groups): ``simulate_compiled(threads=2)``, two groups of the flights
  advanced in two threads (the calling one runs the smaller group, then draws the next noise
  block);
* compiled, 2 threads x chunks: what ``run_montecarlo(workers=2)`` does, two Python threads
  each running the serial kernel on half of the flights (both release the GIL).

Then every controller the simulator flies, each its generated float32 C core (the paper's core
for ctsmbaadc / ctsmbaadc_ff, the law cores of designer.laws for the rivals and PX4's cascade,
designer.sim.cstep): 1 core and 2 threads x chunks each, and the Table II mix (the same number
of flights of every controller, as a Monte-Carlo runs them).  The rivals fly the bandwidths
:data:`BENCH_OMEGA` (of the order the equal-effort rule gives; the cost of a step does not
depend on them: every core is branch-free arithmetic, TC's a fixed 7-step safeguarded Newton root).

Compile time is excluded (one warm-up call; the kernel is cached on disk).

Target (task brief): >= 5 M closed-loop steps/s, i.e. 1000 flights x 20 s x 1 kHz in < 4 s.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import random
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from typing import Any

import numpy as np

from designer.design import default_design
from designer.sim.controllers import CTSMBAADC
from designer.sim.cstep import CONTROLLERS, core
from designer.sim.kernel import simulate_compiled
from designer.sim.plants import Allocation, PlantConfig
from designer.sim.scenarios import stabilisation
from designer.sim.simulate import simulate

# rad/s per axis: the rivals' bandwidths here (the equal-effort rule's on the load scenario,
# rounded; the throughput does not depend on them)
BENCH_OMEGA = {"bssmc": (14.8, 3.8, 6.4), "bssmc_sign": (5.7, 3.9, 6.3), "tc": (1.1, 0.9, 0.9),
               "tc_explicit": (1.1, 0.9, 1.1), "anftsmc": (13.6, 2.4, 24.5)}


def _design(rate: float):
    d = default_design()
    return replace(d, loop=replace(d.loop, rate_hz=rate, dt_min=min(d.loop.dt_min, 0.5 / rate)))


def _run(args: tuple[int, float, float, int, int]) -> float:
    n, duration, rate, substeps, seed = args
    d = _design(rate)
    sc = replace(stabilisation(), duration=duration)
    t0 = time.perf_counter()
    simulate(d, sc, CTSMBAADC(d, n), PlantConfig(substeps=substeps), n=n, seed=seed,
             record=False, check=True)
    return time.perf_counter() - t0


def _run_compiled(args: tuple, controller: str = "ctsmbaadc") -> float:
    n, duration, rate, substeps, seed, threads = args
    d = _design(rate)
    sc = replace(stabilisation(), duration=duration)
    t0 = time.perf_counter()
    omega = BENCH_OMEGA.get(controller)
    simulate_compiled(d, sc, PlantConfig(substeps=substeps), n=n, seed=seed, check=True,
                      threads=threads, controller=controller,
                      rival_omega=None if omega is None else np.array(omega))
    return time.perf_counter() - t0


def _chunks(args: tuple, controller: str = "ctsmbaadc") -> float:
    """What run_montecarlo(workers=2) does: two Python threads each running the serial
    kernel on half of the flights (both release the GIL); wall seconds."""
    n, duration, rate, substeps, seed = args
    half = n // 2
    with ThreadPoolExecutor(2) as ex:
        t0 = time.perf_counter()
        list(ex.map(lambda a: _run_compiled(a, controller),
                    [(half, duration, rate, substeps, seed, 1),
                     (n - half, duration, rate, substeps, seed + 1, 1)]))
        return time.perf_counter() - t0


def every_controller(flights: int, duration: float, rate: float, substeps: int,
                     total: int, repeat: int = 1, controllers: tuple[str, ...] = CONTROLLERS
                     ) -> tuple[dict[str, tuple[float, float]], float]:
    """Each controller of the simulator as its generated f32 C: (seconds on 1 core, seconds
    on 2 threads x chunks) by controller, each the fastest of ``repeat`` runs, printed as a
    table; and the Table II mix's rate on 2 cores (the same flights of every controller)."""
    d = _design(rate)
    out = {}
    print(f"every controller as generated f32 C (designer.sim.cstep), {flights} flights x "
          f"{duration:g} s each (fastest of {repeat}); measured: {', '.join(controllers)}")
    print(f"{'controller':14s} {'C core':22s} {'ns/step 1c':>10s} {'M steps/s 1c':>12s} "
          f"{'M steps/s 2c':>12s}")
    for c in controllers:
        _run_compiled((8, 0.05, rate, substeps, 0, 1), c)  # compile or load the library
        t1 = min(_run_compiled((flights, duration, rate, substeps, 0, 1), c)
                 for _ in range(repeat))
        t2 = min(_chunks((flights, duration, rate, substeps, 0), c) for _ in range(repeat))
        out[c] = (t1, t2)
        lib = core(c, d, "f32").lib.name.removeprefix("lib").removesuffix(".so")
        print(f"{c:14s} {lib + '.c':22s} {t1 / total * 1e9:10.0f} {total / t1 / 1e6:12.3f} "
              f"{total / t2 / 1e6:12.3f}")
    mix = len(out) * total / sum(t2 for _, t2 in out.values())
    print(f"mix of the {len(out)} controllers ({flights} flights each), 2 threads x "
          f"chunks: {mix / 1e6:.3f} M steps/s")
    return out, mix


# ----------------------------------------------------------------------------- plain Python


class ScalarOps:
    """Python-float operations (the math module) for the one definition of the law in
    designer.law: the same core_step / filter_step the C is generated from, numpy-free."""

    name = "python"
    pi = math.pi
    const = staticmethod(float)
    fabs = staticmethod(abs)
    sin, cos, tan = staticmethod(math.sin), staticmethod(math.cos), staticmethod(math.tan)
    asin, atan2, sqrt = staticmethod(math.asin), staticmethod(math.atan2), staticmethod(math.sqrt)
    floor = staticmethod(math.floor)
    fmin, fmax = staticmethod(min), staticmethod(max)

    @staticmethod
    def sign(x: float) -> float:
        return (x > 0.0) - (x < 0.0)

    @staticmethod
    def sig(x: float, a: float) -> float:
        return math.copysign(abs(x) ** float(a), x)

    @staticmethod
    def gt(a: float, b: float) -> float:
        return 1.0 if a > b else 0.0


def law_options(design) -> tuple[tuple[float, float], bool, dict[str, Any]]:
    """(alpha, implicit, core_step's keyword options) of a design, from designer.law's own
    translations of the design (those build_graphs generates the C from): the linear zone, the
    output low-pass, the observer's motor model, the observer as rate source, the D term."""
    from designer import law

    c = design.controller
    return ((c.alpha1, c.alpha2), c.reaching_update == "implicit",
            {"zone": tuple(float(x) for x in c.linear_zone),
             "tau_f": law.output_time_constants(design), "tau_m": law.observer_motor_lag(design),
             "rate_obs": law.rate_from_observer(design), "rate_d": law.rate_d_terms(design)})


def every_option(design):
    """``design`` with every option of the law switched on (a linear zone, output low-passes,
    the observer's motor model, the observer's rate on roll, a D term on roll and pitch): the
    plain Python flight must follow the numpy path there too."""
    c, o = design.controller, design.observer
    return replace(design, observer=replace(o, torque_input="motors"),
                   controller=replace(c, linear_zone=(0.02, 0.2), torque_cutoff=(40.0, 40.0, 8.0),
                                      rate_source=("observer", "gyro", "gyro"),
                                      rate_d=(0.02, 0.02, 0.0)))


def scalar_flight(design, duration: float, substeps: int, seed: int, noise: bool = True,
                  eta0=(20.0, -20.0, 15.0)) -> tuple[float, list[float], list[float]]:
    """One flight of the closed loop in plain scalar Python: no numpy in the loop.

    Plant: the rigid-plant model of designer.sim.plants (X allocation with per-motor clipping,
    first-order motor lag up/down with exact exponential gains, RK4 of J w' = tau - w x J w per
    sub-step, quaternion exponential map and renormalisation, gyro white noise through the
    40 Hz first-order low-pass, attitude jitter and a one-sample delay line), default
    PlantConfig values; law: designer.law's core_step + filter_step + quat_to_euler_trig +
    euler_rates_trig with ScalarOps (what designer.reference.Reference.step does for valid
    inputs: set-point filter on the set-point quaternion's angles, ff_mask 0; its dt, landed
    and status branches, never taken here, are left out).  Noise from Python's random.gauss
    (not numpy's stream).  Returns (seconds, ISE per axis, IADU per axis) on the
    [20, -20, 15] deg stabilisation."""
    from designer import law
    from designer.backend import wrap

    B = ScalarOps
    cfg = PlantConfig(substeps=substeps)
    v = design.vehicle
    alloc = Allocation.of(design)
    Binv = [[float(x) for x in row] for row in alloc.B_inv]
    Bm = [[float(x) for x in row] for row in alloc.B]
    J = [float(x) for x in v.inertia]
    jinv = [1.0 / x for x in J]
    gc = [(J[1] - J[2]) / J[0], (J[2] - J[0]) / J[1], (J[0] - J[1]) / J[2]]
    h = design.dt
    hs = h / substeps
    k_up = -math.expm1(-hs / cfg.motor_tau_up)
    k_down = -math.expm1(-hs / cfg.motor_tau_down)
    tmax_m = v.max_motor_thrust
    hover = v.mass * 9.81
    g_sig = cfg.gyro_noise if noise else 0.0
    a_sig = cfg.att_noise if noise else 0.0
    galpha = 1.0 - math.exp(-2.0 * math.pi * cfg.gyro_cutoff_hz * h)
    names = [name for name, _, _ in law.PARAMS.blocks]
    sizes = [n for _, n, _ in law.PARAMS.blocks]
    pv = law.params_vector(design)
    raw, i0 = {}, 0
    for name, n in zip(names, sizes, strict=True):
        raw[name] = pv[i0:i0 + n]
        i0 += n
    p = law.derive(B, raw)
    alpha, implicit, options = law_options(design)
    rng = random.Random(seed)
    gauss = rng.gauss

    def qmul(a, b):
        aw, ax, ay, az = a
        bw, bx, by, bz = b
        return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)

    def qexp(vx, vy, vz):
        ang = math.sqrt(vx * vx + vy * vy + vz * vz)
        half = 0.5 * ang
        k = 0.5 - ang * ang / 48.0 if ang < 1e-4 else math.sin(half) / ang
        return (math.cos(half), k * vx, k * vy, k * vz)

    def euler_q(r, pch, y):
        cr, sr = math.cos(0.5 * r), math.sin(0.5 * r)
        cp, sp = math.cos(0.5 * pch), math.sin(0.5 * pch)
        cy, sy = math.cos(0.5 * y), math.sin(0.5 * y)
        return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)

    def wdot(w, tj):
        return (tj[0] + gc[0] * w[1] * w[2], tj[1] + gc[1] * w[0] * w[2],
                tj[2] + gc[2] * w[0] * w[1])

    def thrusts(tx, ty, tz):
        c = (hover, tx, ty, tz)
        return [min(max(sum(Binv[m][j] * c[j] for j in range(4)), 0.0), tmax_m)
                for m in range(4)]

    q = euler_q(*(math.radians(x) for x in eta0))
    w = (0.0, 0.0, 0.0)
    thrust = thrusts(0.0, 0.0, 0.0)
    gyro = list(w)
    att_line = []
    x = None
    target = (0.0, 0.0, 0.0)  # the set-point quaternion's angles (identity)
    ise, iadu, u_prev = [0.0] * 3, [0.0] * 3, None
    K = int(round(duration * design.loop.rate_hz))
    t0 = time.perf_counter()
    for _ in range(K):
        # sensors
        g = [w[i] + g_sig * gauss(0.0, 1.0) for i in range(3)] if g_sig else list(w)
        gyro = [gyro[i] + galpha * (g[i] - gyro[i]) for i in range(3)]
        qm = q
        if a_sig:
            qm = qmul(q, qexp(a_sig * gauss(0.0, 1.0), a_sig * gauss(0.0, 1.0),
                              a_sig * gauss(0.0, 1.0)))
        att_line.append(qm)
        qm = att_line.pop(0) if len(att_line) > 1 else att_line[0]
        # the law
        eta, trig = law.quat_to_euler_trig(B, list(qm))
        eta_dot = law.euler_rates_trig(B, trig, gyro)
        if x is None:
            x = law.init_state(B, eta, eta_dot)
        fx, (ref, rate, acc) = law.filter_step(B, x, list(target), h, p)
        nxt, out = law.core_step(B, x, eta, eta_dot, ref, rate, acc, h, p, alpha, implicit,
                                 **options)
        nxt.update(fx)
        x = nxt
        u = out["torque"]
        # metrics on the true attitude (the scenario's raw reference: 0)
        w_, x_, y_, z_ = q
        true = (math.atan2(2 * (w_ * x_ + y_ * z_), 1 - 2 * (x_ * x_ + y_ * y_)),
                math.asin(min(max(2 * (w_ * y_ - z_ * x_), -1.0), 1.0)),
                math.atan2(2 * (w_ * z_ + x_ * y_), 1 - 2 * (y_ * y_ + z_ * z_)))
        for i in range(3):
            e = wrap(B, true[i])
            ise[i] += e * e * h
            if u_prev is not None:
                iadu[i] += abs(u[i] - u_prev[i])
        u_prev = u
        # plant: hold the torque for one period
        cmd = thrusts(*u)
        for _s in range(substeps):
            thrust = [th + (k_up if c > th else k_down) * (c - th)
                      for th, c in zip(thrust, cmd, strict=True)]
            tj = [sum(Bm[r][m] * thrust[m] for m in range(4)) * jinv[r - 1] for r in (1, 2, 3)]
            a1 = wdot(w, tj)
            a2 = wdot([w[i] + 0.5 * hs * a1[i] for i in range(3)], tj)
            a3 = wdot([w[i] + 0.5 * hs * a2[i] for i in range(3)], tj)
            a4 = wdot([w[i] + hs * a3[i] for i in range(3)], tj)
            wn = tuple(w[i] + hs / 6.0 * (a1[i] + 2 * a2[i] + 2 * a3[i] + a4[i])
                       for i in range(3))
            q = qmul(q, qexp(*(0.5 * hs * (w[i] + wn[i]) for i in range(3))))
            w = wn
        nq = math.sqrt(sum(c * c for c in q))
        q = tuple(c / nq for c in q)
    return time.perf_counter() - t0, ise, iadu


def scalar_agreement(rate: float, substeps: int, duration: float = 2.0,
                     options: bool = False) -> float:
    """Largest relative difference of ISE and IADU between :func:`scalar_flight` and the
    numpy path (simulate + the numpy oracle) on one noise-free flight (``options``: of
    :func:`every_option`'s design)."""
    d = every_option(_design(rate)) if options else _design(rate)
    _, ise, iadu = scalar_flight(d, duration, substeps, 0, noise=False)
    sc = replace(stabilisation(), duration=duration)
    res = simulate(d, sc, CTSMBAADC(d, 1), PlantConfig(substeps=substeps, gyro_noise=0.0,
                                                       att_noise=0.0), n=1, seed=0)
    a, b = np.r_[ise, iadu], np.r_[res.acc.ise[0], res.acc.iadu[0]]
    return float(np.max(np.abs(a - b) / np.abs(b)))


def _import_tune() -> None:
    import designer.analysis  # noqa: F401
    import designer.tune  # noqa: F401


def dask_scaling(flights: int, candidates: int, quick: bool = False) -> None:
    """Wall time on a LocalCluster of 1 and of 2 worker processes (cluster start and the
    workers' first use excluded: one warm-up task each): a Monte-Carlo (load scenario,
    CTSMBAADC on the rigid plant, chunks of 250 flights) and a `designer tune` search of
    ``candidates`` candidates (SIH preset, batches of 4); results must be equal.
    ``quick``: 0.5 s flights (hovers 8 s), 2 flights per scenario and one hover seed per
    candidate, no warm-up search (only the imports: the tune times then include each worker's
    first evaluation)."""
    from designer.sim.montecarlo import MonteCarloSpec, dask_client, run_montecarlo
    from designer.tune import TuneSpec, run_tune

    d = default_design()
    duration = 0.5 if quick else None
    spec = MonteCarloSpec(scenario="load", controllers=("ctsmbaadc",), duration=duration)
    tspec = TuneSpec(plant="sih", budget=candidates, batch=4, flights=2 if quick else 32,
                     seed=0, duration=duration, hover_seeds=1 if quick else 3)
    times: dict[int, tuple[float, float]] = {}
    results = {}
    for k in (1, 2):
        with dask_client(workers=k) as client:
            run_montecarlo(d, 8, 0, spec=replace(spec, duration=0.5), client=client)
            if quick:  # every worker imports what a search needs
                client.run(_import_tune)
            else:  # warm every worker
                run_tune(d, replace(tspec, budget=k, batch=k), client=client)
            t0 = time.perf_counter()
            mc = run_montecarlo(d, flights, 0, spec=spec, client=client)
            t1 = time.perf_counter()
            tr = run_tune(d, tspec, client=client)
            t2 = time.perf_counter()
        times[k] = (t1 - t0, t2 - t1)
        results[k] = (mc, [c.params for c in tr.candidates], [c.score for c in tr.candidates])
    assert results[1] == results[2], "the result depends on the number of workers"
    plural = "s" if candidates > 1 else ""
    for i, what in enumerate((f"Monte-Carlo, {flights} flights x {duration or 35:g} s (load)",
                              f"tune, {candidates} candidate{plural} (SIH preset)")):
        t1, t2 = times[1][i], times[2][i]
        print(f"Dask LocalCluster, {what}: 1 worker {t1:.1f} s, 2 workers {t2:.1f} s, "
              f"speed-up {t1 / t2:.2f}x (same result)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=2.0, help="s of flight")
    ap.add_argument("--rate", type=float, default=1000.0, help="controller rate, Hz")
    ap.add_argument("--substeps", type=int, default=4)
    ap.add_argument("--naive-flights", type=int, default=3)
    ap.add_argument("--controllers", default=",".join(CONTROLLERS),
                    help="the controllers of the every-controller section (default: all, "
                    "the Table II mix)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="runs of each controller's measurement, the fastest kept (a shared "
                    "machine: other processes only slow a run down)")
    ap.add_argument("--dask", action="store_true",
                    help="only the Dask scaling: LocalCluster of 1 vs 2 workers")
    ap.add_argument("--no-dask", action="store_true",
                    help="every section but the Dask scaling")
    ap.add_argument("--dask-flights", type=int, default=2000)
    ap.add_argument("--dask-candidates", type=int, default=16)
    ap.add_argument("--quick", action="store_true",
                    help="CI: every section at small sizes (16 flights x 0.2 s, one naive flight), "
                    "then the Dask scaling (16 flights x 0.5 s, one candidate, no warm-up search)")
    a = ap.parse_args()
    if a.dask and a.no_dask:
        ap.error("--dask and --no-dask exclude each other")
    chosen = tuple(c.strip() for c in a.controllers.split(",") if c.strip())
    if not chosen or any(c not in CONTROLLERS for c in chosen):
        ap.error(f"--controllers: a comma-separated subset of {','.join(CONTROLLERS)}")
    if a.quick:
        a.flights, a.duration, a.naive_flights = 16, 0.2, 1
        a.dask_flights, a.dask_candidates = 16, 1
    if a.dask:
        dask_scaling(a.dask_flights, a.dask_candidates, quick=a.quick)
        return
    steps = int(round(a.duration * a.rate))
    total = a.flights * steps
    print(f"closed loop: CTSMBAADC + rigid plant, {a.rate:g} Hz, {a.substeps} sub-steps, "
          f"{a.flights} flights x {a.duration:g} s = {total / 1e6:.2f} M flight-steps")

    d = _design(a.rate)
    t_py = sum(scalar_flight(d, a.duration, a.substeps, i)[0] for i in range(a.naive_flights))
    python = a.naive_flights * steps / t_py
    agree = scalar_agreement(a.rate, a.substeps, min(a.duration, 2.0))
    agree_opts = scalar_agreement(a.rate, a.substeps, min(a.duration, 2.0), options=True)
    t_naive = sum(_run((1, a.duration, a.rate, a.substeps, i)) for i in range(a.naive_flights))
    naive = a.naive_flights * steps / t_naive
    print(f"plain Python, one flight: {1e6 / python:.1f} us per flight-step; naive numpy (one "
          f"flight per batch): {1e6 / naive:.1f} us, {python / naive:.1f}x slower than plain "
          f"Python; plain Python vs the numpy path, noise-free flight: ISE/IADU within "
          f"{agree:.1e} relative ({agree_opts:.1e} with every option of the law on)")
    t1 = _run((a.flights, a.duration, a.rate, a.substeps, 0))
    one = total / t1
    half = a.flights // 2
    ctx = mp.get_context("fork")
    with ctx.Pool(2) as pool:
        t0 = time.perf_counter()
        pool.map(_run, [(half, a.duration, a.rate, a.substeps, 0),
                        (a.flights - half, a.duration, a.rate, a.substeps, 1)])
        t2 = time.perf_counter() - t0
    _run_compiled((8, 0.05, a.rate, a.substeps, 0, 2))  # compile or load the cache
    _run_compiled((8, 0.05, a.rate, a.substeps, 0, 1))
    tc1 = _run_compiled((a.flights, a.duration, a.rate, a.substeps, 0, 1))
    tc2 = _run_compiled((a.flights, a.duration, a.rate, a.substeps, 0, 2))
    tct = _chunks((a.flights, a.duration, a.rate, a.substeps, 0))
    # PX4's cascade: the same kernel and plant, its generated law core
    _run_compiled((8, 0.05, a.rate, a.substeps, 0, 1), "px4")
    tpx = _run_compiled((a.flights, a.duration, a.rate, a.substeps, 0, 1), "px4")
    print(f"kernel, 1 core: CTSMBAADC (the generated f32 C step, called per flight-step) "
          f"{tc1 / total * 1e9:.0f} ns per flight-step, PX4 cascade (its generated f32 C "
          f"too) {tpx / total * 1e9:.0f} ns")
    rows = [
        ("vectorised numpy, 1 core", t1), ("vectorised numpy, 2 workers", t2),
        ("compiled, 1 core", tc1), ("compiled, 2 threads (groups)", tc2),
        ("compiled, 2 threads x chunks", tct),
    ]
    print(f"{'mode':30s} {'time (s)':>9s} {'M steps/s':>10s} {'vs python':>9s} "
          f"{'vs naive':>9s} {'vs numpy 1c':>11s}")
    print(f"{'plain Python (1 flight)':30s} {total / python:9.2f} {python / 1e6:10.4f} "
          f"{1.0:9.1f} {python / naive:9.1f} {python / one:11.4f}  (extrapolated from "
          f"{a.naive_flights} flights)")
    print(f"{'naive numpy (1 flight/batch)':30s} {total / naive:9.2f} {naive / 1e6:10.4f} "
          f"{naive / python:9.2f} {1.0:9.1f} {naive / one:11.4f}  (extrapolated)")
    for name, t in rows:
        r = total / t
        print(f"{name:30s} {t:9.2f} {r / 1e6:10.3f} {r / python:9.0f} {r / naive:9.0f} "
              f"{r / one:11.2f}")
    each, mix = every_controller(a.flights, a.duration, a.rate, a.substeps, total,
                                 max(1, a.repeat), chosen)
    best = total / min(t for _, t in rows)
    target = 5e6
    rate2 = {c: total / t2 for c, (_, t2) in each.items()}
    below = [f"{c} {r / 1e6:.2f} M" for c, r in rate2.items() if r < target]
    met = best >= target and not below
    which = "every controller" if chosen == CONTROLLERS else ", ".join(chosen)
    print(f"target 5 M steps/s: {'met' if met else 'NOT met'} with {which} as "
          f"generated C on 2 cores ({len(rate2) - len(below)} of {len(rate2)} at >= 5 M steps/s"
          f"{'; below: ' + ', '.join(below) if below else ''}; their mix "
          f"{mix / 1e6:.2f} M steps/s; CTSMBAADC best {best / 1e6:.2f} M steps/s = "
          f"{best / target:.0%} of target, 1000 x 20 s x 1 kHz in {20e6 / best:.1f} s)")
    if a.quick and not a.no_dask:
        dask_scaling(a.dask_flights, a.dask_candidates, quick=True)


if __name__ == "__main__":
    main()
