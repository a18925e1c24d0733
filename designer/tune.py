"""`designer tune`: search the gains of a design, every candidate certified by the checks.

What is searched (:func:`search_space`): ``controller.k1`` and ``controller.k2`` per axis,
``observer.rho`` (3) and ``observer.L``, and ``controller.linear_zone`` (2) when the design has
that field, each log-uniform in a range around the start design's value (:data:`RANGES`).
The vehicle, the exponents, the reaching law, the loop and the set-point filter are the start
design's: they describe the vehicle and the paper's law, not gains.

How one candidate is judged (:func:`evaluate`, a plain function that a Dask worker runs):

1. ``run_checks``: a FAIL row rejects the candidate (it is counted, never a result);
2. a Monte-Carlo of ``flights`` randomised flights per scenario on the plant preset
   (:func:`mc_spec`: inertia ±30 %, the preset's motor lag ±20 %, noise 0–2× the preset's,
   the 117 g load at arm length in a random direction), CTSMBAADC being the generated f32 C
   core, one seed for every candidate (common random numbers: candidates are compared on the
   same flights);
3. one recorded hover on the preset itself (noise on) and the `designer log` detector on its
   torque: the limit cycles (:func:`designer.sim.run.limit_cycles`).

The objective (:class:`Objective`, ``--objective "ise+W*iadu"``), with ``stat`` the p95 over
the flights (``--statistic``), per scenario s the sums over the three axes

    J = mean_s ISE_s / ISE_s(start) + W * mean_s IADU_s / IADU_s(start)

where IADU is of the torque the motors produce (``iadu_applied``), so the start design scores
1 + W.  Constraints (``Trial.set_constraint``, each met at <= 0): no scenario's ISE worse than
the start's (``max_s ISE_s / ISE_s(start) - 1``), no WARN row beyond those the gains cannot
change (:data:`INHERENT_WARNS`; their count, plus how far the Small-signal gain row's phase
margins fall short: :func:`_margins`), no limit cycle above 1 Hz in the preset's hover
(0, else per axis with a cycle 1 + its amplitude in units of 5 % of torque_max).  The result
is the candidate of smallest J that meets every constraint (else, said so, the smallest J that
passed the checks).  The first candidates are the start's gains and, when the linear zone is
searched, the start's gains with :data:`ZONE_WARM_START` (a warm start).

Optimiser: optuna's TPE sampler (multivariate, ``constant_liar`` for batches, with the
constraints: feasible candidates ranked by J, infeasible ones by their violation), seeded.
Candidates are asked in batches of a fixed size (``batch``), evaluated in parallel (in
process, or on a Dask cluster: :func:`designer.sim.montecarlo.dask_client`), and told in the
order they were asked, so the sequence of candidates, and the result, depend on the seed and
the batch size only, never on the number of workers.
"""

from __future__ import annotations

import datetime
import json
import math
import re
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from designer.analysis.deployed import CYCLE_TORQUE_FRACTION  # the constraint's scale
from designer.design import AXES, Controller, Design, design_to_toml

# what the gains cannot change: Table I's nu makes the reaching channel inert (Reaching time),
# and the Actuators row compares the vehicle's torque_max with what its motors make
INHERENT_WARNS = ("Reaching time", "Actuators")
# search ranges, as factors of the start design's value (log-uniform); linear_zone absolute
RANGES = {"k1": (0.1, 3.0), "k2": (0.2, 2.0), "rho": (0.5, 2.0), "L": (0.2, 5.0)}
ZONE_RANGES = ((1e-3, 0.05), (1e-2, 1.0))  # eps_e rad, eps_r rad/s
# a second first candidate when the zone is searched: the start's gains with the zone that
# docs/derivation.md reports removing the SIH preset's hover cycle (a warm start, said so)
ZONE_WARM_START = (0.02, 0.2)
CONSTRAINTS = ("ise_not_worse", "no_avoidable_warn", "no_limit_cycle")
REJECTED_VALUE = 100.0  # objective told to the sampler for a rejected candidate
SCENARIO_SETS = {"hover+load": ("hover", "load"),
                 "paper": ("stabilisation", "tracking", "load")}
