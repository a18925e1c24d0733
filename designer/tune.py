"""`designer tune`: search the gains of a design, every candidate certified by the checks.

What is searched (:func:`search_space`): ``controller.k1`` and ``controller.k2`` per axis,
``observer.rho`` (3) and ``observer.L``, each log-uniform in a range around the start design's
value (:data:`RANGES`); ``controller.linear_zone`` (2) when the design has that field, and the
reaching gain ``controller.nu`` in :data:`NU_RANGE`, whose lower end is where the Reaching
time row passes (Table I's 0.001 leaves the reaching channel inert).  The vehicle, the
exponents, mu, the loop and the set-point filter are the start design's; ``torque_max`` too,
unless ``torque_max="hover"`` sets every candidate's to the frame's hover torque (the
Actuators row's PASS bound: a choice about the vehicle, so the user's to make).  Options:
``gains="kpkd"`` searches the linear zone's small-signal gains kp, kd per axis
(:data:`KP_RANGE`, :data:`KD_RANGE`) instead of k1, k2, which follow as k1 = kp
eps_e^(1 - alpha1), k2 = kd eps_r^(1 - alpha2) (the Small-signal gain row's phase margin is a
function of kp, kd: ~13 % of uniform draws pass it on every axis against ~0.3 % with k1, k2);
``cutoff_axes`` searches ``controller.torque_cutoff`` on those axes in ``cutoff_range``,
``rate_d_axes`` ``controller.rate_d`` (the D term, ``rated_roll``, ...) in ``rate_d_range``;
``zone_range`` replaces the linear zone's ranges (e.g. to keep the zone above the gyro noise);
``torque_input`` fixes ``observer.torque_input`` of every candidate, ``rate_observer`` sets
``controller.rate_source`` to "observer" on those axes of every candidate; ``L_range`` makes L's
range absolute; ``L_per_axis`` searches observer.L per axis (``L_roll``, ``L_pitch``, ``L_yaw``,
each in the L range around the start's axis value), as it always is when the start has L per
axis.  ``torque_cutoff``, ``rate_d`` and ``torque_input`` are constants of the generated C,
which every candidate has anyway (its design hash is in the source), so each candidate is
compiled once (~0.5 s, :func:`designer.sim.cstep.library`, cached by the source's hash).

How one candidate is judged (:func:`evaluate`, a plain function that a Dask worker runs):

1. ``run_checks``: a FAIL row rejects the candidate (it is counted, never a result);
2. a Monte-Carlo of ``flights`` randomised flights per scenario on the plant preset
   (:func:`mc_spec`, the Monte-Carlo of ``designer simulate --plant P --montecarlo N``,
   :func:`designer.sim.montecarlo.preset_spec`: inertia ±30 %, the preset's motor lag ±20 %
   (``rigid``: 8–20 ms), noise 0–2× the preset's per axis, the 117 g load at arm length in a
   random direction), CTSMBAADC being the generated f32 C
   core, one seed for every candidate (common random numbers: candidates are compared on the
   same flights);
3. ``hover_seeds`` recorded hovers on the preset itself (noise on, noise seeds ``seed``,
   ``seed + 1``, ...: the flights of ``designer simulate --seed S``) and the `designer log`
   detector on their torque: the limit cycles (:func:`designer.sim.run.limit_cycles`), the
   worst seed per axis counting.

The objective (:class:`Objective`, ``--objective "ise+W*iadu"``), with ``stat`` the p95 over
the flights (``--statistic``), per scenario s the sums over the three axes

    J = mean_s ISE_s / ISE_s(start) + W * mean_s IADU_s / IADU_s(start)

where IADU is of the torque the motors produce (``iadu_applied``), so the start design scores
1 + W.  Constraints (``Trial.set_constraint``, each met at <= 0): no scenario's ISE worse than
the start's (``max_s ISE_s / ISE_s(start) - 1``), no WARN row (their count, plus how far the
Small-signal gain row's phase margins fall short: :func:`_margins`) but those no candidate can
change (:func:`fixed_rows`: Actuators, and Reaching time when nu is not searched), which
``require_pass`` refuses up front instead, no limit cycle above 1 Hz in any of the preset's
hovers (0, else per axis with a cycle at some seed 1 + its worst amplitude in units of 5 % of
torque_max).  The result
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

import contextlib
import math
import re
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np
from tqdm import tqdm

from designer import analysis
from designer.analysis import linear_zone
from designer.analysis.actuators import NAME as ACTUATORS
from designer.analysis.actuators import check_actuators
from designer.analysis.deployed import CYCLE_TORQUE_FRACTION  # the constraint's scale
from designer.analysis.reaching import MAX_REACHING, S0, check_reaching
from designer.analysis.result import CheckResult, Verdict
from designer.design import AXES, Controller, Design
from designer.geometry import hover_torque
from designer.sim.kernel import simulate_compiled
from designer.sim.montecarlo import preset_spec, run_montecarlo, settle
from designer.sim.run import limit_cycles, plant_config
from designer.sim.scenarios import get_scenario
from designer.sim.simulate import Unstable

REACHING = "Reaching time"
# search ranges, as factors of the start design's value (log-uniform); linear_zone absolute
RANGES = {"k1": (0.1, 3.0), "k2": (0.2, 2.0), "rho": (0.5, 2.0), "L": (0.2, 5.0)}
# gains="kpkd": the linear zone's small-signal gains, absolute (log-uniform): kp 1/s^2, kd 1/s;
# k1 = kp eps_e^(1 - alpha1), k2 = kd eps_r^(1 - alpha2)
KP_RANGE = (1.0, 300.0)
KD_RANGE = (1.0, 40.0)
GAINS_CHOICES = ("k1k2", "kpkd")
# controller.torque_cutoff of the searched axes, Hz (log-uniform); a start without a low-pass
# (0) enters at the top of the range, the least filtering
CUTOFF_RANGE = (0.5, 5.0)
# controller.rate_d (the D term) of the searched axes, dimensionless (log-uniform); a start
# without one (0) enters at the bottom of the range, the least lead
RATE_D_RANGE = (0.01, 1.5)
# per-axis searched controller keys: parameter prefix -> key (``cutoff_yaw``, ``rated_roll``)
PER_AXIS_KEYS = {"cutoff": "torque_cutoff", "rated": "rate_d"}
TORQUE_INPUT_CHOICES = ("design", "applied", "motors")
ZONE_RANGES = ((1e-3, 0.05), (1e-2, 1.0))  # eps_e rad, eps_r rad/s
# nu, rad/s^3, absolute: from where the Reaching time row passes (|s0|/nu <= MAX_REACHING) to
# 10x that (a larger nu moves u_n more per sample and feeds the hover cycle)
NU_RANGE = (S0 / MAX_REACHING, 10.0 * S0 / MAX_REACHING)
TORQUE_MAX_CHOICES = ("design", "hover")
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
    hover_seeds: int = 3  # limit-cycle hovers, noise seeds seed .. seed + hover_seeds - 1
    nu: bool = True  # search controller.nu (in NU_RANGE)
    torque_max: str = "design"  # "design": the start's; "hover": the frame's hover torque
    require_pass: bool = False  # every WARN is a violation; refuse if one cannot be avoided
    # "k1k2": k1, k2 per axis around the start's; "kpkd": kp, kd per axis (KP_RANGE, KD_RANGE),
    # the linear zone's gains, with k1, k2 from them and the zone
    gains: str = "k1k2"
    torque_input: str = "design"  # observer.torque_input: the start's, or fixed to a choice
    rate_observer: tuple[str, ...] = ()  # axes whose controller.rate_source is "observer"
    cutoff_axes: tuple[str, ...] = ()  # axes whose controller.torque_cutoff is searched
    cutoff_range: tuple[float, float] = CUTOFF_RANGE  # Hz
    rate_d_axes: tuple[str, ...] = ()  # axes whose controller.rate_d (D term) is searched
    rate_d_range: tuple[float, float] = RATE_D_RANGE
    L_range: tuple[float, float] | None = None  # observer.L absolute; None: RANGES["L"]
    # controller.linear_zone's (eps_e rad, eps_r rad/s) ranges; None: ZONE_RANGES
    zone_range: tuple[tuple[float, float], tuple[float, float]] | None = None
    L_per_axis: bool = False  # search observer.L per axis (always when the start has that)
    kp_range: tuple[float, float] = KP_RANGE  # gains="kpkd": every axis's kp, 1/s^2
    kd_range: tuple[float, float] = KD_RANGE  # and kd, 1/s
    # a law other than the paper's (designer.tune_law): the rows of its section searched
    # (empty: its rule rows, else every row of its section)
    rows: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        return asdict(self)


# ----------------------------------------------------------------------------- candidates


def _check_axes(option: str, axes: tuple[str, ...]) -> None:
    """Refuse an option's axis list unless it names distinct axes among AXES."""
    if any(a not in AXES for a in axes) or len(set(axes)) != len(axes):
        raise TuneError(f"{option} {','.join(axes)}: a list of distinct axes among "
                        f"{', '.join(AXES)}")


