"""The equal-effort rule: the rivals' gains, tuned to CTSMBAADC's ISE on the plant and the
scenario they are judged on, and the controllers by name with those gains.

The rival families themselves (one bandwidth parameter omega per axis) are
:func:`designer.sim.controllers.build_rival`'s; tuning flies them, on the compiled kernel
(rigid plants) or the numpy path (the Euler plant), so this module sits above both.  Results
are cached in this process and on disk (``<cache dir>/rivals/``, :mod:`designer.cache`).

A user's law (registered, :func:`designer.sim.cstep.design_law`) flies its own gains: the
design's section of the law, else the law's ``values`` (given nothing).  Only a user law with
an ``omega`` row left to a rule outside the law (no ``value``) and not set by the design is
tuned, by the same rule as a rival (:func:`tune_law`: its generated C flown over the same
grid of omega against the same target), in this process only: its source is not the
package's, so no disk cache key covers it.  Which rows the rule gives is the law's
:meth:`designer.laws.base.Law.rule_rows`, the one rule of every command: :func:`rule_given` is
what `check`, `generate` and `tune --law` ask of it, :func:`tuned_omega` what `simulate` flies
(None for a rival whose omega the design sets).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from designer import cache, laws
from designer.design import Design, content_digest
from designer.laws.base import Law
from designer.sim.controllers import (
    CTSMBAADC,
    NAMES,
    RIVALS,
    Controller,
    CTSMBAADCFeedForward,
    LawOracle,
    PX4Cascade,
    build_rival,
)
from designer.sim.cstep import (
    CONTROLLERS,
    LAW_OF,
    CCoreController,
    flies,
    law_of,
    needs_omega,
    param_vector,
)
from designer.sim.kernel import simulate_compiled
from designer.sim.plants import PlantConfig, ideal_config
from designer.sim.scenarios import Disturbance, Scenario, load_steps, stabilisation
from designer.sim.simulate import simulate

TUNE_DISTURBANCE = 0.2  # ideal rule: constant torque of 20 % of torque_max per axis
SETTLE_BAND = 0.02  # ideal rule: settling band, fraction of the initial error
TUNE_DURATION = 4.0  # s, the ideal rule's window
OMEGA_RANGE = (0.2, 60.0)  # rad/s, searched bandwidths
TUNE_SEED = 0  # noise of the tuning flights (the same for every rival)


@dataclass(frozen=True)
class TuningSetup:
    """Where the equal-effort rule tunes: a plant and a scenario, over the scenario's full
    metric window, with the noise of ``seed``.  ``judged_setup`` is a run's own plant and
    scenario; ``ideal_setup`` the former rule (ideal Euler plant, 4 s disturbed
    stabilisation)."""

    plant: PlantConfig
    scenario: Scenario
    seed: int = TUNE_SEED
    label: str = ""


def ideal_setup() -> TuningSetup:
    """The former rule's tuning flight: the [20, -20, 15] deg stabilisation on the ideal
    Euler plant with a constant TUNE_DISTURBANCE * torque_max on every axis, 4 s (the
    disturbance is set per design in :func:`tuning_scores`)."""
    return TuningSetup(ideal_config("euler"), replace(stabilisation(), duration=TUNE_DURATION),
                       label="ideal")


def judged_setup(plant: PlantConfig | None = None, scenario: Scenario | None = None,
                 seed: int = TUNE_SEED) -> TuningSetup:
    """The plant and scenario a rival is judged on (default: the realistic rigid plant and the
    Table II load scenario), its metric window whole."""
    sc = load_steps() if scenario is None else scenario
    return TuningSetup(PlantConfig() if plant is None else plant, sc, seed, label="judged")


@dataclass(frozen=True)
class RivalGains:
    """Per-axis bandwidth parameter of each rival, the matched ISE and the settling times."""

    omega: dict[str, tuple[float, float, float]]
    target_ise: tuple[float, float, float]
    achieved_ise: dict[str, tuple[float, float, float]]
    target_settling: tuple[float, float, float]
    achieved_settling: dict[str, tuple[float, float, float]]
    setup: str = "judged"  # which rule: "judged" (the run's plant and scenario) or "ideal"
    scenario: str = "load"
    plant: str = "rigid"  # PlantConfig.kind here; run_simulation records the preset's label


def make_controller(name: str, design: Design, n: int, setup: TuningSetup | None = None,
                    omega: np.ndarray | None = None) -> Controller:
    """A controller by name (see :data:`NAMES`, or a registered user law: its numpy oracle,
    else its C core in double) for N flights, rivals tuned by the rule on ``setup`` (default
    :func:`judged_setup`); a user law's ``omega`` (3,), when given, in place of its
    :func:`tuned_omega`."""
    if name == "ctsmbaadc":
        return CTSMBAADC(design, n)
    if name == "ctsmbaadc_ff":
        return CTSMBAADCFeedForward(design, n)
    if name == "px4":
        return PX4Cascade(design, n)
    if is_user_law(name):
        law = law_of(name)
        omega = tuned_omega(design, name, setup) if omega is None else omega
        if law.oracle is not None:
            return LawOracle(design, n, law, np.array(param_vector(name, design, omega)))
        return CCoreController(design, n, precision="f64", controller=name, omega=omega)
    if name not in NAMES:
        raise KeyError(f"unknown controller {name!r}: choose from {', '.join(NAMES)}")
    gains = tune_rivals(design, setup)
    return build_rival(name, design, n, np.array(gains.omega[name]))


def is_user_law(name: str) -> bool:
    """Whether ``name`` is a registered user law the simulator flies (not a built-in
    controller)."""
    return name not in NAMES and flies(name)


def tuning_scores(design: Design, name: str, setup: TuningSetup,
                  omega: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(ISE, settling time), each (N, 3), of ``name`` on the setup's scenario and plant, one
    flight per row of ``omega`` (N, 3) (a rival's bandwidths; None for ``ctsmbaadc_ff``),
    all with the setup's seed; diverged flights score inf.  Rigid plants run on the
    compiled kernel (per-flight gains), the Euler plant on the numpy path.  The ideal rule
    adds its constant disturbance and measures settling to SETTLE_BAND of the initial
    error; the judged rule to 0.1 deg."""
    sc = setup.scenario
    if setup.label == "ideal":
        tau = tuple(TUNE_DISTURBANCE * x for x in design.vehicle.torque_max)
        sc = replace(sc, disturbances=(Disturbance(0.0, tau),))
        band = SETTLE_BAND * np.abs(np.array(sc.initial_attitude))
    else:
        band = np.deg2rad(0.1)
    n = 1 if omega is None else int(omega.shape[0])
    if setup.plant.kind == "rigid":  # one flight per gain set: every one sees the same noise
        parts = [simulate_compiled(design, sc, setup.plant, n=1, seed=setup.seed, check=False,
                                   settle_band=band, controller=name,
                                   rival_omega=None if omega is None else omega[j:j + 1])
                 for j in range(n)]
        ise = np.concatenate([p.acc.ise for p in parts])
        ts = np.concatenate([p.acc.last_outside for p in parts])
        bad = np.array([p.extra["unstable"].size > 0 for p in parts])
        return np.where(bad[:, None], np.inf, ise), np.where(bad[:, None], np.inf, ts)
    else:
        if omega is None:
            ctrl = CTSMBAADCFeedForward(design, n)
        elif is_user_law(name):  # its generated C, as the rigid plant's tuning flies it
            ctrl = CCoreController(design, n, controller=name, omega=omega)
        else:
            ctrl = build_rival(name, design, n, omega)
        res = simulate(design, sc, ctrl, setup.plant, n=n, seed=setup.seed, record=False,
                       check=False, settle_band=band)
    diverged = np.zeros((n, 1), dtype=bool)
    diverged[res.extra["unstable"]] = True
    ts = res.acc.last_outside
    if setup.label == "ideal":
        ts = np.where(res.acc.max_error_late > band, np.inf, ts)
    return np.where(diverged, np.inf, res.acc.ise), np.where(diverged, np.inf, ts)