STATISTICS = ("p50", "p95", "max")


class TuneError(ValueError):
    """Bad tune arguments (exit 2)."""


@dataclass(frozen=True)
class Objective:
    """J = mean_s ISE_s/ISE_s(start) + iadu_weight * mean_s IADU_s/IADU_s(start)."""

    iadu_weight: float = 0.2
    statistic: str = "p95"

    @property
    def text(self) -> str:
        return (f"{self.statistic} ISE" + (f" + {self.iadu_weight:g} * {self.statistic} IADU "
                                           "(motors)" if self.iadu_weight else "")
                + ", each relative to the start design, mean over the scenarios")

    @classmethod
    def parse(cls, text: str, statistic: str = "p95") -> Objective:
        """``ise`` or ``ise+W*iadu`` (W >= 0)."""
        t = text.replace(" ", "").lower()
        m = re.fullmatch(r"ise(?:\+(?:(\d+(?:\.\d*)?(?:e[+-]?\d+)?|\.\d+)\*)?iadu)?", t)
        if not m:
            raise TuneError(f"--objective {text!r}: must be 'ise' or 'ise+W*iadu' with a weight "
                            "W >= 0, e.g. 'ise+0.2*iadu'")
        if statistic not in STATISTICS:
            raise TuneError(f"--statistic {statistic!r}: must be one of {', '.join(STATISTICS)}")
        w = 0.0 if "iadu" not in t else float(m.group(1) or 1.0)
        return cls(w, statistic)


@dataclass(frozen=True)
class TuneSpec:
    """Everything that defines a search (and so its result, with the start design)."""

    plant: str = "sih"
    scenarios: tuple[str, ...] = ("hover", "load")
    objective: Objective = field(default_factory=Objective)
    budget: int = 100  # candidates, beyond the start design
    seed: int = 0
    flights: int = 32  # Monte-Carlo flights per scenario and candidate
    batch: int = 4  # candidates asked (and evaluated in parallel) at a time
    duration: float | None = None  # s, override the scenarios' duration (tests)
    linear_zone: bool = True  # search controller.linear_zone when the design has it

    def to_dict(self) -> dict:
        return asdict(self)


# ----------------------------------------------------------------------------- candidates


def has_linear_zone() -> bool:
    return any(f.name == "linear_zone" for f in fields(Controller))


def search_space(start: Design, spec: TuneSpec) -> dict[str, tuple[float, float]]:
    """Parameter name -> (low, high), log-uniform; names as ``k1_roll``, ``rho2``, ``L``."""
    c, o = start.controller, start.observer
    space: dict[str, tuple[float, float]] = {}
    for key, values in (("k1", c.k1), ("k2", c.k2)):
        lo, hi = RANGES[key]
        for a, v in zip(AXES, values, strict=True):
            space[f"{key}_{a}"] = (v * lo, v * hi)
    lo, hi = RANGES["rho"]
    for i, v in enumerate(o.rho, start=1):
        space[f"rho{i}"] = (v * lo, v * hi)
    lo, hi = RANGES["L"]
    space["L"] = (o.L * lo, o.L * hi)
    if spec.linear_zone and has_linear_zone():
        space["eps_e"], space["eps_r"] = ZONE_RANGES
    for name, (lo, hi) in space.items():
        if not (0 < lo < hi and math.isfinite(hi)):
            raise TuneError(f"{start.source}: cannot search {name}: the start value gives the "
                            f"range [{lo:g}, {hi:g}]; every tuned gain must be > 0")
    return space


def start_params(start: Design, space: dict) -> dict[str, float]:
    """The start design as a point of the space (the linear zone clipped to its lower bound
    when the start has none, so that the sampler sees the start's gains)."""
    c, o = start.controller, start.observer
    p = {f"k1_{a}": v for a, v in zip(AXES, c.k1, strict=True)}
    p |= {f"k2_{a}": v for a, v in zip(AXES, c.k2, strict=True)}
    p |= {f"rho{i}": v for i, v in enumerate(o.rho, start=1)} | {"L": o.L}
    if "eps_e" in space:
        for name, v in zip(("eps_e", "eps_r"), c.linear_zone, strict=True):
            lo, hi = space[name]
            p[name] = min(max(v, lo), hi)
    return {k: float(v) for k, v in p.items()}