def _L_per_axis(start: Design, spec: TuneSpec) -> bool:
    """Search observer.L per axis: asked for, or the start already has one per axis."""
    return spec.L_per_axis or isinstance(start.observer.L, tuple)


def has_linear_zone() -> bool:
    return any(f.name == "linear_zone" for f in fields(Controller))


def _zone_fixed(start: Design, spec: TuneSpec) -> bool:
    return not (spec.linear_zone and has_linear_zone())


def search_space(start: Design, spec: TuneSpec) -> dict[str, tuple[float, float]]:
    """Parameter name -> (low, high), log-uniform; names as ``k1_roll`` (or ``kp_roll`` with
    ``gains="kpkd"``), ``rho2``, ``L``, ``cutoff_yaw``."""
    c, o = start.controller, start.observer
    if spec.gains not in GAINS_CHOICES:
        raise TuneError(f"--gains {spec.gains!r}: must be one of {', '.join(GAINS_CHOICES)}")
    if spec.torque_input not in TORQUE_INPUT_CHOICES:
        raise TuneError(f"--torque-input {spec.torque_input!r}: must be one of "
                        f"{', '.join(TORQUE_INPUT_CHOICES)}")
    _check_axes("--torque-cutoff", spec.cutoff_axes)
    _check_axes("--rate-d", spec.rate_d_axes)
    space: dict[str, tuple[float, float]] = {}
    if spec.gains == "kpkd":
        if _zone_fixed(start, spec) and not all(e > 0 for e in c.linear_zone):
            raise TuneError("--gains kpkd: kp, kd are the linear zone's gains; search the zone "
                            "(drop --no-linear-zone) or give the start design a "
                            "controller.linear_zone > 0")
        for key, rng in (("kp", spec.kp_range), ("kd", spec.kd_range)):
            for a in AXES:
                space[f"{key}_{a}"] = rng
    else:
        for key, values in (("k1", c.k1), ("k2", c.k2)):
            lo, hi = RANGES[key]
            for a, v in zip(AXES, values, strict=True):
                space[f"{key}_{a}"] = (v * lo, v * hi)
    lo, hi = RANGES["rho"]
    for i, v in enumerate(o.rho, start=1):
        space[f"rho{i}"] = (v * lo, v * hi)
    lo, hi = RANGES["L"]
    if _L_per_axis(start, spec):
        for a, v in zip(AXES, o.L_axes, strict=True):
            space[f"L_{a}"] = spec.L_range or (v * lo, v * hi)
    else:
        space["L"] = spec.L_range or (o.L * lo, o.L * hi)
    if not _zone_fixed(start, spec):
        space["eps_e"], space["eps_r"] = spec.zone_range or ZONE_RANGES
    elif spec.zone_range:
        raise TuneError("--zone-range: the linear zone is not searched (--no-linear-zone)")
    if spec.nu:
        space["nu"] = NU_RANGE
    for prefix, axes, rng in (("cutoff", spec.cutoff_axes, spec.cutoff_range),
                              ("rated", spec.rate_d_axes, spec.rate_d_range)):
        space |= {f"{prefix}_{a}": rng for a in AXES if a in axes}
    for name, (lo, hi) in space.items():
        if not (0 < lo < hi and math.isfinite(hi)):
            raise TuneError(f"{start.source}: cannot search {name}: the start value gives the "
                            f"range [{lo:g}, {hi:g}]; every tuned gain must be > 0")
    return space