_TUNED: dict[tuple, RivalGains] = {}


def tuning_content(design: Design) -> dict:
    """What the equal-effort rule's result depends on of ``design``: its content
    (:meth:`Design.to_dict`) but the ``law`` it names.  The rule flies CTSMBAADC and the
    rivals' cores only, whatever law the design names (``law`` reaches those flights only as
    the design's digest in the generated C's provenance comment); the law sections'
    ``law_values`` stay (a rival's core reads its own section's rows), and a user law's own
    tuning (:func:`tune_law`) is keyed on the law too.  So ``generate --law X`` for the five
    laws of one design tunes once, not five times."""
    content = design.to_dict()
    content.pop("law", None)
    return content


def rival_key(design: Design, setup_key: str) -> str:
    """The cache key of the equal-effort rule's result for ``design`` (its
    :func:`tuning_content`) on a tuning setup (``setup_key``: its label, seed, plant and
    scenario); the package's sources and the library versions are in every key
    (:func:`designer.cache.entry_key`)."""
    return cache.entry_key({"kind": "rivals", "design": tuning_content(design),
                            "setup": setup_key})


def _setup_key(design: Design, setup: TuningSetup) -> tuple:
    """The in-process key of the rule's result: the digest of the design's
    :func:`tuning_content` and the setup (label, seed, plant, scenario)."""
    return (content_digest(tuning_content(design)), setup.label, setup.seed, repr(setup.plant),
            repr(setup.scenario))