def apply_params(start: Design, params: dict[str, float]) -> Design:
    """The start design with the searched parameters replaced (rounded to 4 significant
    digits: what a person would write in the design file, and what the C literals carry)."""
    r = {k: float(f"{v:.4g}") for k, v in params.items()}
    c = replace(start.controller, k1=tuple(r[f"k1_{a}"] for a in AXES),
                k2=tuple(r[f"k2_{a}"] for a in AXES))
    if "eps_e" in r:
        c = replace(c, linear_zone=(r["eps_e"], r["eps_r"]))
    o = replace(start.observer, rho=(r["rho1"], r["rho2"], r["rho3"]), L=r["L"])
    return replace(start, controller=c, observer=o, source="<tune candidate>")


# ----------------------------------------------------------------------------- evaluation


def mc_spec(plant: str, scenario: str, duration: float | None):
    """The Monte-Carlo of a candidate: around the plant preset (see the module docstring)."""
    from designer.sim.montecarlo import MonteCarloSpec
    from designer.sim.run import plant_config

    base = plant_config(plant)
    up = float(np.mean(base.motor_tau_up))
    down = float(np.mean(base.motor_tau_down))
    return MonteCarloSpec(scenario=scenario, controllers=("ctsmbaadc",), base=base,
                          motor_tau_up=(0.8 * up, 1.2 * up),
                          motor_down_ratio=down / up if up > 0 else 1.0, duration=duration)


def evaluate(design: Design, spec: TuneSpec) -> dict:
    """Checks, then (if no FAIL) the Monte-Carlo per scenario and the preset's hover.  Plain
    data out (it crosses process boundaries): ``rejected`` (None or why), ``checks`` (rows as
    dicts), ``mc`` (scenario -> metric -> axis -> statistics), ``cycles`` (per axis None or
    [Hz, N m]), ``seconds``."""
    from designer.analysis import run_checks
    from designer.sim.kernel import simulate_compiled
    from designer.sim.montecarlo import run_montecarlo
    from designer.sim.run import limit_cycles, plant_config
    from designer.sim.scenarios import get_scenario
    from designer.sim.simulate import Unstable

    t0 = time.perf_counter()
    rows = [r.to_dict() for r in run_checks(design)]
    out: dict = {"rejected": None, "checks": rows, "mc": {}, "cycles": None}
    failed = [r["check"] for r in rows if r["verdict"] == "FAIL"]
    if failed:
        out["rejected"] = "check FAIL: " + ", ".join(failed)
    else:
        try:
            for s in spec.scenarios:
                mc = run_montecarlo(design, spec.flights, spec.seed,
                                    spec=mc_spec(spec.plant, s, spec.duration))
                out["mc"][s] = mc["controllers"]["ctsmbaadc"]
            hov = get_scenario("hover")
            if spec.duration is not None:
                hov = replace(hov, duration=max(spec.duration, 8.0))
            res = simulate_compiled(design, hov, plant_config(spec.plant), n=1, seed=spec.seed,
                                    record=True)
            peaks = limit_cycles(res)
            out["cycles"] = [None if p is None else [float(p.freq), float(p.amp)]
                             for p in (peaks or [None] * 3)]
            out["margins"] = _margins(design)
        except Unstable as exc:
            out["rejected"] = f"diverged: {str(exc)[:200]}"
        except ValueError as exc:  # the core refuses the parameters
            out["rejected"] = f"refused: {str(exc)[:200]}"
    out["seconds"] = time.perf_counter() - t0
    return out


def _margins(design: Design) -> dict[str, float]:
    """How far below their WARN thresholds the analytic check rows are, for the rows that
    expose a number (0 when met): the Small-signal gain row's rate-loop phase margin per axis,
    in units of its threshold.  A slope toward PASS for the sampler (a WARN row alone is only
    counted)."""
    try:
        from designer.analysis.linear_zone import NAME, PM_WARN_DEG, small_signal
    except ImportError:  # a designer without that check
        return {}
    short = sum(max(0.0, PM_WARN_DEG - r["pm"]) / PM_WARN_DEG for r in small_signal(design))
    return {NAME: float(short)}


