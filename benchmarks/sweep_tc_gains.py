"""Sensitivity of TC to its gain coefficients (k1..k4) = (c1 L^(2/3), c2 L^(1/2), c3 L, c4 L).

    python benchmarks/sweep_tc_gains.py [--plant rigid|sih] [--design FILE] [--seed 0] [--quick]

The coefficients c = (25, 15, 2.3, 1.1) (designer.sim.controllers.TC_COEF) have no primary
source at hand (docs/simulation.md, "TC gains").  This flies the Table II load scenario with
TC at the bandwidths the equal-effort rule tunes on that plant (held fixed), each coefficient
x0.5 and x2 in turn, both discretisations, and prints ISE, IADU and motor IADU per axis as a
markdown table.  Each flight alone with the same seed (the same noise).  ``--quick`` (CI):
the scenario's first 6 s only (the roll step at 5 s), for the tuning and every flight.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from designer.design import default_design, load_design
from designer.sim import controllers as ctl
from designer.sim.kernel import simulate_compiled
from designer.sim.rival_tuning import judged_setup, tune_rivals
from designer.sim.run import plant_config
from designer.sim.scenarios import load_steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", choices=("rigid", "sih"), default="rigid")
    ap.add_argument("--design", help="design TOML (default: the paper's)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true",
                    help="the scenario's first 6 s only, tuning included (CI)")
    args = ap.parse_args()
    design = load_design(args.design) if args.design else default_design()
    cfg = plant_config(args.plant)
    sc = load_steps()
    if args.quick:
        sc = replace(sc, duration=6.0)
    nominal = ctl.TC_COEF
    rows = []
    for c in ("tc", "tc_explicit"):
        gains = tune_rivals(design, judged_setup(cfg, sc))
        omega = np.array([gains.omega[c]])
        variants = [("nominal", nominal)]
        if c == "tc":
            for i, name in enumerate(("c1 (k1)", "c2 (k2)", "c3 (k3)", "c4 (k4)")):
                for f in (0.5, 2.0):
                    coef = list(nominal)
                    coef[i] *= f
                    variants.append((f"{name} x{f:g}", tuple(coef)))
        for label, coef in variants:
            ctl.TC_COEF = coef
            try:
                r = simulate_compiled(design, sc, cfg, seed=args.seed, controller=c,
                                      rival_omega=omega, check=False)
            finally:
                ctl.TC_COEF = nominal
            a = r.acc
            bad = r.extra["unstable"].size > 0
            rows.append((c, label, omega[0], a.ise[0], a.iadu[0], a.iadu_applied[0], bad))
    print(f"TC gain sensitivity, load scenario ({sc.duration:g} s), {args.plant} plant, "
          f"seed {args.seed}\n")
    print("| TC | coefficients | omega (rad/s) | ISE roll / pitch / yaw (rad² s) | "
          "IADU (N m) | IADU motors (N m) |")
    print("|---|---|---|---|---|---|")
    for c, label, w, ise, iadu, app, bad in rows:
        def f(x: np.ndarray, p: str) -> str:
            return " / ".join(format(v, p) for v in x)
        note = " (diverged)" if bad else ""
        print(f"| {c} | {label}{note} | {f(w, '.3g')} | {f(ise, '.4g')} | {f(iadu, '.3g')} | "
              f"{f(app, '.3g')} |")


if __name__ == "__main__":
    main()
