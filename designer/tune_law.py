"""`designer tune --law NAME|FILE`: the search of :mod:`designer.tune` over the rows of a law
other than the paper's (a built-in rival, PX4's cascade, or a user's law).

What is searched (:func:`law_rows`): rows of the law's own design section (``[bssmc]``: design
key ``<law>.<row>``, no ``value`` of the design), ``--rows`` naming them; by default the rows a
rule outside the law gives it (:meth:`designer.laws.base.Law.rule_rows`' rows: a rival's
bandwidth ``omega`` per axis, its other rows following from omega by the law's ``values``, as
the equal-effort rule sizes them), else every row of the section.  Each element is log-uniform
in :data:`LAW_RANGE` times the start's value, within the row's own range.

The start (:func:`law_problem`) is the design as `designer simulate` flies it: the rows the
design file leaves to the rule are the equal-effort rule's, tuned on the tune's plant preset
and Table II's load scenario (:func:`designer.sim.rival_tuning.rule_given`: what `designer
simulate --plant P --scenario load` flies), and written into the law's
section of the start, so that every candidate sets every searched row.  A candidate is judged
as one of the paper's law (:func:`designer.tune.judge`): the rows of any law
(:func:`designer.analysis.law_checks.check_law`; a FAIL rejects it), the law's generated C core
flown in the preset's Monte-Carlo and hovers; the objective and the constraints are the
paper's search's, without the Small-signal gain margin (a row of the paper's law).  The WARN
rows no candidate can change are Actuators and Loop timing (the vehicle and the loop only).

A law whose rows the search cannot take is refused before any flight (:class:`TuneError`,
naming the law and why): no row of its own section, a ``--rows`` naming none of them, a row
whose start is 0 (its range may reach 0, as PX4's I and D gains do, but a log-uniform search
around the start needs a start > 0: :func:`law_problem`), and the options of the paper's law's
search (:data:`PAPER_ONLY`).
"""

from __future__ import annotations

import time
from dataclasses import replace

from designer.analysis.actuators import check_actuators
from designer.analysis.law_checks import check_law
from designer.analysis.loop_timing import check_loop_timing
from designer.analysis.result import Verdict
from designer.design import AXES, Design
from designer.laws import LAWS, loading
from designer.laws.base import RULE_ROWS, Law
from designer.parameters import AXIS_SUFFIXES, Param
from designer.sim.cstep import design_law
from designer.sim.rival_tuning import controller_of, judged_setup, rule_given
from designer.sim.run import plant_config
from designer.sim.scenarios import get_scenario
from designer.tune import Problem, TuneError, TuneSpec, candidate_base, judge

LAW_RANGE = (0.25, 4.0)  # a searched row's range, factors of the start's value (log-uniform)
# TuneSpec fields of the paper's law's search only -> the option that sets them
PAPER_ONLY = {"gains": "--gains", "linear_zone": "--no-linear-zone", "nu": "--no-nu",
              "torque_input": "--torque-input", "rate_observer": "--rate-observer",
              "cutoff_axes": "--torque-cutoff", "cutoff_range": "--cutoff-range",
              "rate_d_axes": "--rate-d", "rate_d_range": "--rate-d-range",
              "L_range": "--L-range", "zone_range": "--zone-range",
              "L_per_axis": "--L-per-axis", "kp_range": "--kp-range", "kd_range": "--kd-range"}


def own_rows(law: Law) -> tuple[Param, ...]:
    """The rows of the law's own design section (``[<law>]``), which a design file may set."""
    return tuple(p for p in law.params
                 if p.value is None and p.design_key == f"{law.name}.{p.name}")


def refuse_paper_options(law: Law, spec: TuneSpec) -> None:
    """TuneError naming every option of the paper's law's search that ``spec`` sets."""
    default = TuneSpec()
    given = [opt for f, opt in PAPER_ONLY.items() if getattr(spec, f) != getattr(default, f)]
    if given:
        raise TuneError(f"tune --law {law.name}: {', '.join(given)} "
                        f"{'is an option' if len(given) == 1 else 'are options'} of the paper's "
                        f"law's search (k1, k2, rho, L, nu, linear_zone); law {law.name} is "
                        f"searched over the rows of its section [{law.name}] (--rows)")


def law_rows(law: Law, rows: tuple[str, ...] = ()) -> tuple[Param, ...]:
    """The rows searched (the module docstring); TuneError when the law has none the search
    can take, naming the law and why."""
    own = own_rows(law)
    if not own:
        fixed = ", ".join(p.name for p in law.params)
        raise TuneError(f"tune --law {law.name}: law {law.name} has no row of its own design "
                        f"section [{law.name}] to search: its rows ({fixed}) are all the "
                        "design's values (vehicle, loop), which the search does not change")
    names = [p.name for p in own]
    unknown = [r for r in rows if r not in names]
    if unknown or len(set(rows)) != len(rows):
        raise TuneError(f"--rows {','.join(rows)}: law {law.name}'s searchable rows are "
                        f"{', '.join(names)} (each once)")
    chosen = ([p for p in own if p.name in rows] if rows else
              [p for p in own if p.name in RULE_ROWS] or list(own))
    return tuple(chosen)


