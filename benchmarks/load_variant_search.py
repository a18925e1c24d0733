"""Search for the smooth CTSMBAADC variant of issue 11's first must-show, and its trade-off.

    python benchmarks/load_variant_search.py [--budget 240] [--local 240] [--seed 0]
        [--out DIR] [--design-out FILE] [--quick]

The must-show, on the Table II load scenario, realistic rigid plant, noise seed 0: a variant
with, on every axis, IADU <= 1/3 of the paper's law, ISE <= 1.1x the paper's law and motor
IADU (``iadu_applied``) <= PX4's cascade.  The references are flown here, not typed in.

Each candidate is a design (the paper's vehicle, exponents, loop and set-point filter) with
``controller.k1``/``k2`` per axis, ``controller.linear_zone``, ``controller.torque_cutoff``
per axis, ``observer.torque_input``, ``observer.L`` and a common factor on ``observer.rho``,
flown as generated C (:func:`designer.sim.kernel.simulate_compiled`, one flight, the given
noise seed).  Stage 1 draws ``--budget`` candidates at random, stage 2 perturbs the best so
far ``--local`` times (both from ``numpy.random.default_rng(--seed)``: the same command gives
the same table).  The compile-time keys (zone, cut-offs) are drawn on grids so that
candidates share compiled libraries.  A candidate's score (:func:`accurate_score`) puts the
ISE and IADU bounds first (ISE aimed 1 % inside its bound), then the motor IADU against PX4's
(3 % inside); the best ``--finalists`` run :func:`designer.analysis.run_checks`, and one with
a FAIL row is never the result.  Stage 3 draws ``--yaw`` yaw gains and cut-offs around the
result (its roll and pitch kept) for the yaw trade-off, whose Pareto front is printed and
checked.

The yaw condition is also bounded from below, whatever the controller: :func:`yaw_bound`
solves, for the rigid yaw axis alone (noise-free, no motor lag, no delay: every real loop does
worse), the least ISE over the two yaw steps of the scenario with the total variation of the
yaw torque at most V (a convex problem, with a dual certificate).

Outputs in ``--out`` (default ``out/load_variant``, git-ignored): ``candidates.csv``,
``pareto.md`` (per axis, motor IADU against ISE ratio), ``pareto.png``; the best variant's
design to ``--design-out`` (default ``DIR/load_variant.toml``).  ``--quick`` (CI): every stage
at a few candidates (``--budget 4 --local 2 --finalists 2 --yaw 3``, two yaw-bound budgets).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.linalg import toeplitz
from scipy.optimize import nnls

from designer.analysis import run_checks
from designer.analysis.result import Verdict
from designer.design import AXES, Design, default_design, design_to_toml
from designer.sim.kernel import simulate_compiled
from designer.sim.run import plant_config
from designer.sim.scenarios import LOAD_MASS, load_steps

ISE_MAX = 1.10  # ISE / paper's law, per axis
IADU_MAX = 1.0 / 3.0  # IADU / paper's law
MOT_MAX = 1.0  # motor IADU / PX4's cascade
# the selection aims inside the bounds by these factors, so that another noise seed or a
# last-bit change of the generated C does not move the result across them
MARGIN_ISE, MARGIN_MOT = 0.99, 0.97
ZONE_E = (0.005, 0.01, 0.015, 0.02, 0.03, 0.04, 0.06)  # rad
ZONE_R = (0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.7, 1.0)  # rad/s
CUT_RP = (0.0, 10.0, 15.0, 20.0, 30.0, 40.0, 60.0)  # Hz, roll and pitch
CUT_Y = (0.0, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 20.0, 40.0)  # Hz, yaw


@dataclass(frozen=True)
class Params:
    """One candidate: factors on the paper's gains, and the variant's keys."""

    k1: tuple[float, float, float]  # x paper's k1
    k2: tuple[float, float, float]  # x paper's k2
    zone: tuple[float, float]
    cutoff: tuple[float, float, float]
    motors: bool
    L: float  # x paper's L
    rho: float  # x paper's rho (all three)

    def design(self, base: Design) -> Design:
        c, o = base.controller, base.observer
        k1 = tuple(round(a * f, 4) for a, f in zip(c.k1, self.k1, strict=True))
        k2 = tuple(round(a * f, 4) for a, f in zip(c.k2, self.k2, strict=True))
        return replace(
            base,
            controller=replace(c, k1=k1, k2=k2, linear_zone=self.zone,
                               torque_cutoff=self.cutoff),
            observer=replace(o, L=round(o.L * self.L, 4),
                             rho=tuple(round(r * self.rho, 4) for r in o.rho),
                             torque_input="motors" if self.motors else "applied"),
        )


def _logu(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def sample(rng: np.random.Generator) -> Params:
    """A candidate drawn over the whole search space."""
    return Params(
        k1=tuple(_logu(rng, 0.6, 3.0) for _ in range(3)),
        k2=tuple(_logu(rng, 0.3, 1.5) for _ in range(3)),
        zone=(float(rng.choice(ZONE_E)), float(rng.choice(ZONE_R))),
        cutoff=(float(rng.choice(CUT_RP)), float(rng.choice(CUT_RP)), float(rng.choice(CUT_Y))),
        motors=bool(rng.random() < 0.5),
        L=_logu(rng, 0.7, 4.0),
        rho=_logu(rng, 0.8, 2.0),
    )


def _step_grid(rng: np.random.Generator, grid: tuple[float, ...], x: float) -> float:
    i = grid.index(x) + int(rng.integers(-1, 2))
    return float(grid[min(max(i, 0), len(grid) - 1)])


def perturb(rng: np.random.Generator, p: Params, s: float = 0.15) -> Params:
    """A neighbour of ``p``: gains by a log-normal factor of spread ``s``, each grid key moved
    by at most one grid step with probability 1/3."""
    def g(x: float) -> float:
        return float(x * math.exp(s * rng.standard_normal()))

    def grid(gr: tuple[float, ...], x: float) -> float:
        return _step_grid(rng, gr, x) if rng.random() < 1 / 3 else x

    return Params(
        k1=tuple(g(x) for x in p.k1), k2=tuple(g(x) for x in p.k2),
        zone=(grid(ZONE_E, p.zone[0]), grid(ZONE_R, p.zone[1])),
        cutoff=(grid(CUT_RP, p.cutoff[0]), grid(CUT_RP, p.cutoff[1]), grid(CUT_Y, p.cutoff[2])),
        motors=(not p.motors) if rng.random() < 0.1 else p.motors,
        L=g(p.L), rho=g(p.rho),
    )


def fly(design: Design, seed: int, controller: str = "ctsmbaadc") -> dict[str, np.ndarray] | None:
    """ISE, IADU and motor IADU per axis of the load scenario, rigid plant (None: diverged)."""
    try:
        a = simulate_compiled(design, load_steps(), plant_config("rigid"), seed=seed,
                              controller=controller).acc
    except Exception:  # noqa: BLE001 - a diverging or refused candidate is just rejected
        return None
    m = {"ise": a.ise[0], "iadu": a.iadu[0], "mot": a.iadu_applied[0]}
    return m if all(np.all(np.isfinite(v)) for v in m.values()) else None


def ratios(m: dict[str, np.ndarray], paper: dict[str, np.ndarray],
           px4: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per axis: ISE and IADU over the paper's law's, motor IADU over PX4's."""
    return {"ise": m["ise"] / paper["ise"], "iadu": m["iadu"] / paper["iadu"],
            "mot": m["mot"] / px4["mot"]}