def totals(ev: dict, stat: str) -> dict[str, dict[str, float]]:
    """Per scenario: the sums over the axes of the statistic of ISE and of motor IADU."""
    return {s: {"ise": sum(m["ise"][a][stat] for a in AXES),
                "iadu": sum(m["iadu_applied"][a][stat] for a in AXES)}
            for s, m in ev["mc"].items()}


def score(ev: dict, ref: dict, objective: Objective,
          torque_max: tuple[float, float, float]) -> dict:
    """Objective, its parts and the constraint values of an accepted evaluation against the
    start's (``ref``)."""
    mine, base = totals(ev, objective.statistic), totals(ref, objective.statistic)
    ise = {s: mine[s]["ise"] / base[s]["ise"] for s in mine}
    iadu = {s: mine[s]["iadu"] / base[s]["iadu"] for s in mine}
    ise_r, iadu_r = float(np.mean(list(ise.values()))), float(np.mean(list(iadu.values())))
    warns = [r["check"] for r in ev["checks"] if r["verdict"] == "WARN"
             and r["check"] not in INHERENT_WARNS]
    margins = ev.get("margins", {})
    warn_v = len(warns) + sum(margins.get(w, 0.0) for w in warns)
    cyc = ev["cycles"] or [None] * 3
    cycles = [AXES[i] for i, c in enumerate(cyc) if c is not None]
    # 0 without a cycle, else 1 + the amplitude in units of 5 % of torque_max per axis: the
    # sampler ranks infeasible candidates by it, so it is a slope toward none
    cycle_v = sum(1.0 + c[1] / (CYCLE_TORQUE_FRACTION * tmax)
                  for c, tmax in zip(cyc, torque_max, strict=True) if c is not None)
    return {"J": ise_r + objective.iadu_weight * iadu_r, "ise_ratio": ise_r,
            "iadu_ratio": iadu_r, "ise_by_scenario": ise, "iadu_by_scenario": iadu,
            "warns": warns, "cycle_axes": cycles,
            "constraints": [max(ise.values()) - 1.0, float(warn_v), cycle_v]}


# ----------------------------------------------------------------------------- the search


@dataclass
class Candidate:
    number: int  # -1: the start design
    params: dict[str, float]
    design: Design
    evaluation: dict
    score: dict | None = None  # None when rejected

    @property
    def accepted(self) -> bool:
        return self.score is not None and not self.evaluation["rejected"]

    @property
    def feasible(self) -> bool:
        return self.accepted and all(c <= 0.0 for c in self.score["constraints"])


@dataclass
class TuneResult:
    start: Candidate
    candidates: list[Candidate]
    spec: TuneSpec
    space: dict[str, tuple[float, float]]
    interrupted: bool = False
    seconds: float = 0.0

    @property
    def accepted(self) -> list[Candidate]:
        return [c for c in self.candidates if c.accepted]

    @property
    def rejected(self) -> list[Candidate]:
        return [c for c in self.candidates if not c.accepted]

    @property
    def best(self) -> Candidate | None:
        """Smallest J meeting every constraint, else smallest J that passed the checks."""
        pool = [c for c in self.candidates if c.feasible] or self.accepted
        return min(pool, key=lambda c: (c.score["J"], c.number)) if pool else None

    def pareto(self, feasible: bool = False) -> list[Candidate]:
        """Accepted candidates (``feasible``: those meeting every constraint) not dominated in
        (ISE ratio, IADU ratio), by ISE."""
        pool = self.accepted + ([self.start] if self.start.accepted else [])
        if feasible:
            pool = [c for c in pool if c.feasible]
        pts = sorted(pool, key=lambda c: (c.score["ise_ratio"], c.score["iadu_ratio"], c.number))
        front, best_iadu = [], math.inf
        for c in pts:
            if c.score["iadu_ratio"] < best_iadu:
                front.append(c)
                best_iadu = c.score["iadu_ratio"]
        return front