def _clip(v: float, rng: tuple[float, float]) -> float:
    return min(max(v, rng[0]), rng[1])


def start_params(start: Design, space: dict,
                 zone: tuple[float, float] | None = None) -> dict[str, float]:
    """The start design as a point of the space (the linear zone, nu and the cutoffs clipped
    to their ranges, e.g. the paper's zero zone and nu = 0.001, so that the sampler sees the
    start's gains; a cutoff of 0, no low-pass, at the top of its range).  ``zone``: that
    linear zone instead of the start's.  With kp, kd searched they are the start's k1, k2 at
    the zone (kp = k1 eps_e^(alpha1 - 1), kd = k2 eps_r^(alpha2 - 1)), clipped too."""
    c, o = start.controller, start.observer
    p: dict[str, float] = {}
    eps = tuple(c.linear_zone)
    if "eps_e" in space:
        eps = zone or eps
        for name, v in zip(("eps_e", "eps_r"), eps, strict=True):
            p[name] = _clip(v, space[name])
        eps = (p["eps_e"], p["eps_r"])
    if "kp_roll" in space:
        for a, k1, k2 in zip(AXES, c.k1, c.k2, strict=True):
            p[f"kp_{a}"] = _clip(k1 * eps[0] ** (c.alpha1 - 1.0), space[f"kp_{a}"])
            p[f"kd_{a}"] = _clip(k2 * eps[1] ** (c.alpha2 - 1.0), space[f"kd_{a}"])
    else:
        p |= {f"k1_{a}": v for a, v in zip(AXES, c.k1, strict=True)}
        p |= {f"k2_{a}": v for a, v in zip(AXES, c.k2, strict=True)}
    p |= {f"rho{i}": v for i, v in enumerate(o.rho, start=1)}
    if "L" in space:
        p["L"] = _clip(o.L, space["L"])
    else:
        p |= {f"L_{a}": _clip(v, space[f"L_{a}"]) for a, v in zip(AXES, o.L_axes, strict=True)}
    if "nu" in space:
        p["nu"] = _clip(c.nu, space["nu"])
    for a, f in zip(AXES, c.torque_cutoff, strict=True):
        if f"cutoff_{a}" in space:
            rng = space[f"cutoff_{a}"]
            p[f"cutoff_{a}"] = _clip(f, rng) if f > 0 else rng[1]
    for a, k in zip(AXES, c.rate_d, strict=True):
        if f"rated_{a}" in space:
            p[f"rated_{a}"] = _clip(k, space[f"rated_{a}"])
    order = list(space)
    return {k: float(p[k]) for k in sorted(p, key=order.index)}


