"""C-in-the-loop closed-loop throughput: the generated float32/float64 step + a rigid body in C.

    python benchmarks/bench_c_loop.py [--flights 1000] [--duration 2] [--rate 1000] [--quick]

A C driver (written here, compiled with gcc -O2) flies N flights of the paper's stabilisation
experiment ([20, -20, 15] deg -> 0, each flight with its own initial-attitude offset of up to
5.7 deg) with the generated ``<prefix>_step`` in the loop and a quaternion rigid body
(omega x J omega, RK4, 4 sub-steps per period, torque held).  No motors, noise or delay: this
measures the cost of the generated controller in a compiled loop, next to the numpy and numba
paths of ``bench_sim.py``.  One core, and two processes on half the flights each.  Prints
figures and the worst final attitude error (a sanity check), asserts nothing.  ``--quick``
(CI): 20 flights x 0.5 s.
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
import time
from pathlib import Path

from designer.codegen.c_core import render_c
from designer.design import default_design

DRIVER = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include "PREFIX.h"
typedef PREFIX_real R;
static void deriv(const R J[3], const R tau[3], const R q[4], const R w[3], R dq[4], R dw[3])
{
    dq[0] = (R)0.5 * (-q[1] * w[0] - q[2] * w[1] - q[3] * w[2]);
    dq[1] = (R)0.5 * (q[0] * w[0] + q[2] * w[2] - q[3] * w[1]);
    dq[2] = (R)0.5 * (q[0] * w[1] + q[3] * w[0] - q[1] * w[2]);
    dq[3] = (R)0.5 * (q[0] * w[2] + q[1] * w[1] - q[2] * w[0]);
    dw[0] = (tau[0] - (J[2] - J[1]) * w[1] * w[2]) / J[0];
    dw[1] = (tau[1] - (J[0] - J[2]) * w[2] * w[0]) / J[1];
    dw[2] = (tau[2] - (J[1] - J[0]) * w[0] * w[1]) / J[2];
}
static void euler_to_q(R r, R p, R y, R q[4])
{
    R cr = cos(r / 2), sr = sin(r / 2), cp = cos(p / 2), sp = sin(p / 2);
    R cy = cos(y / 2), sy = sin(y / 2);
    q[0] = cr * cp * cy + sr * sp * sy; q[1] = sr * cp * cy - cr * sp * sy;
    q[2] = cr * sp * cy + sr * cp * sy; q[3] = cr * cp * sy - sr * sp * cy;
}
int main(int argc, char **argv)
{
    long n = atol(argv[1]), steps = atol(argv[2]), first = atol(argv[3]);
    R h = (R)atof(argv[4]);
    PREFIX_params p; PREFIX_ctx c; PREFIX_input in; PREFIX_output out;
    R J[3], worst = 0;
    long f, k; int s, i, bad = 0;
    PREFIX_params_default(&p);
    for (i = 0; i < 3; i++) J[i] = p.J[i];
    for (f = first; f < first + n; f++) {
        R q[4], w[3] = {0, 0, 0}, off = (R)(0.001 * (double)(f % 100));
        if (PREFIX_init(&c, &p) != 0) return 2;
        euler_to_q((R)0.349066 + off, (R)-0.349066, (R)0.261799 - off, q);
        in.q_sp[0] = 1; in.q_sp[1] = in.q_sp[2] = in.q_sp[3] = 0;
        in.dt = h; in.landed = 0;
        for (k = 0; k < steps; k++) {
            for (i = 0; i < 4; i++) in.q[i] = q[i];
            for (i = 0; i < 3; i++) in.omega[i] = w[i];
            bad |= PREFIX_step(&c, &in, &out);
            for (s = 0; s < 4; s++) {
                R d = h / 4, k1q[4], k1w[3], k2q[4], k2w[3], k3q[4], k3w[3], k4q[4], k4w[3];
                R tq[4], tw[3], nrm;
                deriv(J, out.torque, q, w, k1q, k1w);
                for (i = 0; i < 4; i++) tq[i] = q[i] + d / 2 * k1q[i];
                for (i = 0; i < 3; i++) tw[i] = w[i] + d / 2 * k1w[i];
                deriv(J, out.torque, tq, tw, k2q, k2w);
                for (i = 0; i < 4; i++) tq[i] = q[i] + d / 2 * k2q[i];
                for (i = 0; i < 3; i++) tw[i] = w[i] + d / 2 * k2w[i];
                deriv(J, out.torque, tq, tw, k3q, k3w);
                for (i = 0; i < 4; i++) tq[i] = q[i] + d * k3q[i];
                for (i = 0; i < 3; i++) tw[i] = w[i] + d * k3w[i];
                deriv(J, out.torque, tq, tw, k4q, k4w);
                for (i = 0; i < 4; i++) q[i] += d / 6 * (k1q[i] + 2 * k2q[i] + 2 * k3q[i] + k4q[i]);
                for (i = 0; i < 3; i++) w[i] += d / 6 * (k1w[i] + 2 * k2w[i] + 2 * k3w[i] + k4w[i]);
                nrm = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
                for (i = 0; i < 4; i++) q[i] /= nrm;
            }
        }
        for (i = 0; i < 3; i++) if (fabs(out.e[i]) > worst) worst = (R)fabs(out.e[i]);
    }
    printf("%d %.9g\n", bad, (double)worst);
    return 0;
}
"""