def violation(r: dict[str, np.ndarray]) -> np.ndarray:
    """Per axis: the conditions' shortfalls, each relative to its bound (0: all met)."""
    return (np.maximum(0.0, r["ise"] / ISE_MAX - 1.0) + np.maximum(0.0, r["iadu"] / IADU_MAX - 1.0)
            + np.maximum(0.0, r["mot"] / MOT_MAX - 1.0))


def accurate_score(r: dict[str, np.ndarray]) -> float:
    """Keep the accuracy (ISE) and the IADU conditions on every axis, then the least motor
    IADU: the selection rule of the best variant when not every condition can be met."""
    hard = (np.maximum(0.0, r["ise"] / (MARGIN_ISE * ISE_MAX) - 1.0).sum()
            + np.maximum(0.0, r["iadu"] / IADU_MAX - 1.0).sum())
    mot = np.maximum(0.0, r["mot"] / (MARGIN_MOT * MOT_MAX) - 1.0).sum()
    return float(100.0 * hard + mot + 1e-3 * r["mot"].sum())


# ----------------------------------------------------------------------------- the yaw bound


def step_bound(tv: float, design: Design | None = None, h: float | None = None
               ) -> tuple[float, float]:
    """(achieved, certified): the least ISE of one 10 deg yaw step held 5 s, for a rigid yaw
    axis with the load's inertia starting at rest, over every torque history piecewise
    constant over the loop's sample ``h`` whose total variation (from 0) is at most ``tv``.

    No noise, lag, delay, saturation or coupling: a lower bound for any controller on the
    plant.  Solved as a non-negative least squares (the torque increments split into their
    positive and negative parts, the budget as a heavily weighted row); the second value is
    the Lagrange dual of the history found, a certificate: every feasible history has
    ISE >= it.
    """
    d = design or default_design()
    h = h or d.dt
    jz = d.vehicle.inertia[2] + LOAD_MASS * 0.225 ** 2  # the load at the +y arm tip
    n = int(round(5.0 / h))
    s = (np.arange(n) * h) ** 2 / (2.0 * jz)  # yaw after m samples of a unit torque
    X = math.sqrt(h) * toeplitz(s, np.zeros(n))  # attitude of each torque increment
    y = np.full(n, math.sqrt(h) * 10.0 * math.pi / 180.0)
    big = 1e3
    A = np.vstack([np.hstack([X, -X]), np.full((1, 2 * n), big)])
    z, _ = nnls(A, np.concatenate([y, [big * tv]]), maxiter=20 * n)
    w = z[:n] - z[n:]
    w *= min(1.0, tv / max(float(np.abs(w).sum()), 1e-300))  # on the budget
    res = y - X @ w
    # dual of min |y - X w|^2 s.t. |w|_1 <= tv at nu = 2 c res, c optimal
    g = float(np.abs(X.T @ res).max())
    c = max(0.0, (float(res @ y) - g * tv) / float(res @ res))
    return float(res @ res), c * c * float(res @ res)