def apply_params(start: Design, params: dict[str, float]) -> Design:
    """The start design with the searched parameters replaced (rounded to 4 significant
    digits: what a person would write in the design file, and what the C literals carry).
    kp, kd give k1 = kp eps_e^(1 - alpha1), k2 = kd eps_r^(1 - alpha2) at the (rounded)
    zone, themselves rounded."""
    def r4(v: float) -> float:
        return float(f"{v:.4g}")

    r = {k: r4(v) for k, v in params.items()}
    c = start.controller
    if "eps_e" in r:
        c = replace(c, linear_zone=(r["eps_e"], r["eps_r"]))
    if "kp_roll" in r:
        eps_e, eps_r = c.linear_zone
        k1 = tuple(r4(r[f"kp_{a}"] * eps_e ** (1.0 - c.alpha1)) for a in AXES)
        k2 = tuple(r4(r[f"kd_{a}"] * eps_r ** (1.0 - c.alpha2)) for a in AXES)
    else:
        k1 = tuple(r[f"k1_{a}"] for a in AXES)
        k2 = tuple(r[f"k2_{a}"] for a in AXES)
    c = replace(c, k1=k1, k2=k2)
    if "nu" in r:
        c = replace(c, nu=r["nu"])
    for prefix, key in PER_AXIS_KEYS.items():  # the searched axes; the others the start's
        if any(f"{prefix}_{a}" in r for a in AXES):
            c = replace(c, **{key: tuple(r.get(f"{prefix}_{a}", v) for a, v in
                                         zip(AXES, getattr(c, key), strict=True))})
    L = r["L"] if "L" in r else tuple(r[f"L_{a}"] for a in AXES)
    o = replace(start.observer, rho=(r["rho1"], r["rho2"], r["rho3"]), L=L)
    return replace(start, controller=c, observer=o, source="<tune candidate>")