def _evaluate_all(designs: list[Design], spec: TuneSpec, client) -> list[dict]:  # noqa: ANN001
    if client is None:
        return [evaluate(d, spec) for d in designs]
    futures = client.map(evaluate, designs, [spec] * len(designs), pure=False)
    try:
        return client.gather(futures)
    finally:
        client.cancel(futures)


def run_tune(start: Design, spec: TuneSpec, client=None,  # noqa: ANN001 - a dask Client
             progress: bool = False,
             on_batch: Callable[[TuneResult], None] | None = None) -> TuneResult:
    """The search (see the module docstring).  A KeyboardInterrupt stops it after the
    candidates already evaluated: the result then has ``interrupted`` set.  Raises TuneError
    when the start design cannot be flown (its metrics are the objective's reference)."""
    import optuna
    from tqdm import tqdm

    if spec.budget < 1 or spec.batch < 1 or spec.flights < 1:
        raise TuneError("budget, batch and flights must be >= 1")
    t_start = time.perf_counter()
    space = search_space(start, spec)
    ev0 = _evaluate_all([start], spec, client)[0]
    if not ev0["mc"] or ev0["cycles"] is None:
        raise TuneError(f"{start.source}: the start design cannot be flown on the {spec.plant} "
                        f"preset ({ev0['rejected']}): its results are the objective's "
                        "reference; start from a design that flies")
    tmax = start.vehicle.torque_max
    s0 = score(ev0, ev0, spec.objective, tmax)
    start_c = Candidate(-1, start_params(start, space), start, ev0, s0)
    result = TuneResult(start_c, [], spec, space)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    dists = {k: optuna.distributions.FloatDistribution(lo, hi, log=True)
             for k, (lo, hi) in space.items()}
    with warnings.catch_warnings():  # multivariate TPE is "experimental" in optuna's words
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        sampler = optuna.samplers.TPESampler(
            seed=spec.seed, multivariate=True, constant_liar=True,
            n_startup_trials=min(10, max(1, spec.budget // 4)))
    study = optuna.create_study(direction="minimize", sampler=sampler)
    study.enqueue_trial(start_c.params)  # the sampler starts at the start's gains
    if "eps_e" in space and spec.budget > 1:
        study.enqueue_trial(start_c.params | dict(zip(("eps_e", "eps_r"), ZONE_WARM_START,
                                                      strict=True)))
    bar = tqdm(total=spec.budget, desc="tune", unit="cand", file=sys.stderr,
               disable=not progress, dynamic_ncols=True)
    try:
        while len(result.candidates) < spec.budget:
            k = min(spec.batch, spec.budget - len(result.candidates))
            trials = [study.ask(dists) for _ in range(k)]
            params = [dict(t.params) for t in trials]
            designs = [apply_params(start, p) for p in params]
            evs = _evaluate_all(designs, spec, client)
            for t, p, d, ev in zip(trials, params, designs, evs, strict=True):
                sc = None if ev["rejected"] else score(ev, ev0, spec.objective, tmax)
                cand = Candidate(t.number, p, d, ev, sc)
                result.candidates.append(cand)
                for name, v in zip(CONSTRAINTS, sc["constraints"] if sc else
                                   [REJECTED_VALUE] * len(CONSTRAINTS), strict=True):
                    t.set_constraint(name, v)
                study.tell(t, sc["J"] if sc else REJECTED_VALUE)
            best = result.best
            bar.update(k)
            bar.set_postfix_str(f"best J {best.score['J']:.3f}" if best else "no candidate yet"
                                + f", rejected {len(result.rejected)}")
            if on_batch is not None:
                on_batch(result)
    except KeyboardInterrupt:
        result.interrupted = True
    finally:
        bar.close()
    result.seconds = time.perf_counter() - t_start
    return result


# ----------------------------------------------------------------------------- outputs


def header(result: TuneResult, start: Design) -> str:
    s, b = result.spec, result.best
    lines = [
        f"# Tuned by `designer tune` on {datetime.date.today().isoformat()} from {start.source} "
        f"(design hash {start.digest()}).",
        f"# Objective: {s.objective.text}; plant preset {s.plant}; scenarios "
        f"{', '.join(s.scenarios)}; {s.flights} Monte-Carlo flights per scenario (seed {s.seed}).",
        f"# Budget {s.budget} candidates in batches of {s.batch}, optuna TPE seed {s.seed}; "
        f"{len(result.candidates)} evaluated, {len(result.rejected)} rejected by a check FAIL or "
        "a divergence" + (" (interrupted)" if result.interrupted else "") + ".",
    ]
    if b is not None:
        sc = b.score
        lines.append(f"# Result: candidate {b.number}, J = {sc['J']:.4g} (start "
                     f"{result.start.score['J']:.4g}), "
                     f"ISE x{sc['ise_ratio']:.3g}, motor IADU x{sc['iadu_ratio']:.3g} of the "
                     "start; " + ("meets every constraint." if b.feasible else
                                  "does NOT meet every constraint (see tune.md)."))
    return "\n".join(lines) + "\n"


def check_markdown(rows: list[dict]) -> str:
    lines = ["| check | verdict | value |", "|---|---|---|"]
    lines += [f"| {r['check']} | {r['verdict']} | {r['value'].replace('|', '/')} |" for r in rows]
    return "\n".join(lines)


def _cycles_text(ev: dict) -> str:
    cyc = ev.get("cycles") or [None] * 3
    return ", ".join(f"{a} none" if c is None else f"{a} {c[0]:.3g} Hz {c[1]:.2g} N m"
                     for a, c in zip(AXES, cyc, strict=True))


def _param_rows(result: TuneResult, b: Candidate) -> list[str]:
    lines = ["| parameter | start | tuned | range |", "|---|---|---|---|"]
    sd, bd = result.start.design, b.design
    pairs = [("k1", sd.controller.k1, bd.controller.k1), ("k2", sd.controller.k2,
                                                           bd.controller.k2),
             ("rho", sd.observer.rho, bd.observer.rho), ("L", (sd.observer.L,), (bd.observer.L,))]
    if "eps_e" in result.space:
        pairs.append(("linear_zone", sd.controller.linear_zone, bd.controller.linear_zone))
    for name, a, c in pairs:
        keys = [k for k in result.space if k.startswith(name)] if name != "linear_zone" \
            else ["eps_e", "eps_r"]
        rng = "; ".join(f"{result.space[k][0]:.3g}–{result.space[k][1]:.3g}" for k in keys)
        lines.append(f"| {name} | {', '.join(f'{x:g}' for x in a)} | "
                     f"{', '.join(f'{x:g}' for x in c)} | {rng} |")
    return lines


def mc_markdown(result: TuneResult, b: Candidate) -> list[str]:
    stat = result.spec.objective.statistic
    lines = [f"| scenario | metric | axis | start p50 / {stat} | tuned p50 / {stat} |",
             "|---|---|---|---|---|"]
    for s in result.spec.scenarios:
        for metric in ("ise", "iadu_applied", "iadu", "max_error_deg"):
            for a in AXES:
                st0 = result.start.evaluation["mc"][s][metric][a]
                st1 = b.evaluation["mc"][s][metric][a]
                lines.append(f"| {s} | {metric} | {a} | {st0['p50']:.3g} / {st0[stat]:.3g} | "
                             f"{st1['p50']:.3g} / {st1[stat]:.3g} |")
    return lines


def pareto_markdown(result: TuneResult, feasible: bool = False) -> list[str]:
    b = result.best
    zone = "eps_e" in result.space
    lines = ["| candidate | ISE ratio | motor IADU ratio | J | constraints met | k1 | k2 | rho | "
             "L |" + (" linear_zone |" if zone else ""),
             "|---|---|---|---|---|---|---|---|---|" + ("---|" if zone else "")]
    for c in result.pareto(feasible):
        d = c.design
        name = "start" if c.number < 0 else str(c.number)
        if b is not None and c is b:
            name += " (result)"
        lines.append(
            f"| {name} | {c.score['ise_ratio']:.3f} | {c.score['iadu_ratio']:.3f} | "
            f"{c.score['J']:.3f} | {'yes' if c.feasible else 'no'} | "
            f"{', '.join(f'{x:g}' for x in d.controller.k1)} | "
            f"{', '.join(f'{x:g}' for x in d.controller.k2)} | "
            f"{', '.join(f'{x:g}' for x in d.observer.rho)} | {d.observer.L:g} |"
            + (f" {', '.join(f'{x:g}' for x in d.controller.linear_zone)} |" if zone else ""))
    return lines


def pareto_sections(result: TuneResult) -> list[str]:
    """Both fronts: of every candidate that passed the checks, and of those meeting every
    constraint (where the result lies)."""
    return (["Every candidate that passed the checks:", ""] + pareto_markdown(result)
            + ["", "Candidates meeting every constraint:", ""]
            + (pareto_markdown(result, True) if any(c.feasible for c in result.candidates)
               else ["(none)"]))


def pareto_plot(result: TuneResult, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=120)
    acc = result.accepted
    feas = [c for c in acc if c.feasible]
    other = [c for c in acc if not c.feasible]
    for group, style, label in ((other, dict(color="0.7", marker="o", s=14),
                                 "passed the checks, a constraint not met"),
                                (feas, dict(color="tab:blue", marker="o", s=18),
                                 "every constraint met")):
        if group:
            ax.scatter([c.score["ise_ratio"] for c in group],
                       [c.score["iadu_ratio"] for c in group], label=label, **style)
    front = result.pareto()
    ax.plot([c.score["ise_ratio"] for c in front], [c.score["iadu_ratio"] for c in front],
            "-", color="tab:red", lw=1.2, drawstyle="steps-post",
            label="Pareto front (passed the checks)")
    front = result.pareto(feasible=True)
    if front:
        ax.plot([c.score["ise_ratio"] for c in front], [c.score["iadu_ratio"] for c in front],
                "-", color="tab:blue", lw=1.2, drawstyle="steps-post",
                label="Pareto front (every constraint met)")
    if result.start.accepted:
        ax.scatter([1.0], [1.0], marker="s", color="k", s=40, label="start", zorder=5)
    b = result.best
    if b is not None:
        ax.scatter([b.score["ise_ratio"]], [b.score["iadu_ratio"]], marker="*", s=160,
                   color="tab:orange", edgecolor="k", label=f"result ({b.number})", zorder=6)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(f"{result.spec.objective.statistic} ISE / start's (mean over scenarios)")
    ax.set_ylabel(f"{result.spec.objective.statistic} motor IADU / start's")
    ax.set_title(f"designer tune: {result.spec.plant} preset, {len(result.candidates)} "
                 f"candidates, seed {result.spec.seed}", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def report_markdown(result: TuneResult, start: Design) -> str:
    s, b = result.spec, result.best
    n_fail = sum(1 for c in result.rejected if c.evaluation["rejected"].startswith("check"))
    lines = [f"## designer tune: {start.source} on the {s.plant} preset", "",
             f"Objective: {s.objective.text}.  Constraints: no scenario's ISE worse than the "
             f"start's, no WARN row but {' and '.join(INHERENT_WARNS)} (the gains cannot change "
             "them), no limit cycle above 1 Hz in the preset's hover.  Scenarios "
             f"{', '.join(s.scenarios)}, {s.flights} Monte-Carlo flights each, seed {s.seed}.",
             "",
             f"{len(result.candidates)} of {s.budget} candidates evaluated in "
             f"{result.seconds:.0f} s" + (" (interrupted: the best so far)"
                                          if result.interrupted else "")
             + f"; {len(result.rejected)} rejected ({n_fail} by a check FAIL, "
             f"{len(result.rejected) - n_fail} diverged or refused by the core), "
             f"{len(result.accepted)} accepted, {sum(c.feasible for c in result.candidates)} "
             "meeting every constraint.", ""]
    lines += ["### Start design", "", f"J = {result.start.score['J']:.4g}; limit cycles "
              f"({s.plant} hover): {_cycles_text(result.start.evaluation)}", "",
              check_markdown(result.start.evaluation["checks"]), ""]
    if b is None:
        lines += ["No candidate passed the checks.", ""]
        return "\n".join(lines)
    sc = b.score
    lines += [f"### Result: candidate {b.number}" + ("" if b.feasible else
                                                     " (does NOT meet every constraint)"), "",
              f"J = {sc['J']:.4g}; ISE ×{sc['ise_ratio']:.3g} of the start ("
              + ", ".join(f"{k} ×{v:.3g}" for k, v in sc["ise_by_scenario"].items())
              + f"), motor IADU ×{sc['iadu_ratio']:.3g} ("
              + ", ".join(f"{k} ×{v:.3g}" for k, v in sc["iadu_by_scenario"].items())
              + f"); limit cycles ({s.plant} hover): {_cycles_text(b.evaluation)}; WARN rows: "
              + (", ".join(r["check"] for r in b.evaluation["checks"] if r["verdict"] == "WARN")
                 or "none") + ".", ""]
    lines += _param_rows(result, b) + [""]
    lines += ["Checks of the result:", "", check_markdown(b.evaluation["checks"]), ""]
    lines += ["Monte-Carlo, start beside result:", ""] + mc_markdown(result, b) + [""]
    lines += ["### Pareto front (ISE against motor IADU, relative to the start)", ""]
    lines += pareto_sections(result) + ["", "![Pareto front](pareto.png)", ""]
    return "\n".join(lines)


def _jsonable(c: Candidate) -> dict:
    return {"number": c.number, "params": c.params, "accepted": c.accepted,
            "feasible": c.feasible, "score": c.score, "rejected": c.evaluation["rejected"],
            "cycles": c.evaluation["cycles"], "seconds": c.evaluation["seconds"],
            "design_digest": c.design.digest()}


def write_outputs(result: TuneResult, start: Design, out_dir: Path,
                  tuned_path: Path | None = None) -> dict[str, Path]:
    """tuned.toml (with its header), tune.md, tune.json, trials.csv, pareto.md, pareto.png;
    the tuned design only when a candidate passed the checks."""
    out_dir.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    b = result.best
    if b is not None:
        tuned = tuned_path or out_dir / "tuned.toml"
        tuned.parent.mkdir(parents=True, exist_ok=True)
        tuned.write_text(header(result, start) + design_to_toml(b.design), encoding="utf-8")
        files["tuned"] = tuned
        files["pareto.png"] = pareto_plot(result, out_dir / "pareto.png")
        (out_dir / "pareto.md").write_text("\n".join(pareto_sections(result)) + "\n",
                                           encoding="utf-8")
        files["pareto.md"] = out_dir / "pareto.md"
    md = out_dir / "tune.md"
    md.write_text(report_markdown(result, start), encoding="utf-8")
    files["tune.md"] = md
    doc = {"spec": result.spec.to_dict(), "start_digest": start.digest(),
           "space": result.space, "interrupted": result.interrupted,
           "seconds": result.seconds, "start": _jsonable(result.start),
           "best": None if b is None else b.number,
           "candidates": [_jsonable(c) for c in result.candidates]}
    (out_dir / "tune.json").write_text(json.dumps(doc, indent=1), encoding="utf-8")
    files["tune.json"] = out_dir / "tune.json"
    keys = list(result.space)
    rows = ["number,status,J,ise_ratio,iadu_ratio,constraints_met,cycles,reason,"
            + ",".join(keys)]
    for c in [result.start] + result.candidates:
        sc = c.score or {}
        status = "accepted" if c.accepted else "rejected"
        cyc = ";".join(AXES[i] for i, x in enumerate(c.evaluation["cycles"] or []) if x)
        reason = (c.evaluation["rejected"] or "").replace(",", ";").replace("\n", " ")
        rows.append(",".join([str(c.number), status, f"{sc.get('J', float('nan')):.6g}",
                              f"{sc.get('ise_ratio', float('nan')):.6g}",
                              f"{sc.get('iadu_ratio', float('nan')):.6g}",
                              str(c.feasible).lower(), cyc, reason]
                             + [f"{c.params[k]:.6g}" for k in keys]))
    (out_dir / "trials.csv").write_text("\n".join(rows) + "\n", encoding="utf-8")
    files["trials.csv"] = out_dir / "trials.csv"
    return files
