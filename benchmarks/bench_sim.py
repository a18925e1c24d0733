"""Closed-loop simulation throughput: controller + realistic plant, flight-steps per second.

    python benchmarks/bench_sim.py                 # 1000 flights x 2 s at 1 kHz
    python benchmarks/bench_sim.py --duration 20   # the Monte-Carlo target size (20 M steps)

Ways of running the same closed loop (CTSMBAADC + rigid-body plant with motors, sensors and
noise, 4 integration sub-steps per period):

* naive: one flight at a time (batch of 1), i.e. a per-step Python loop over single flights;
  measured on a few flights and reported per flight-step;
* vectorised (numpy), 1 core: all N flights in one batch;
* vectorised (numpy), 2 workers: N/2 flights in each of two processes (multiprocessing);
* compiled (numba kernel, designer.sim.kernel), 1 core: serial kernel, CTSMBAADC being the
  generated float32 C step called per flight-step, noise drawn in blocks between kernel calls;
* compiled, 2 threads (groups): ``simulate_compiled(threads=2)``, two groups of the flights
  advanced in two threads (the calling one runs the smaller group, then draws the next noise
  block);
* compiled, 2 threads x chunks: what ``run_montecarlo(workers=2)`` does, two Python threads
  each running the serial kernel on half of the flights (both release the GIL).

Compile time is excluded (one warm-up call; the kernel is cached on disk).

Target (task brief): >= 5 M closed-loop steps/s, i.e. 1000 flights x 20 s x 1 kHz in < 4 s.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

from designer.design import default_design
from designer.sim.controllers import CTSMBAADC
from designer.sim.kernel import simulate_compiled
from designer.sim.plants import PlantConfig
from designer.sim.scenarios import stabilisation
from designer.sim.simulate import simulate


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
    simulate_compiled(d, sc, PlantConfig(substeps=substeps), n=n, seed=seed, check=True,
                      threads=threads, controller=controller)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=2.0, help="s of flight")
    ap.add_argument("--rate", type=float, default=1000.0, help="controller rate, Hz")
    ap.add_argument("--substeps", type=int, default=4)
    ap.add_argument("--naive-flights", type=int, default=3)
    a = ap.parse_args()
    steps = int(round(a.duration * a.rate))
    total = a.flights * steps
    print(f"closed loop: CTSMBAADC + rigid plant, {a.rate:g} Hz, {a.substeps} sub-steps, "
          f"{a.flights} flights x {a.duration:g} s = {total / 1e6:.2f} M flight-steps")

    t_naive = sum(_run((1, a.duration, a.rate, a.substeps, i)) for i in range(a.naive_flights))
    naive = a.naive_flights * steps / t_naive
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
    with ThreadPoolExecutor(2) as ex:
        t0 = time.perf_counter()
        list(ex.map(_run_compiled, [(half, a.duration, a.rate, a.substeps, 0, 1),
                                    (a.flights - half, a.duration, a.rate, a.substeps, 1, 1)]))
        tct = time.perf_counter() - t0
    # the generated C step's share: the same kernel and plant with PX4's cascade (no C call)
    _run_compiled((8, 0.05, a.rate, a.substeps, 0, 1), "px4")
    tpx = _run_compiled((a.flights, a.duration, a.rate, a.substeps, 0, 1), "px4")
    print(f"kernel, 1 core: CTSMBAADC (the generated f32 C step, called per flight-step) "
          f"{tc1 / total * 1e9:.0f} ns per flight-step, PX4 cascade (numba) "
          f"{tpx / total * 1e9:.0f} ns")
    rows = [
        ("vectorised numpy, 1 core", t1), ("vectorised numpy, 2 workers", t2),
        ("compiled, 1 core", tc1), ("compiled, 2 threads (groups)", tc2),
        ("compiled, 2 threads x chunks", tct),
    ]
    print(f"{'mode':30s} {'time (s)':>9s} {'M steps/s':>10s} {'vs naive':>9s} "
          f"{'vs numpy 1c':>11s}")
    print(f"{'naive (1 flight per batch)':30s} {total / naive:9.2f} {naive / 1e6:10.4f} "
          f"{1.0:9.1f} {naive / one:11.4f}  (extrapolated from {a.naive_flights} flights)")
    for name, t in rows:
        r = total / t
        print(f"{name:30s} {t:9.2f} {r / 1e6:10.3f} {r / naive:9.0f} {r / one:11.2f}")
    best = total / min(t for _, t in rows)
    target = 5e6
    print(f"target 5 M steps/s: {'met' if best >= target else 'NOT met'} "
          f"(best {best / 1e6:.2f} M steps/s = {best / target:.0%} of target; "
          f"1000 x 20 s x 1 kHz would take {20e6 / best:.1f} s)")


if __name__ == "__main__":
    main()