def hover_torque_max(design: Design) -> tuple[float, float, float]:
    """The frame's hover torque per axis (the Actuators row's PASS bound), rounded down to 4
    significant digits (what the design file carries stays <= the bound)."""
    out = []
    for h in hover_torque(design.vehicle):
        h = float(h)
        step = 10.0 ** (math.floor(math.log10(h)) - 3)
        v = float(f"{math.floor(h / step) * step:.4g}")
        while v > h:  # floating-point rounding of the product
            v = float(f"{v - step:.4g}")
        out.append(v)
    return (out[0], out[1], out[2])


def candidate_base(start: Design, spec: TuneSpec) -> Design:
    """What every candidate is built on: the start, with ``torque_max`` the frame's hover
    torque when ``spec.torque_max == "hover"`` and ``observer.torque_input`` the spec's
    unless it is ``"design"``, and ``controller.rate_source`` "observer" on the spec's
    ``rate_observer`` axes."""
    if spec.torque_max not in TORQUE_MAX_CHOICES:
        raise TuneError(f"--torque-max {spec.torque_max!r}: must be one of "
                        f"{', '.join(TORQUE_MAX_CHOICES)}")
    if spec.torque_input not in TORQUE_INPUT_CHOICES:
        raise TuneError(f"--torque-input {spec.torque_input!r}: must be one of "
                        f"{', '.join(TORQUE_INPUT_CHOICES)}")
    base = start
    if spec.torque_max == "hover":
        base = replace(base, vehicle=replace(base.vehicle, torque_max=hover_torque_max(start)))
    if spec.torque_input != "design" and spec.torque_input != base.observer.torque_input:
        base = replace(base, observer=replace(base.observer, torque_input=spec.torque_input))
    _check_axes("--rate-observer", spec.rate_observer)
    if spec.rate_observer:
        src = tuple("observer" if a in spec.rate_observer else r
                    for a, r in zip(AXES, base.controller.rate_source, strict=True))
        base = replace(base, controller=replace(base.controller, rate_source=src))
    return base


def fixed_rows(base: Design, spec: TuneSpec) -> list[CheckResult]:
    """The check rows no candidate can change, computed once on the candidates' base: Actuators
    (the vehicle only) and, when nu is not searched, Reaching time (nu, mu and dt only)."""
    rows = [check_actuators(base)]
    if not spec.nu:
        rows.append(check_reaching(base))
    return rows


def exempt_warns(base: Design, spec: TuneSpec) -> tuple[str, ...]:
    """The WARN rows the search cannot avoid, which the WARN constraint then leaves out; with
    ``require_pass`` there are none: such a row is refused (TuneError) with its fix."""
    warns = [r for r in fixed_rows(base, spec) if r.verdict == Verdict.WARN]
    if warns and spec.require_pass:
        how = {ACTUATORS: "set vehicle.torque_max <= the hover torque in the design, or pass "
                          "--torque-max hover",
               REACHING: "search nu (drop --no-nu) or set controller.nu in the design"}
        raise TuneError("--require-pass: no candidate can PASS " + "; ".join(
            f"{r.check} ({r.fix}; {how[r.check]})" for r in warns))
    return tuple(r.check for r in warns)


# ----------------------------------------------------------------------------- evaluation


def mc_spec(plant: str, scenario: str, duration: float | None, controller: str = "ctsmbaadc"):
    """The Monte-Carlo of a candidate: ``designer simulate --montecarlo``'s around the plant
    preset (:func:`designer.sim.montecarlo.preset_spec`), the one ``controller`` only."""
    return preset_spec(plant, scenario=scenario, controllers=(controller,), duration=duration)