def tune_rivals(design: Design, setup: TuningSetup | None = None) -> RivalGains:
    """The equal-effort rule: match CTSMBAADC's ISE, axis by axis, on the setup's plant and
    scenario (default :func:`judged_setup`: the plant and the full window a rival is judged
    on; :func:`ideal_setup`: the former 4 s ideal-plant rule).  Cached per design (its
    :func:`tuning_content`: not the law it names) and setup, in this process and on disk
    (:func:`rival_key`: that content, the setup, the package's sources and the library
    versions), so a second ``designer simulate`` of the same design, or a design naming
    another law, skips the grid.

    Each rival is a one-parameter family in a bandwidth omega (rad/s) per axis -- BSSMC
    c1 = c2 = omega; TC L = omega^3; ANFTSMC a2 = omega^-1.5, ks = omega^2 -- with its robust
    terms sized for the same disturbance bound D = 25 % of torque_max / J and smoothing layers
    of the same 40 rad/s small-signal bandwidth.  omega is the *smallest* value (least
    aggressive) whose ISE is no larger than CTSMBAADC's on that axis (the best achievable if
    none matches), found by a coarse then a fine log grid; on a rigid plant every flight of
    the grid is flown alone with the setup's seed, so every candidate (and the target) sees
    the same noise, and the achieved ISE is the grid's.  The target is CTSMBAADC fed the
    scenario's exact reference (``ctsmbaadc_ff``), as the rivals are.
    """
    setup = judged_setup() if setup is None else setup
    key = _setup_key(design, setup)
    if key in _TUNED:
        return _TUNED[key]
    path = cache.folder("rivals") / f"{rival_key(design, repr(key[1:]))}.json"
    res = _gains_from_json(cache.read_json(path))  # None when missing or malformed
    if res is None:
        res = _tune_rivals(design, setup)
        cache.write_json(path, asdict(res))
    _TUNED[key] = res
    return res


def tuned_omega(design: Design, name: str, setup: TuningSetup | None = None
                ) -> np.ndarray | None:
    """The bandwidths (3,) the equal-effort rule gives the rival ``name`` on ``setup``
    (default :func:`judged_setup`), what :func:`designer.sim.kernel.simulate_compiled` takes as
    ``rival_omega``; for a user law, its :func:`tune_user_law` where :func:`law_tuned`; None
    for a controller the rule does not tune (CTSMBAADC, PX4, a user law with its own gains)."""
    if name in RIVALS:
        if not needs_omega(name, design):  # the design's section of the law sets it
            return None
        return np.array(tune_rivals(design, setup).omega[name])
    if law_tuned(design, name):
        return np.array(tune_user_law(design, name, setup).omega[name])
    return None


def rule_given(design: Design, law: Law, setup: TuningSetup | None = None,
               alone: bool = False) -> dict[str, tuple[float, ...]]:
    """What the equal-effort rule gives ``law`` (a built-in law or a user's) for ``design``:
    the rows of :meth:`designer.laws.base.Law.rule_rows` (the one rule every command applies),
    ``{"omega": ...}`` on ``setup`` (default :func:`judged_setup`: what `designer simulate
    --scenario load` flies), or ``{}`` when the design sets them or the law has none.  A
    built-in rival's is :func:`tune_rivals`'s (cached on disk), any other law's, and with
    ``alone`` a rival's too, its own grid (:func:`tune_law`: the same omega, as every rival's
    grid is its own, without tuning the other rivals); a user law is registered to be flown
    (ValueError for a name the simulator's own controllers have)."""
    rows = law.rule_rows(design)
    if not rows:
        return {}
    name = controller_of(law)
    omega = (tune_rivals(design, setup).omega[name] if name in RIVALS and not alone
             else tune_law(design, name, setup).omega[name])
    return {"omega": tuple(float(x) for x in omega)}