def yaw_bound(tv: float, design: Design | None = None) -> tuple[float, float]:
    """(achieved, certified) least yaw ISE of the load scenario's two yaw steps with a yaw
    torque total variation <= ``tv``, for a loop that does not anticipate the return step
    (at rest at 10 deg when it comes, at 30 s): the sum of two steps from rest, the budget
    split evenly (the bound is convex in the budget, so the even split is the least)."""
    a, b = step_bound(tv / 2.0, design)
    return 2.0 * a, 2.0 * b


# ----------------------------------------------------------------------------- search


@dataclass
class Candidate:
    """A flown candidate."""

    index: int
    params: Params
    metrics: dict[str, np.ndarray] | None
    ratios: dict[str, np.ndarray] | None
    score: float
    checks: str = ""  # "", or the check verdict summary once run

    @property
    def meets(self) -> np.ndarray:
        """Per axis: every condition met."""
        return violation(self.ratios) == 0.0 if self.ratios else np.zeros(3, bool)


def pareto(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the non-dominated points (both coordinates minimised)."""
    out = []
    for i, (a, b) in enumerate(points):
        if not any((c <= a and d <= b) and (c < a or d < b) for c, d in points):
            out.append(i)
    return sorted(out, key=lambda i: points[i][0])


def checks_summary(design: Design) -> tuple[bool, str]:
    """(no FAIL, 'n PASS, m WARN (rows), k FAIL (rows)')."""
    rs = run_checks(design)
    parts = []
    for v in (Verdict.PASS, Verdict.WARN, Verdict.FAIL):
        rows = [r.check for r in rs if r.verdict is v]
        if rows:
            parts.append(f"{len(rows)} {v.value}" + (f" ({', '.join(rows)})" if v is not
                                                      Verdict.PASS else ""))
    return not any(r.verdict is Verdict.FAIL for r in rs), ", ".join(parts)


def yaw_family(base: Design, best: Params, seed: int, count: int, paper: dict, px4: dict,
               first: int) -> list[Candidate]:
    """The yaw trade-off from ``best``: its roll and pitch, the yaw gains (k1 x0.03-3,
    k2 x0.1-1.5 of the paper's) and cut-off drawn at random (``default_rng(seed + 1)``)."""
    rng = np.random.default_rng(seed + 1)
    out = []
    for i in range(count):
        k1 = (best.k1[0], best.k1[1], _logu(rng, 0.03, 3.0))
        k2 = (best.k2[0], best.k2[1], _logu(rng, 0.1, 1.5))
        cut = (best.cutoff[0], best.cutoff[1], float(rng.choice(CUT_Y)))
        p = replace(best, k1=k1, k2=k2, cutoff=cut)
        m = fly(p.design(base), seed)
        r = ratios(m, paper, px4) if m else None
        out.append(Candidate(first + i, p, m, r, accurate_score(r) if r else math.inf))
    return out


def search(base: Design, seed: int, budget: int, local: int, paper: dict, px4: dict,
           log: bool = True) -> list[Candidate]:
    """Stage 1 random, stage 2 local around the best by :func:`accurate_score`."""
    rng = np.random.default_rng(seed)
    cands: list[Candidate] = []
    t0 = time.time()

    def add(p: Params) -> None:
        m = fly(p.design(base), seed)
        r = ratios(m, paper, px4) if m else None
        c = Candidate(len(cands), p, m, r, accurate_score(r) if r else math.inf)
        cands.append(c)
        if log and len(cands) % 20 == 0:
            best = min(cands, key=lambda c: c.score)
            print(f"  {len(cands)} candidates, {time.time() - t0:.0f} s, best score "
                  f"{best.score:.4g} (#{best.index})", file=sys.stderr, flush=True)

    start = Params((1.0,) * 3, (1.0,) * 3, (0.02, 0.2), (0.0, 0.0, 0.0), False, 1.0, 1.0)
    add(start)  # the zone alone, docs/simulation.md
    for _ in range(budget - 1):
        add(sample(rng))
    for i in range(local):
        ranked = sorted((c for c in cands if c.ratios), key=lambda c: c.score)
        parent = ranked[int(rng.integers(0, min(4, len(ranked))))]
        add(perturb(rng, parent.params, 0.25 if i < local // 2 else 0.1))
    return cands


# ----------------------------------------------------------------------------- outputs


def _fmt3(v: np.ndarray, f: str = ".3g") -> str:
    return " / ".join(f"{x:{f}}" for x in v)


def describe(p: Params, base: Design) -> str:
    d = p.design(base)
    c, o = d.controller, d.observer
    return (f"k1 {_fmt3(np.array(c.k1), '.4g')}; k2 {_fmt3(np.array(c.k2), '.4g')}; "
            f"zone {c.linear_zone[0]:g}, {c.linear_zone[1]:g}; cut-off "
            f"{_fmt3(np.array(c.torque_cutoff), 'g')} Hz; {o.torque_input}; L {o.L:.4g}; "
            f"rho {_fmt3(np.array(o.rho), '.4g')}")


def write_csv(path: Path, cands: list[Candidate], base: Design) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["index", "score", "checks"]
                   + [f"{k}_{a}" for k in ("ise_ratio", "iadu_ratio", "mot_ratio") for a in AXES]
                   + [f"{k}_{a}" for k in ("ise", "iadu", "mot") for a in AXES] + ["design"])
        for c in cands:
            if c.ratios is None:
                w.writerow([c.index, "inf", c.checks] + [""] * 18 + [describe(c.params, base)])
                continue
            w.writerow([c.index, f"{c.score:.6g}", c.checks]
                       + [f"{x:.5g}" for k in ("ise", "iadu", "mot") for x in c.ratios[k]]
                       + [f"{x:.6g}" for k in ("ise", "iadu", "mot") for x in c.metrics[k]]
                       + [describe(c.params, base)])


def plot(path: Path, cands: list[Candidate], bound: list[tuple[float, float]],
         paper: dict, px4: dict, best: Candidate | None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [c for c in cands if c.ratios]
    fig, axs = plt.subplots(1, 3, figsize=(15, 4.8))
    for a, ax in enumerate(axs):
        pts = [(c.ratios["ise"][a], c.ratios["mot"][a]) for c in ok]
        low = [c.ratios["iadu"][a] <= IADU_MAX for c in ok]
        x, y = np.array(pts).T
        ax.scatter(x[np.array(low)], y[np.array(low)], s=8, c="tab:blue",
                   label="IADU <= 1/3 of the paper's law")
        ax.scatter(x[~np.array(low)], y[~np.array(low)], s=8, c="lightgray", label="IADU higher")
        front = pareto([p for p, lo in zip(pts, low, strict=True) if lo])
        fp = np.array([p for p, lo in zip(pts, low, strict=True) if lo])[front]
        ax.plot(fp[:, 0], fp[:, 1], "-", c="tab:blue", lw=1)
        if a == 2 and bound:
            bx = [b[0] / paper["ise"][2] for b in bound]
            by = [b[1] / px4["mot"][2] for b in bound]
            ax.plot(bx, by, "k--", lw=1.5, label="bound: ideal yaw axis (any controller)")
        ax.axvline(ISE_MAX, c="tab:red", lw=1)
        ax.axhline(MOT_MAX, c="tab:red", lw=1)
        ax.plot([paper["ise"][a] / paper["ise"][a]], [paper["mot"][a] / px4["mot"][a]], "s",
                c="tab:orange", label="paper's law")
        ax.plot([px4["ise"][a] / paper["ise"][a]], [1.0], "^", c="tab:green",
                label="PX4 cascade")
        if best is not None:
            ax.plot([best.ratios["ise"][a]], [best.ratios["mot"][a]], "*", ms=14, c="tab:red",
                    label="docs/load_variant.toml")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(0.8, 80.0 if a == 2 else 4.0)
        ax.set_title(f"{AXES[a]}: must-show box is lower left of the red lines")
        ax.set_xlabel("ISE / paper's law")
        ax.set_ylabel("motor IADU / PX4 cascade")
        ax.grid(True, which="both", alpha=0.3)
    axs[2].legend(fontsize=7, loc="center right")
    fig.suptitle("Load scenario, rigid plant, seed 0: every candidate of "
                 "benchmarks/load_variant_search.py")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=int, default=240, help="random candidates (stage 1)")
    ap.add_argument("--local", type=int, default=240, help="local candidates (stage 2)")
    ap.add_argument("--seed", type=int, default=0, help="noise seed and search seed")
    ap.add_argument("--finalists", type=int, default=6, help="best candidates checked")
    ap.add_argument("--yaw", type=int, default=160, help="candidates of the yaw trade-off")
    ap.add_argument("--out", default="out/load_variant")
    ap.add_argument("--design-out", default=None)
    ap.add_argument("--quick", action="store_true",
                    help="every stage at a few candidates, two yaw-bound budgets (CI)")
    args = ap.parse_args()
    factors = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0)
    if args.quick:
        args.budget, args.local, args.finalists, args.yaw = 4, 2, 2, 3
        factors = (1.0, 2.0)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    base = default_design()
    paper, px4 = fly(base, args.seed), fly(base, args.seed, "px4")
    assert paper is not None and px4 is not None
    print(f"paper's law: ISE {_fmt3(paper['ise'], '.4g')}, IADU {_fmt3(paper['iadu'], '.4g')}, "
          f"motors {_fmt3(paper['mot'], '.4g')}")
    print(f"PX4 cascade: ISE {_fmt3(px4['ise'], '.4g')}, IADU {_fmt3(px4['iadu'], '.4g')}, "
          f"motors {_fmt3(px4['mot'], '.4g')}")
    # the yaw bound, at PX4's yaw motor IADU and along a range of budgets
    budgets = sorted({float(px4["mot"][2]) * f for f in factors})
    bound = []
    for tv in budgets:
        pr, du = yaw_bound(tv)
        bound.append((du, tv))
        print(f"yaw bound: torque TV <= {tv:.4g} N m -> ISE >= {du:.5g} (achieved {pr:.5g}), "
              f"{du / paper['ise'][2]:.3g}x the paper's law's")
    t0 = time.time()
    cands = search(base, args.seed, args.budget, args.local, paper, px4)
    print(f"{len(cands)} candidates in {time.time() - t0:.0f} s "
          f"({sum(c.ratios is None for c in cands)} diverged)")
    ok = sorted((c for c in cands if c.ratios), key=lambda c: c.score)
    # finalists: the best by the selection rule, then each axis' motor-IADU Pareto front
    # within the ISE and IADU bounds
    final = ok[:args.finalists]
    best = None
    for c in final:
        passed, c.checks = checks_summary(c.params.design(base))
        if passed and best is None:
            best = c
    if best is not None:  # the yaw trade-off around the result
        cands += yaw_family(base, best.params, args.seed, args.yaw, paper, px4, len(cands))
        ok = sorted((c for c in cands if c.ratios), key=lambda c: c.score)
        y = [c for c in cands[-args.yaw:] if c.ratios]
        front = pareto([(c.ratios["ise"][2], c.ratios["mot"][2]) for c in y])
        print("\nyaw trade-off from the result (its roll and pitch; Pareto front of yaw motor "
              "IADU against yaw ISE):")
        print("| candidate | yaw ISE / paper | yaw IADU / paper | yaw motor IADU / PX4 | "
              "yaw k1, k2, cut-off | checks |")
        print("|---|---|---|---|---|---|")
        for i in front:
            c = y[i]
            if c.ratios["ise"][2] < 3.0 or c.ratios["mot"][2] <= MOT_MAX:
                c.checks = checks_summary(c.params.design(base))[1] if not c.checks else c.checks
            d = c.params.design(base).controller
            print(f"| {c.index} | {c.ratios['ise'][2]:.3f} | {c.ratios['iadu'][2]:.4f} | "
                  f"{c.ratios['mot'][2]:.3f} | {d.k1[2]:.4g}, {d.k2[2]:.4g}, "
                  f"{d.torque_cutoff[2]:g} Hz | {c.checks} |")
    write_csv(out / "candidates.csv", cands, base)
    lines = ["Per axis, candidates on the Pareto front of motor IADU / PX4's against ISE / "
             "the paper's law, among those with IADU <= 1/3 of the paper's law "
             f"(load scenario, rigid plant, seed {args.seed}).", ""]
    for a in range(3):
        sel = [c for c in ok if c.ratios["iadu"][a] <= IADU_MAX]
        front = pareto([(c.ratios["ise"][a], c.ratios["mot"][a]) for c in sel])
        lines += [f"### {AXES[a]}", "", "| candidate | ISE ratio | IADU ratio | motor IADU / PX4 "
                  "| design |", "|---|---|---|---|---|"]
        lines += [f"| {sel[i].index} | {sel[i].ratios['ise'][a]:.3f} | "
                  f"{sel[i].ratios['iadu'][a]:.3f} | {sel[i].ratios['mot'][a]:.3f} | "
                  f"{describe(sel[i].params, base)} |" for i in front]
        lines.append("")
    (out / "pareto.md").write_text("\n".join(lines))
    plot(out / "pareto.png", cands, bound, paper, px4, best)
    print("\nfinalists (selection: ISE and IADU conditions first, then the least motor IADU):")
    print("| candidate | ISE / paper | IADU / paper | motor IADU / PX4 | meets | checks | design |")
    print("|---|---|---|---|---|---|---|")
    for c in final:
        print(f"| {c.index} | {_fmt3(c.ratios['ise'])} | {_fmt3(c.ratios['iadu'])} | "
              f"{_fmt3(c.ratios['mot'])} | {''.join('y' if m else 'n' for m in c.meets)} | "
              f"{c.checks} | {describe(c.params, base)} |")
    if best is None:
        print("no finalist passed the checks without FAIL")
        return 1
    dpath = Path(args.design_out) if args.design_out else out / "load_variant.toml"
    r = best.ratios
    header = "\n".join([
        "# The smooth variant of the load scenario (issue 11; docs/simulation.md, \"Load "
        "scenario: the smooth variant\").",
        f"# Found by: python benchmarks/load_variant_search.py --budget {args.budget} --local "
        f"{args.local} --seed {args.seed} (candidate {best.index}):",
        "# the paper's design with k1/k2 per axis, linear_zone, torque_cutoff, torque_input, L "
        "and rho searched, each",
        "# candidate flown as generated C on the load scenario, rigid plant, noise seed "
        f"{args.seed}; selected for ISE <= {MARGIN_ISE * ISE_MAX:.3g}x",
        "# and IADU <= 1/3 of the paper's law on every axis, then the least motor IADU "
        "against PX4's cascade; no FAIL in designer check.",
        f"# Measured (seed {args.seed}): ISE {_fmt3(r['ise'])}x, IADU {_fmt3(r['iadu'])}x the "
        f"paper's law; motor IADU {_fmt3(r['mot'])}x PX4's",
        "# (roll / pitch / yaw).  Yaw stays above PX4's: an ideal yaw axis already needs more "
        "yaw torque variation than",
        "# PX4's for an ISE within 10 % of the paper's law (yaw_bound in the script).",
        "", ""])
    dpath.write_text(header + design_to_toml(best.params.design(base)))
    print(f"\nbest: candidate {best.index} -> {dpath}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