def evaluate(design: Design, spec: TuneSpec) -> dict:
    """Checks, then (if no FAIL) the Monte-Carlo per scenario and the preset's hover.  Plain
    data out (it crosses process boundaries): ``rejected`` (None or why), ``checks`` (rows as
    dicts), ``mc`` (scenario -> metric -> axis -> statistics), ``cycles_by_seed`` (per hover
    seed, per axis None or [Hz, N m]), ``cycles`` (per axis the worst of the seeds: None when
    none has a cycle, else the largest amplitude's), ``seconds``."""
    t0 = time.perf_counter()
    rows = [r.to_dict() for r in analysis.run_checks(design)]
    return judge(design, spec, rows, "ctsmbaadc", _margins, t0)


def judge(design: Design, spec: TuneSpec, rows: list[dict], controller: str,
          margins: Callable[[Design], dict[str, float]] | None = None,
          t0: float | None = None) -> dict:
    """:func:`evaluate` after the check rows ``rows`` (as dicts): rejected on a FAIL, else
    ``controller`` flown (the Monte-Carlo per scenario, the preset's hovers) and ``margins``
    of the design (none: {})."""
    t0 = time.perf_counter() if t0 is None else t0
    out: dict = {"rejected": None, "checks": rows, "mc": {}, "cycles": None}
    failed = [r["check"] for r in rows if r["verdict"] == "FAIL"]
    if failed:
        out["rejected"] = "check FAIL: " + ", ".join(failed)
    else:
        try:
            for s in spec.scenarios:
                mc = run_montecarlo(design, spec.flights, spec.seed,
                                    spec=mc_spec(spec.plant, s, spec.duration, controller))
                out["mc"][s] = mc["controllers"][controller]
            hov = get_scenario("hover")
            if spec.duration is not None:
                hov = replace(hov, duration=max(spec.duration, 8.0))
            by_seed = []
            for i in range(spec.hover_seeds):
                res = simulate_compiled(design, hov, plant_config(spec.plant), n=1,
                                        seed=spec.seed + i, record=True, controller=controller)
                peaks = limit_cycles(res)
                by_seed.append([None if p is None else [float(p.freq), float(p.amp)]
                                for p in (peaks or [None] * 3)])
            out["cycles_by_seed"] = by_seed
            out["cycles"] = worst_cycles(by_seed)
            out["margins"] = margins(design) if margins is not None else {}
        except Unstable as exc:
            out["rejected"] = f"diverged: {str(exc)[:200]}"
        except ValueError as exc:  # the core refuses the parameters
            out["rejected"] = f"refused: {str(exc)[:200]}"
    out["seconds"] = time.perf_counter() - t0
    return out


def worst_cycles(by_seed: list[list]) -> list:
    """Per axis, of the seeds' cycles ([Hz, N m] or None), the one of largest amplitude (the
    first seed's on a tie), None when no seed has one."""
    out = []
    for a in range(3):
        found = [s[a] for s in by_seed if s[a] is not None]
        out.append(max(found, key=lambda c: c[1]) if found else None)
    return out


def _margins(design: Design) -> dict[str, float]:
    """How far below their WARN thresholds the analytic check rows are, for the rows that
    expose a number (0 when met): the Small-signal gain row's rate-loop phase margin per axis,
    in units of its threshold.  A slope toward PASS for the sampler (a WARN row alone is only
    counted)."""
    short = sum(max(0.0, linear_zone.PM_WARN_DEG - r["pm"]) / linear_zone.PM_WARN_DEG
                for r in linear_zone.small_signal(design))
    return {linear_zone.NAME: float(short)}


def totals(ev: dict, stat: str) -> dict[str, dict[str, float]]:
    """Per scenario: the sums over the axes of the statistic of ISE and of motor IADU."""
    return {s: {"ise": sum(m["ise"][a][stat] for a in AXES),
                "iadu": sum(m["iadu_applied"][a][stat] for a in AXES)}
            for s, m in ev["mc"].items()}