def _element(p: Param, i: int) -> str:
    """A searched element's name: ``omega_roll``, ``rate_d_pitch``, ``yaw_weight``,
    ``coef3`` (per axis where the row's PX4 suffixes are the axes')."""
    if p.size == 1:
        return p.name
    per_axis = tuple(p.suffixes) == AXIS_SUFFIXES[:p.size]
    return f"{p.name}_{AXES[i]}" if per_axis else f"{p.name}{i + 1}"


def _rule_setup(spec: TuneSpec):  # noqa: ANN202 - a designer.sim.rival_tuning.TuningSetup
    """Where the start's rule rows are tuned: the tune's preset and Table II's load scenario
    (the equal-effort rule's own, :func:`designer.sim.rival_tuning.judged_setup`), with the
    spec's duration override."""
    sc = get_scenario("load")
    if spec.duration is not None:
        sc = replace(sc, duration=spec.duration, metric_window=None)
    return judged_setup(plant_config(spec.plant), sc)


def _with_values(design: Design, values: dict[str, tuple[float, ...]]) -> Design:
    """The design with these law-section values (design key -> values) set."""
    merged = dict(design.law_values) | values
    return replace(design, law_values=tuple(sorted(merged.items())))


def _naming(design: Design, law: Law) -> Design:
    """The design naming ``law``: a built-in law by its name, a user's by the absolute path
    of its file (candidates have no file of their own to be relative to; a Dask worker loads
    the law from it), else by its name (an entry point's)."""
    path = None if law.name in LAWS else loading.source_of(law)
    return replace(design, law=law.name if path is None else str(path))


def _law(design: Design) -> Law:
    """The law a candidate flies: a built-in one, else the registered user law (loaded once
    per process from the file the design names)."""
    law = LAWS.get(design.law) or design_law(design)
    if law is None:
        raise TuneError(f"{design.source}: law {design.law!r}: not a law other than the "
                        "paper's")
    return law


def evaluate_law(design: Design, spec: TuneSpec) -> dict:
    """:func:`designer.tune.evaluate` of a law's candidate: its rows (every searched row set
    by the design), then its generated C core flown."""
    t0 = time.perf_counter()
    law = _law(design)
    rows = [r.to_dict() for r in check_law(design, law, {})]
    return judge(design, spec, rows, controller_of(law), None, t0)


def law_problem(start: Design, law: Law, spec: TuneSpec) -> Problem:
    """The search of ``law``'s rows from the design ``start`` (the module docstring); the
    refusals first, before any flight."""
    refuse_paper_options(law, spec)
    chosen = law_rows(law, spec.rows)
    if min(spec.budget, spec.batch, spec.flights, spec.hover_seeds) < 1:
        raise TuneError("budget, batch, flights and hover seeds must be >= 1")
    base = _naming(candidate_base(start, spec), law)
    controller_of(law)  # a user law registered, so that the simulator flies it by name
    given = rule_given(base, law, _rule_setup(spec), alone=True)  # the equal-effort rule's
    keys = {p.name: p.design_key for p in law.params}
    base = _with_values(base, {keys[k]: tuple(float(x) for x in v) for k, v in given.items()})
    blocks = law.param_layout.split(law.param_vector(base, {}))
    space: dict[str, tuple[float, float]] = {}
    first: dict[str, float] = {}
    for p in chosen:
        for i, v in enumerate(blocks[p.name]):
            v = float(v)
            lo, hi = max(p.lo, v * LAW_RANGE[0]), min(p.hi, v * LAW_RANGE[1])
            if not 0 < lo < hi:
                raise TuneError(f"tune --law {law.name}: cannot search {p.design_key}: the "
                                f"start's value {v:g} gives the range [{lo:g}, {hi:g}] within "
                                f"[{p.lo:g}, {p.hi:g}]; set a value > 0 in [{law.name}]")
            space[_element(p, i)] = (lo, hi)
            first[_element(p, i)] = min(max(v, lo), hi)
    fixed = [r for r in (check_actuators(base), check_loop_timing(base))  # of check_law's rows
             if r.verdict == Verdict.WARN]
    if fixed and spec.require_pass:
        raise TuneError(f"--require-pass: law {law.name}: no candidate can PASS " + "; ".join(
            f"{r.check} ({r.fix})" for r in fixed))

    def apply(b: Design, params: dict[str, float]) -> Design:
        vals = {p.design_key: tuple(float(f"{params[_element(p, i)]:.4g}")
                                    for i in range(p.size)) for p in chosen}
        return replace(_with_values(b, vals), source="<tune candidate>")

    return Problem(space, base, tuple(r.check for r in fixed), (first,), apply, evaluate_law,
                   start=replace(base, source=start.source), law=law.name)


__all__ = ["LAW_RANGE", "PAPER_ONLY", "evaluate_law", "law_problem", "law_rows", "own_rows",
           "refuse_paper_options"]
