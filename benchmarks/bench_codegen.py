"""Benchmark of the C back-end: the generate/verify wall time and instructions per ``P_step``.

    python benchmarks/bench_codegen.py [--quick] [--runs N] [--steps N] [--cases N] [--opt -O2]

Wall time of the commands as a user runs them (``python -m designer.cli``, a new process each,
on the built-in design, in a private cache folder):

* ``designer generate`` cold (nothing cached: the checks run) and from the check cache;
* ``designer verify`` cold (an empty cache: every distinct core compiled) and warm (the
  compiled cores from the cache), medians of ``--runs`` runs, with the warm/cold ratio.

Then the back-end's parts in this process (render, write, compile, verify) and the
instructions per step from valgrind callgrind on the host: a small C driver runs ``P_step`` N
times and 0 times on the same pre-computed inputs; (Ir(N) - Ir(0)) / N is the cost of one step
including libm (powf, atan2f, ...).  ``--quick``: one run of each command, ``generate`` once
with the checks of the cache folder in use (``$DESIGNER_CACHE``: CI's is warm), no
in-process part and no callgrind (seconds in all).  Prints figures; exits 1 only if a
command fails.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from designer.build import STRICT_CFLAGS, compile_shared
from designer.cache import cache_dir
from designer.codegen.c_core import PRECISIONS, render_c
from designer.codegen.config import CConfig
from designer.codegen.output import write_tree
from designer.design import default_design
from designer.verify import verify

DRIVER = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include "{P}.h"

#define NIN 64

int main(int argc, char **argv)
{{
    long n = argc > 1 ? atol(argv[1]) : 0;
    long k;
    int i, status = 0;
    unsigned s = 12345u;
    {P}_params p;
    {P}_ctx c;
    static {P}_input in[NIN]; /* zero: no optional input */
    {P}_output out;
    {P}_real acc = 0;
    for (i = 0; i < NIN; ++i) {{ /* varied inputs: no constant folding, all branches */
        int j;
        double nq = 0.0, nsp = 0.0;
        for (j = 0; j < 4; ++j) {{
            s = s * 1664525u + 1013904223u;
            in[i].q[j] = ({P}_real)((double)(s >> 8) / 16777216.0 - 0.5);
            in[i].q_sp[j] = in[i].q[j] + ({P}_real)0.05;
            nq += (double)in[i].q[j] * (double)in[i].q[j];
            nsp += (double)in[i].q_sp[j] * (double)in[i].q_sp[j];
        }}
        for (j = 0; j < 4; ++j) {{ /* unit quaternions: not refused as EQUAT */
            in[i].q[j] = ({P}_real)((double)in[i].q[j] / sqrt(nq));
            in[i].q_sp[j] = ({P}_real)((double)in[i].q_sp[j] / sqrt(nsp));
        }}
        for (j = 0; j < 3; ++j) {{
            s = s * 1664525u + 1013904223u;
            in[i].omega[j] = ({P}_real)((double)(s >> 8) / 16777216.0 - 0.5);
        }}
        in[i].dt = ({P}_real)0.0025;
        in[i].landed = 0;
    }}
    {P}_params_default(&p);
    if ({P}_init(&c, &p) != 0) return 2;
    for (k = 0; k < n; ++k) {{
        status |= {P}_step(&c, &in[k % NIN], &out);
        acc += out.torque[0];
    }}
    printf("%d %g\n", status, (double)acc);
    return 0;
}}
"""


def callgrind_ir(exe: Path, n: int, work: Path) -> int:
    """Total instructions (Ir) of one run of ``exe n`` under callgrind."""
    out = work / f"cg.{exe.name}.{n}"
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", str(exe),
                    str(n)], check=True, capture_output=True)
    m = re.search(r"^(?:summary|totals):\s+(\d+)", out.read_text(), flags=re.M)
    if m is None:
        raise RuntimeError(f"no instruction total in {out}")
    return int(m.group(1))


def instructions_per_step(gen: Path, precision: str, opt: str, steps: int, work: Path,
                          extra: tuple[str, ...] = ()) -> float:
    cfg = CConfig(precision)  # type: ignore[arg-type]
    src = gen / "c" / f"{cfg.basename}.c"
    drv = work / f"driver_{precision}.c"
    drv.write_text(DRIVER.format(P=cfg.basename))
    exe = work / f"bench_{precision}"
    subprocess.run(["gcc", *STRICT_CFLAGS, opt, *extra, "-I", str(src.parent), str(src), str(drv),
                    "-o", str(exe), "-lm"], check=True)
    return (callgrind_ir(exe, steps, work) - callgrind_ir(exe, 0, work)) / steps


VERIFY_TARGET_S = 3.0  # issue 20: `designer verify` warm on the built-in design


def run_cli(args: list[str], cache: Path) -> float:
    """Wall time (s) of ``designer ARGS`` in a new process with ``DESIGNER_CACHE=cache``."""
    env = {**os.environ, "DESIGNER_CACHE": str(cache)}
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "designer.cli", *args], env=env,
                          capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"designer {' '.join(args)} exited {proc.returncode}:\n"
                           f"{proc.stdout[-2000:]}{proc.stderr[-2000:]}")
    return wall