def controller_of(law: Law) -> str:
    """The simulator's name of the controller flying ``law``'s core: a built-in law's
    (``px4`` for ``px4_cascade``), else the user law's own name, registered (ValueError when a
    controller of the simulator has it)."""
    for sim, name in LAW_OF.items():
        if laws.LAWS.get(name) is law:
            return sim
    if law.name in CONTROLLERS:
        raise ValueError(f"law {law.name!r}: the simulator has a controller of that name "
                         f"already ({', '.join(CONTROLLERS)}): give the law a name of its own")
    return laws.register(law).name


def law_tuned(design: Design, name: str) -> bool:
    """Whether the user law ``name`` is tuned by the equal-effort rule: it has an ``omega``
    row left to a rule outside the law that the design's section of the law does not set
    (:func:`designer.sim.cstep.needs_omega`)."""
    return is_user_law(name) and needs_omega(name, design)


_LAW_TUNED: dict[tuple, RivalGains] = {}


def tune_user_law(design: Design, name: str, setup: TuningSetup | None = None) -> RivalGains:
    """The equal-effort rule of :func:`tune_rivals` for the registered user law ``name``
    whose ``omega`` the design leaves out (:func:`law_tuned`): :func:`tune_law`."""
    return tune_law(design, name, setup)


def tune_law(design: Design, name: str, setup: TuningSetup | None = None) -> RivalGains:
    """The equal-effort rule of :func:`tune_rivals` for the one controller ``name`` flying a
    law core (a rival alone, or a registered user law): its generated C core flown over the
    same grids of omega on the same setup (default :func:`judged_setup`) against the same
    target, the smallest omega per axis whose ISE is no larger than CTSMBAADC's (fed the
    exact reference).  Cached in this process, on the law object and the setup."""
    setup = judged_setup() if setup is None else setup
    key = (law_of(name), *_setup_key(design, setup))
    if key not in _LAW_TUNED:
        _LAW_TUNED[key] = _tune_rivals(design, setup, (name,))
    return _LAW_TUNED[key]


def merged_gains(first: RivalGains | None, more: RivalGains) -> RivalGains:
    """``first``'s tuned controllers and ``more``'s in one record (the same setup's)."""
    if first is None:
        return more
    return replace(first, omega={**first.omega, **more.omega},
                   achieved_ise={**first.achieved_ise, **more.achieved_ise},
                   achieved_settling={**first.achieved_settling, **more.achieved_settling})


def _gains_from_json(doc: dict | None) -> RivalGains | None:
    """A RivalGains from its cache entry (``asdict``), None when the entry is malformed."""
    try:
        three = lambda v: tuple(float(x) for x in v)  # noqa: E731
        per = lambda d: {str(k): three(v) for k, v in d.items()}  # noqa: E731
        out = RivalGains(per(doc["omega"]), three(doc["target_ise"]), per(doc["achieved_ise"]),
                         three(doc["target_settling"]), per(doc["achieved_settling"]),
                         setup=str(doc["setup"]), scenario=str(doc["scenario"]),
                         plant=str(doc["plant"]))
    except (KeyError, TypeError, ValueError, AttributeError):
        return None
    return out if set(out.omega) == set(RIVALS) else None


def _tune_rivals(design: Design, setup: TuningSetup,
                 names: tuple[str, ...] = RIVALS) -> RivalGains:
    """:func:`tune_rivals` without its caches: the grid search itself (of ``names``)."""
    target, target_ts = tuning_scores(design, "ctsmbaadc_ff", setup)
    target, target_ts = target[0], target_ts[0]
    out, achieved, achieved_ts = {}, {}, {}
    m = 24
    for name in names:
        lo, hi = np.full(3, OMEGA_RANGE[0]), np.full(3, OMEGA_RANGE[1])
        for _ in range(2):
            grid = lo[None, :] * (hi / lo)[None, :] ** np.linspace(0.0, 1.0, m)[:, None]
            ise, _ = tuning_scores(design, name, setup, grid)
            ok = ise <= target[None, :]
            first = np.where(ok.any(axis=0), np.argmax(ok, axis=0), np.argmin(ise, axis=0))
            best = grid[first, np.arange(3)]
            prev = grid[np.maximum(first - 1, 0), np.arange(3)]
            lo, hi = np.where(ok.any(axis=0) & (first > 0), prev, best / 1.2), best
        ise, ts = tuning_scores(design, name, setup, best[None, :])
        out[name] = tuple(float(x) for x in best)
        achieved[name] = tuple(float(x) for x in ise[0])
        achieved_ts[name] = tuple(float(x) for x in ts[0])
    return RivalGains(out, tuple(float(x) for x in target), achieved,
                      tuple(float(x) for x in target_ts), achieved_ts, setup=setup.label,
                      scenario=setup.scenario.name, plant=setup.plant.kind)
