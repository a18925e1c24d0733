"""Every script under benchmarks/ runs to its end in its quick mode, so a benchmark that rots
(an import moved, a constant renamed) fails here instead of the next time someone measures.

Each runs as ``python benchmarks/<script> --quick`` in a process of its own, in a temporary
directory with an empty ``DESIGNER_CACHE``; the test asserts its exit status and that every
section printed its heading or a figure line.  The figures themselves are not judged (no
timing is asserted).  bench_sim.py runs as two cases, ``--quick --no-dask`` and
``--quick --dask`` (together its ``--quick``), so that its Dask scaling, most of its time, runs
beside the other sections rather than after them.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from designer import target

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"
TIMEOUT_S = 600  # a hung script fails instead of blocking the run

# case (the script, unless ARGS says otherwise) -> what each of its sections prints (regular
# expressions, multi-line mode)
SECTIONS: dict[str, tuple[str, ...]] = {
    "bench_c_loop.py": (
        r"^C in the loop: generated step",
        r"^f32, 1 process +\d+\.\d+ +\d+\.\d+",
        r"^f32, 2 processes +\d+\.\d+",
        r"^f64, 1 process +\d+\.\d+",
        r"^f64, 2 processes +\d+\.\d+",
    ),
    "bench_codegen.py": (
        r"^designer generate, .* \d+\.\d+ s",
        r"^designer verify -n \d+, cold .* \d+\.\d+ s",
        r"^designer verify -n \d+, warm +\d+\.\d+ s",
    ),
    "bench_sim.py": (
        r"^closed loop: CTSMBAADC \+ rigid plant",
        r"^plain Python, one flight: \d+\.\d us per flight-step.*every option of the law on",
        r"^kernel, 1 core: CTSMBAADC .* \d+ ns per flight-step",
        r"^vectorised numpy, 1 core +\d+\.\d+",
        r"^vectorised numpy, 2 workers +\d+\.\d+",
        r"^compiled, 2 threads x chunks +\d+\.\d+",
        r"^target 5 M steps/s: (met|NOT met)",
    ),
    "bench_sim.py-dask": (
        r"^Dask LocalCluster, Monte-Carlo, .* 1 worker \d+\.\d s, 2 workers \d+\.\d s",
        r"^Dask LocalCluster, tune, .* 1 worker \d+\.\d s, 2 workers \d+\.\d s",
    ),
    "bench_target.py": (
        r"^calibration \(-icount shift=0",
        r"^m4f +-O2 +exact +\d+\.\d +\d+ +\d+ +\d+\.\d +\d+\.\d+$",
        r"^m4f +-O2 +fast +\d+\.\d +\d+ +\d+ +\d+\.\d +\d+\.\d$",  # PX4 flags, the 3 inputs
        r"^M4F cycles per step",
        r"^fast +\d+\.\d +\d+\.\d +\d+\.\d +\d+/\d+ +\d+ +\d+ +\d+\.\d+$",
        r"^ +fast: \d+ = \w+ \d+",
        r"^newlib cost per call",
        r"^powf +\d+ +\d+\.\d",
        r"^ +m4f: calls above ~\d+ instructions per step",
    ),
    "load_variant_search.py": (
        r"^paper's law: ISE \d",
        r"^PX4 cascade: ISE \d",
        r"^yaw bound: torque TV <= .* ISE >= \d",
        r"^\d+ candidates in \d+ s",
        r"^yaw trade-off from the result",
        r"^finalists \(selection",
        r"^best: candidate \d+ -> ",
    ),
    "sweep_tc_gains.py": (
        r"^TC gain sensitivity, load scenario",
        r"^\| tc \| nominal \| \d",
        r"^\| tc \| c4 \(k4\) x2 \| \d",
        r"^\| tc_explicit \| nominal \| \d",
    ),
}
HOST_COUNTS = r"^host +-O2 +fast +\d+\.\d"  # bench_target, with valgrind
# the script and its options of a case other than "<case> --quick": bench_sim's --quick in two
ARGS = {"bench_sim.py": ("bench_sim.py", "--quick", "--no-dask"),
        "bench_sim.py-dask": ("bench_sim.py", "--quick", "--dask")}


def args(case: str) -> tuple[str, ...]:
    return ARGS.get(case, (case, "--quick"))


def test_every_script_is_run():
    """A new script under benchmarks/ gets its quick run here too."""
    assert sorted(p.name for p in BENCH.glob("*.py")) == sorted({args(c)[0] for c in SECTIONS})


def _missing(script: str) -> str | None:
    """Why ``script`` cannot run here (a tool it needs is not installed), or None."""
    if shutil.which("gcc") is None:
        return "gcc not installed (every benchmark compiles the generated C)"
    if script == "bench_target.py":
        why = target.missing_tools()
        if why is not None:
            return f"bench_target needs the Cortex-M tool chain and QEMU: {why}"
    return None


@pytest.mark.parametrize("case", sorted(SECTIONS))
def test_benchmark_runs_in_quick_mode(case, tmp_path):
    script, *options = args(case)
    why = _missing(script)
    if why is not None:
        pytest.skip(why)
    env = {**os.environ, "DESIGNER_CACHE": str(tmp_path / "cache"), "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, str(BENCH / script), *options], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=TIMEOUT_S)
    tail = f"\n--- stdout ---\n{proc.stdout[-3000:]}\n--- stderr ---\n{proc.stderr[-3000:]}"
    run = f"benchmarks/{script} {' '.join(options)}"
    assert proc.returncode == 0, f"{run} exited {proc.returncode}{tail}"
    wanted = SECTIONS[case]
    if script == "bench_target.py" and shutil.which("valgrind") is not None:
        wanted = (*wanted, HOST_COUNTS)
    absent = [p for p in wanted if not re.search(p, proc.stdout, flags=re.M)]
    assert not absent, f"{run} printed no line matching {absent}{tail}"