def _entries(folder: Path) -> set[str]:
    return {p.name for p in folder.glob("*.json")} if folder.is_dir() else set()


def command_times(work: Path, runs: int, cases: int, check_cache: Path | None) -> None:
    """Print generate (cold, from the check cache) and verify (cold, warm) wall times.

    ``check_cache``: the cache folder ``generate`` reads (its checks there are used as they
    are: one generate only); None: a private one, measured empty first."""
    gen = work / "cli"
    cache = check_cache or work / "cache"
    med = statistics.median
    before = _entries(cache / "checks")
    t_first = run_cli(["generate", "-o", str(gen / "0")], cache)
    cached = not (_entries(cache / "checks") - before)  # no new entry: the checks were read
    where = "" if check_cache is None else f"  ({cache})"
    _line(f"designer generate, {'from the check cache' if cached else 'nothing cached'}",
          [t_first], where)
    t_gen = [run_cli(["generate", "-o", str(gen / f"{k + 1}")], cache)
             for k in range(runs if check_cache is None else 0)]
    if t_gen:
        _line("designer generate, from the check cache", t_gen)
    verify_args = ["verify", str(gen / "0"), "-n", str(cases)]
    # a new empty cache for each cold run (verify reads no check), the last one then warm
    cold = [run_cli(verify_args, work / f"verify-cache{k}") for k in range(runs)]
    warm = [run_cli(verify_args, work / f"verify-cache{runs - 1}") for _ in range(runs)]
    _line(f"designer verify -n {cases}, cold (empty cache)", cold)
    met = "met" if med(warm) <= VERIFY_TARGET_S else "NOT met"
    _line(f"designer verify -n {cases}, warm", warm,
          f"  (target <= {VERIFY_TARGET_S:g} s: {met})")
    print(f"verify warm / cold: {med(warm) / med(cold):.2f}; median of {runs} run(s) each, "
          "one process per run (Python start and imports included)")


def _line(label: str, times: list[float], tail: str = "") -> None:
    each = "" if len(times) == 1 else "  (" + ", ".join(f"{t:.2f}" for t in times) + ")"
    print(f"{label:<44} {statistics.median(times):7.2f} s{each}{tail}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="one run of each command; no in-process part, no callgrind")
    ap.add_argument("--runs", type=int, default=5, help="runs per command (median)")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--cases", type=int, default=10000)
    ap.add_argument("--opt", default="-O2")
    args = ap.parse_args(argv)
    design = default_design()
    with tempfile.TemporaryDirectory(prefix="designer-bench-") as tmp:
        work = Path(tmp)
        check_cache = cache_dir() if args.quick else None  # quick: the checks as cached
        os.environ["DESIGNER_CACHE"] = str(work / "cache-in-process")
        try:
            command_times(work, 1 if args.quick else max(1, args.runs), args.cases,
                          check_cache)
        except RuntimeError as exc:
            print(exc, file=sys.stderr)
            return 1
        if args.quick:
            return 0
        t0 = time.perf_counter()
        files = render_c(design)
        t1 = time.perf_counter()
        write_tree(files, work / "gen")
        t2 = time.perf_counter()
        for p in PRECISIONS:
            compile_shared(work / "gen" / "c" / f"ctsm_{p}.c", work / f"lib{p}.so", args.opt)
        t3 = time.perf_counter()
        report = verify(design, work / "gen", n=args.cases)
        t4 = time.perf_counter()
        verify(design, work / "gen", n=args.cases)
        t5 = time.perf_counter()
        print("in this process:")
        print(f"render C (both precisions)   {t1 - t0:8.3f} s")
        print(f"write tree                   {t2 - t1:8.3f} s")
        print(f"compile f32 + f64 ({args.opt})     {t3 - t2:8.3f} s")
        print(f"verify ({args.cases} cases, compiling) {t4 - t3:8.3f} s  "
              f"({'PASSED' if report.ok else 'FAILED'})")
        print(f"verify again (cores cached)  {t5 - t4:8.3f} s")
        print(f"total                        {t5 - t0:8.3f} s")
        for c in report.comparisons:
            print(f"  {c.precision} vs {c.reference:<6}: max err {c.max_err:.3g}, "
                  f"max ratio {c.max_ratio:.3g}")
        if shutil.which("valgrind") is None:
            print("valgrind not installed: no instruction counts")
            return 0
        for p in PRECISIONS:
            ips = instructions_per_step(work / "gen", p, args.opt, args.steps, work)
            print(f"{p} step ({args.opt}, x86-64 host, callgrind): {ips:10.0f} instructions")
        # with FMA (x86-64-v3) and the fast maths helpers, whose polynomials use fmaf
        write_tree(render_c(design, math="fast"), work / "fast")
        for label, gen, extra in (("exact", work / "gen", ("-march=x86-64-v3",)),
                                  ("fast", work / "fast", ("-march=x86-64-v3",))):
            ips = instructions_per_step(gen, "f32", args.opt, args.steps, work, extra)
            print(f"f32 {label} step ({args.opt} -march=x86-64-v3, callgrind): {ips:10.0f} "
                  f"instructions")
        print("reference: PX4 mc_att_control + mc_rate_control ~ 934 x86-64 instructions per "
              "update together at -O2 (issue figure)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