def build(prefix: str, work: Path) -> Path:
    files = render_c(default_design())
    for rel, text in files.items():
        (work / Path(rel).name).write_text(text)
    src = work / "driver.c"
    src.write_text(DRIVER.replace("PREFIX", prefix))
    exe = work / f"loop_{prefix}"
    subprocess.run(["gcc", "-O2", "-std=c99", "-w", f"-I{work}", str(src),
                    str(work / f"{prefix}.c"), "-lm", "-o", str(exe)], check=True)
    return exe


def run(exe: Path, flights: int, steps: int, h: float, procs: int) -> tuple[float, int, float]:
    """(wall seconds, status bits, worst final |e| in rad) with `procs` processes."""
    share = flights // procs
    t0 = time.perf_counter()
    ps = [subprocess.Popen([str(exe), str(share), str(steps), str(i * share), repr(h)],
                           stdout=subprocess.PIPE, text=True) for i in range(procs)]
    outs = [p.communicate()[0].split() for p in ps]
    wall = time.perf_counter() - t0
    status = 0
    worst = 0.0
    for o in outs:
        status |= int(o[0])
        worst = max(worst, float(o[1]))
    return wall, status, worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=2.0, help="s of flight")
    ap.add_argument("--rate", type=float, default=1000.0, help="controller rate, Hz")
    ap.add_argument("--quick", action="store_true", help="20 flights x 0.5 s (CI)")
    a = ap.parse_args()
    if a.quick:
        a.flights, a.duration = 20, 0.5
    h = 1.0 / a.rate
    steps = int(round(a.duration * a.rate))
    total = a.flights * steps
    print(f"C in the loop: generated step + rigid body (RK4, 4 sub-steps), {a.flights} flights x "
          f"{a.duration:g} s at {a.rate:g} Hz = {total / 1e6:.3g} M steps")
    print(f"{'mode':24s} {'time (s)':>9s} {'M steps/s':>10s} {'final |e| max (deg)':>20s}")
    with tempfile.TemporaryDirectory() as tmp:
        for prec in ("f32", "f64"):
            exe = build(f"ctsm_{prec}", Path(tmp))
            for procs in (1, 2):
                wall, status, worst = run(exe, a.flights, steps, h, procs)
                label = f"{prec}, {procs} process{'es' if procs > 1 else ''}"
                flag = "" if status == 0 else f"  (status bits {status}: a failsafe fired)"
                print(f"{label:24s} {wall:9.2f} {total / wall / 1e6:10.2f} "
                      f"{worst * 57.29577951308232:20.3g}{flag}")


if __name__ == "__main__":
    main()