def score(ev: dict, ref: dict, objective: Objective,
          torque_max: tuple[float, float, float], exempt: tuple[str, ...] = ()) -> dict:
    """Objective, its parts and the constraint values of an accepted evaluation against the
    start's (``ref``); ``exempt``: the WARN rows left out of the WARN constraint."""
    mine, base = totals(ev, objective.statistic), totals(ref, objective.statistic)
    ise = {s: mine[s]["ise"] / base[s]["ise"] for s in mine}
    iadu = {s: mine[s]["iadu"] / base[s]["iadu"] for s in mine}
    ise_r, iadu_r = float(np.mean(list(ise.values()))), float(np.mean(list(iadu.values())))
    warns = [r["check"] for r in ev["checks"] if r["verdict"] == "WARN"
             and r["check"] not in exempt]
    margins = ev.get("margins", {})
    warn_v = len(warns) + sum(margins.get(w, 0.0) for w in warns)
    cyc = ev["cycles"] or [None] * 3
    cycles = [AXES[i] for i, c in enumerate(cyc) if c is not None]
    # 0 without a cycle at any seed, else per axis 1 + the worst seed's amplitude in units of
    # 5 % of torque_max: the sampler ranks infeasible candidates by it, a slope toward none
    cycle_v = sum(1.0 + c[1] / (CYCLE_TORQUE_FRACTION * tmax)
                  for c, tmax in zip(cyc, torque_max, strict=True) if c is not None)
    return {"J": ise_r + objective.iadu_weight * iadu_r, "ise_ratio": ise_r,
            "iadu_ratio": iadu_r, "ise_by_scenario": ise, "iadu_by_scenario": iadu,
            "warns": warns, "all_pass": all(r["verdict"] == "PASS" for r in ev["checks"]),
            "cycle_axes": cycles,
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
    exempt: tuple[str, ...] = ()  # WARN rows left out of the WARN constraint (fixed_rows)
    law: str | None = None  # the law whose rows were searched (None: the paper's)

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


@dataclass(frozen=True)
class Problem:
    """What :func:`run_tune` searches: the space, the candidates' base, the WARN rows left out
    of the WARN constraint, the first candidates (the start's point first), how a point
    becomes a design (``apply(base, params)``) and how a design is judged (``evaluate``, a
    plain function a Dask worker runs); ``start`` is the design flown as the start when it is
    not the one given (a law's with its rule rows set), ``law`` the law searched (None: the
    paper's, :func:`paper_problem`; any other: :func:`designer.tune_law.law_problem`)."""

    space: dict[str, tuple[float, float]]
    base: Design
    exempt: tuple[str, ...]
    first: tuple[dict[str, float], ...]
    apply: Callable[[Design, dict[str, float]], Design]
    evaluate: Callable[[Design, TuneSpec], dict]
    start: Design | None = None
    law: str | None = None


def paper_problem(start: Design, spec: TuneSpec) -> Problem:
    """The search of the paper's law's gains (the module docstring)."""
    space = search_space(start, spec)
    base = candidate_base(start, spec)
    exempt = exempt_warns(base, spec)  # TuneError under require_pass when one is unavoidable
    first = [start_params(start, space)]
    if "eps_e" in space and spec.budget > 1:
        first.append(start_params(start, space, ZONE_WARM_START))
    return Problem(space, base, exempt, tuple(first), apply_params, evaluate)


def _evaluate_all(designs: list[Design], spec: TuneSpec, client,  # noqa: ANN001
                  fn: Callable[[Design, TuneSpec], dict] = evaluate) -> list[dict]:
    if client is None:
        return [fn(d, spec) for d in designs]
    futures = client.map(fn, designs, [spec] * len(designs), pure=False)
    try:
        return client.gather(futures)
    except KeyboardInterrupt:
        settle(client, futures)  # the batch in flight finishes, then the search stops
        raise
    finally:
        client.cancel(futures)


@contextlib.contextmanager
def ctrl_c(raise_first: bool) -> Iterator[threading.Event]:
    """A Ctrl-C during the search as an event set (the search ends after the batch in
    flight) rather than only a KeyboardInterrupt raised wherever the main thread is: one raised
    inside a finalizer or a garbage-collector callback (distributed's GCDiagnosis, a Future's
    ``__del__``) is printed and dropped by Python, and the search ran on to its budget.  With
    ``raise_first`` (the search in this process) the first Ctrl-C raises too, as before, the
    event stopping the search should that exception be dropped; without it (a Dask client: this
    process only waits for the batch) the first only sets the event, a second raises.  Only
    Python's own SIGINT handler, in the main thread, is replaced (and restored): an ignored
    SIGINT (a background job, nohup) or a program's own handler is left alone."""
    stop = threading.Event()
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield stop
        return

    def handler(signum: int, frame: object) -> None:  # noqa: ARG001 - signal's signature
        again = stop.is_set()
        stop.set()
        if raise_first or again:
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def run_tune(start: Design, spec: TuneSpec, client=None,  # noqa: ANN001 - a dask Client
             progress: bool = False,
             on_batch: Callable[[TuneResult], None] | None = None,
             problem: Problem | None = None) -> TuneResult:
    """The search (see the module docstring) of ``problem`` (default :func:`paper_problem`).
    A Ctrl-C (:func:`ctrl_c`) or a KeyboardInterrupt stops it after the candidates already
    evaluated (on a Dask client, after the batch in flight): the result then has
    ``interrupted`` set; one before the start design is evaluated is a KeyboardInterrupt.
    Raises TuneError when the start design cannot be flown (its metrics are the objective's
    reference)."""
    if min(spec.budget, spec.batch, spec.flights, spec.hover_seeds) < 1:
        raise TuneError("budget, batch, flights and hover seeds must be >= 1")
    with ctrl_c(raise_first=client is None) as stop:
        return _run_tune(start, spec, client, progress, on_batch, problem, stop)


def _run_tune(start: Design, spec: TuneSpec, client, progress: bool,  # noqa: ANN001
              on_batch: Callable[[TuneResult], None] | None, problem: Problem | None,
              stop: threading.Event) -> TuneResult:
    """:func:`run_tune`'s search, ended early by ``stop`` (set by a Ctrl-C) or a
    KeyboardInterrupt."""
    import optuna

    t_start = time.perf_counter()
    problem = paper_problem(start, spec) if problem is None else problem
    space, base, exempt = problem.space, problem.base, problem.exempt
    flown = problem.start if problem.start is not None else start
    ev0 = _evaluate_all([flown], spec, client, problem.evaluate)[0]
    if stop.is_set():  # nothing to keep yet
        raise KeyboardInterrupt
    if not ev0["mc"] or ev0["cycles"] is None:
        what = "design" if problem.law is None else f"design (law {problem.law})"
        raise TuneError(f"{start.source}: the start {what} cannot be flown on the {spec.plant} "
                        f"preset ({ev0['rejected']}): its results are the objective's "
                        "reference; start from a design that flies")
    tmax = base.vehicle.torque_max
    s0 = score(ev0, ev0, spec.objective, tmax, exempt)
    start_c = Candidate(-1, problem.first[0], flown, ev0, s0)
    result = TuneResult(start_c, [], spec, space, exempt=exempt, law=problem.law)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    dists = {k: optuna.distributions.FloatDistribution(lo, hi, log=True)
             for k, (lo, hi) in space.items()}
    with warnings.catch_warnings():  # multivariate TPE is "experimental" in optuna's words
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        sampler = optuna.samplers.TPESampler(
            seed=spec.seed, multivariate=True, constant_liar=True,
            n_startup_trials=min(10, max(1, spec.budget // 4)))
    study = optuna.create_study(direction="minimize", sampler=sampler)
    for first in problem.first:  # the sampler starts at the start's gains (and warm starts)
        study.enqueue_trial(first)
    bar = tqdm(total=spec.budget, desc="tune", unit="cand", file=sys.stderr,
               disable=not progress, dynamic_ncols=True)
    try:
        while len(result.candidates) < spec.budget and not stop.is_set():
            k = min(spec.batch, spec.budget - len(result.candidates))
            trials = [study.ask(dists) for _ in range(k)]
            params = [dict(t.params) for t in trials]
            designs = [problem.apply(base, p) for p in params]
            evs = _evaluate_all(designs, spec, client, problem.evaluate)
            for t, p, d, ev in zip(trials, params, designs, evs, strict=True):
                sc = None if ev["rejected"] else score(ev, ev0, spec.objective, tmax, exempt)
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
    result.interrupted = result.interrupted or (stop.is_set()
                                                and len(result.candidates) < spec.budget)
    result.seconds = time.perf_counter() - t_start
    return result
