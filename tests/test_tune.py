"""`designer tune`: the objective and search space, a rejected candidate is never simulated nor
a result, the search is seeded and gives the same result in process and on a two-worker Dask
LocalCluster, Ctrl-C keeps (and writes) the best so far, the outputs and the exit codes.

Most tests replace the evaluation by a fast analytic stand-in (the search's mechanics); one
runs the real evaluation (checks + Monte-Carlo of the generated C) on tiny flights.  The
must-show search on the SIH preset is `-m slow`."""

from __future__ import annotations

import json
import tomllib
from dataclasses import replace
from pathlib import Path

import pytest

import designer.tune as tune
import designer.tune_report as tune_report
from designer.analysis.actuators import check_actuators
from designer.analysis.reaching import check_reaching
from designer.analysis.result import Verdict
from designer.cli import main
from designer.design import AXES, default_design, design_to_toml, load_design
from designer.geometry import hover_torque
from designer.tune import Objective, TuneError, TuneSpec, run_tune
from designer.tune_report import write_outputs

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "ulog"


def test_objective_parse() -> None:
    assert Objective.parse("ise") == Objective(0.0, "p95")
    assert Objective.parse("ISE + 0.3*iadu", "max") == Objective(0.3, "max")
    assert Objective.parse("ise+iadu").iadu_weight == 1.0
    assert Objective.parse("ise+1e-1*iadu").iadu_weight == pytest.approx(0.1)
    for bad in ("", "iadu", "ise-0.2*iadu", "ise+x*iadu", "ise+0.2*iadu+1"):
        with pytest.raises(TuneError, match="--objective"):
            Objective.parse(bad)
    with pytest.raises(TuneError, match="--statistic"):
        Objective.parse("ise", "p99")


def test_search_space_contains_the_start_and_round_trips() -> None:
    d = default_design()
    space = tune.search_space(d, TuneSpec())
    names = [f"k1_{a}" for a in AXES] + [f"k2_{a}" for a in AXES] + ["rho1", "rho2", "rho3", "L"]
    assert names == list(space)[:10]
    assert ("eps_e" in space) == tune.has_linear_zone()
    assert "eps_e" not in tune.search_space(d, TuneSpec(linear_zone=False))
    assert "nu" in space and "nu" not in tune.search_space(d, TuneSpec(nu=False))
    p = tune.start_params(d, space)
    for k, v in p.items():
        lo, hi = space[k]
        assert lo <= v <= hi, k
    back = tune.apply_params(d, p)
    assert back.controller.k1 == d.controller.k1 and back.controller.k2 == d.controller.k2
    assert back.observer == d.observer and back.vehicle == d.vehicle and back.loop == d.loop
    # Table I's nu = 0.001 lies below the range: clipped to its lower end, where the Reaching
    # time row starts to pass (and just below it, it WARNs: the range begins at the bound)
    assert d.controller.nu == 0.001 and back.controller.nu == space["nu"][0]
    assert check_reaching(back).verdict == Verdict.PASS
    below = replace(back, controller=replace(back.controller, nu=0.999 * space["nu"][0]))
    assert check_reaching(below).verdict == Verdict.WARN
    top = replace(back, controller=replace(back.controller, nu=space["nu"][1]))
    assert check_reaching(top).verdict == Verdict.PASS
    with pytest.raises(TuneError, match="k1_roll"):
        tune.search_space(replace(d, controller=replace(d.controller, k1=(0.0, 30.0, 30.0))),
                          TuneSpec())


def test_torque_max_hover_is_the_actuators_pass_bound() -> None:
    """--torque-max hover: every candidate's torque_max is the frame's hover torque rounded
    down to 4 digits, so the Actuators row PASSes; "design" keeps the start's."""
    s = _sih_start()
    assert check_actuators(s).verdict == Verdict.WARN  # torque_max = authority > hover
    assert tune.candidate_base(s, TuneSpec()) is s
    base = tune.candidate_base(s, TuneSpec(torque_max="hover"))
    h = hover_torque(s.vehicle)
    for a in range(3):
        assert h[a] * (1 - 1e-3) <= base.vehicle.torque_max[a] <= h[a]
    assert base.vehicle.torque_max == (1.961, 1.961, 0.1961)
    assert check_actuators(base).verdict == Verdict.PASS
    assert replace(base, vehicle=s.vehicle) == s  # nothing else changed
    with pytest.raises(TuneError, match="--torque-max"):
        tune.candidate_base(s, TuneSpec(torque_max="max"))


def test_warn_rows_no_candidate_can_change_are_exempt_or_refused() -> None:
    s = _sih_start()
    # nu searched from the Reaching time PASS bound: only the vehicle's row is exempt
    assert tune.exempt_warns(s, TuneSpec()) == ("Actuators",)
    assert tune.exempt_warns(s, TuneSpec(nu=False)) == ("Actuators", "Reaching time")
    hover = tune.candidate_base(s, TuneSpec(torque_max="hover"))
    assert tune.exempt_warns(hover, TuneSpec(require_pass=True)) == ()
    with pytest.raises(TuneError, match="--require-pass.*Actuators.*--torque-max hover"):
        tune.exempt_warns(s, TuneSpec(require_pass=True))
    with pytest.raises(TuneError, match="Reaching time.*--no-nu"):
        tune.exempt_warns(hover, TuneSpec(require_pass=True, nu=False))
    assert tune.exempt_warns(default_design(), TuneSpec(require_pass=True)) == ()


def test_kpkd_gains_are_the_linear_zones() -> None:
    """--gains kpkd: kp, kd per axis in absolute ranges instead of k1, k2; the candidate's
    k1 = kp eps_e^(1 - alpha1), k2 = kd eps_r^(1 - alpha2) at its (rounded) zone; the warm
    start at the zone [0.02, 0.2] is the start's own k1, k2; kp, kd need a zone."""
    s = _sih_start()
    spec = TuneSpec(gains="kpkd")
    space = tune.search_space(s, spec)
    assert [k for k in space if k[:3] in ("k1_", "k2_")] == []
    assert all(space[f"kp_{a}"] == tune.KP_RANGE and space[f"kd_{a}"] == tune.KD_RANGE
               for a in AXES)
    warm = tune.start_params(s, space, tune.ZONE_WARM_START)
    back = tune.apply_params(s, warm)
    assert back.controller.k1 == s.controller.k1 and back.controller.k2 == s.controller.k2
    assert back.controller.linear_zone == tune.ZONE_WARM_START
    # docs/sih_smooth/design.toml's gains: kp 30 / 3.5, kd 11 / 3 at the zone [0.05, 0.5]
    smooth = load_design(Path(__file__).resolve().parents[1] / "docs" / "sih_smooth"
                         / "design.toml")
    p = warm | {"eps_e": 0.05, "eps_r": 0.5} | {f"kp_{a}": v for a, v in
                                               zip(AXES, (30.0, 30.0, 3.5), strict=True)}
    p |= {f"kd_{a}": v for a, v in zip(AXES, (11.0, 11.0, 3.0), strict=True)}
    d = tune.apply_params(s, p)
    for got, want in ((d.controller.k1, smooth.controller.k1),
                      (d.controller.k2, smooth.controller.k2)):
        assert got == pytest.approx(want, rel=1e-3)
    assert d.controller.k1 == (7.528, 7.528, 0.8783)  # 4 significant digits
    # the start's zone (0, 0) is clipped to the range's lower end, kp and kd to theirs
    p0 = tune.start_params(s, space)
    assert (p0["eps_e"], p0["eps_r"]) == (1e-3, 1e-2) and p0["kp_roll"] == tune.KP_RANGE[1]
    # a fixed zone: the start's, which must be > 0
    with pytest.raises(TuneError, match="--gains kpkd.*linear_zone"):
        tune.search_space(s, replace(spec, linear_zone=False))
    fixed = tune.search_space(smooth, replace(spec, linear_zone=False))
    assert "eps_e" not in fixed
    again = tune.apply_params(smooth, tune.start_params(smooth, fixed))
    assert again.controller.k1 == pytest.approx(smooth.controller.k1, rel=1e-3)
    assert again.controller.linear_zone == smooth.controller.linear_zone
    narrow = tune.search_space(s, replace(spec, kp_range=(1.0, 60.0), kd_range=(1.0, 20.0)))
    assert all(narrow[f"kp_{a}"] == (1.0, 60.0) and narrow[f"kd_{a}"] == (1.0, 20.0)
               for a in AXES)
    with pytest.raises(TuneError, match="cannot search kd_roll"):
        tune.search_space(s, replace(spec, kd_range=(20.0, 1.0)))
    with pytest.raises(TuneError, match="--gains"):
        tune.search_space(s, replace(spec, gains="pid"))


def test_kpkd_makes_the_small_signal_row_reachable() -> None:
    """The acceptance rate of the Small-signal gain row (phase margin >= 30 deg on every axis)
    on uniform draws of the space, SIH vehicle: about 0.3 % with k1, k2, about 13 % with kp,
    kd (docs/simulation.md section 9)."""
    import math

    import numpy as np

    from designer.analysis.linear_zone import PM_WARN_DEG, small_signal

    s, n = _sih_start(), 2000
    rates = {}
    for gains in ("k1k2", "kpkd"):
        space = tune.search_space(s, TuneSpec(gains=gains))
        rng = np.random.default_rng(0)
        ok = 0
        for _ in range(n):
            p = {k: math.exp(rng.uniform(math.log(lo), math.log(hi)))
                 for k, (lo, hi) in space.items()}
            ok += all(r["pm"] >= PM_WARN_DEG for r in small_signal(tune.apply_params(s, p)))
        rates[gains] = ok / n
    assert rates["k1k2"] < 0.01 and rates["kpkd"] > 0.08, rates


def test_torque_cutoff_torque_input_and_L_range() -> None:
    """--torque-cutoff AXES searches controller.torque_cutoff on those axes (log-uniform in
    --cutoff-range; a start without a low-pass enters at the top), --torque-input fixes
    observer.torque_input of every candidate, --L-range makes L's range absolute; defaults
    leave all three as before."""
    s = _sih_start()
    default = tune.search_space(s, TuneSpec())
    assert not any(k.startswith("cutoff_") for k in default)
    assert default["L"] == (0.2 * s.observer.L, 5.0 * s.observer.L)
    spec = TuneSpec(cutoff_axes=("yaw",), L_range=(0.3, 2.0), torque_input="motors")
    space = tune.search_space(s, spec)
    assert space["cutoff_yaw"] == tune.CUTOFF_RANGE and space["L"] == (0.3, 2.0)
    assert list(space)[-1] == "cutoff_yaw" and "cutoff_roll" not in space
    p = tune.start_params(s, space)
    assert p["cutoff_yaw"] == tune.CUTOFF_RANGE[1] and p["L"] == 1.2
    base = tune.candidate_base(s, spec)
    assert base.observer.torque_input == "motors" and s.observer.torque_input == "applied"
    assert replace(base, observer=s.observer) == s
    d = tune.apply_params(base, p | {"cutoff_yaw": 1.23456, "L": 0.41})
    assert d.controller.torque_cutoff == (0.0, 0.0, 1.235) and d.observer.L == 0.41
    assert d.observer.torque_input == "motors"
    assert tune.candidate_base(s, TuneSpec()) is s  # "design": the start's
    wide = tune.search_space(s, replace(spec, cutoff_axes=AXES, cutoff_range=(1.0, 20.0)))
    assert all(wide[f"cutoff_{a}"] == (1.0, 20.0) for a in AXES)
    for bad, match in (({"cutoff_axes": ("up",)}, "--torque-cutoff"),
                       ({"cutoff_axes": ("yaw", "yaw")}, "--torque-cutoff"),
                       ({"cutoff_range": (5.0, 0.5)}, "cutoff_yaw"),
                       ({"L_range": (2.0, 2.0)}, "cannot search L"),
                       ({"torque_input": "sensor"}, "--torque-input")):
        with pytest.raises(TuneError, match=match):
            tune.search_space(s, replace(spec, **bad))
    with pytest.raises(TuneError, match="--torque-input"):
        tune.candidate_base(s, replace(spec, torque_input="sensor"))


def test_rate_observer_sets_the_rate_source_of_every_candidate() -> None:
    """--rate-observer AXES: controller.rate_source "observer" on those axes of the base (the
    others keep the start's), refused naming the option otherwise, shown in the report."""
    s = _sih_start()
    base = tune.candidate_base(s, TuneSpec(rate_observer=("roll", "pitch")))
    assert base.controller.rate_source == ("observer", "observer", "gyro")
    assert s.controller.rate_source == ("gyro",) * 3
    assert replace(base, controller=s.controller) == s
    for bad in (("up",), ("yaw", "yaw")):
        with pytest.raises(TuneError, match="--rate-observer"):
            tune.candidate_base(s, TuneSpec(rate_observer=bad))
    spec = TuneSpec(rate_observer=("roll", "pitch"))
    result = tune.TuneResult(tune.Candidate(-1, {}, s, {}), [], spec, tune.search_space(s, spec))
    rows = tune_report._param_rows(result, tune.Candidate(0, {}, base, {}))
    assert "| rate_source | gyro, gyro, gyro | observer, observer, gyro | --rate-observer |" in rows


def test_worst_cycles_per_axis_over_the_seeds(monkeypatch: pytest.MonkeyPatch) -> None:
    a, b, c = [3.0, 0.02], [3.5, 0.06], [4.0, 0.01]
    assert tune.worst_cycles([[None, None, None]]) == [None, None, None]
    assert tune.worst_cycles([[None, c, None], [b, None, None], [a, None, None]]) == [b, c, None]
    ev = {"checks": [], "mc": {"hover": None}, "cycles": [b, None, None]}
    ref = {"checks": [], "mc": {"hover": None}, "cycles": [None] * 3}
    tmax = (2.0, 2.0, 0.4)
    # the constraint: 1 + the worst amplitude in units of 5 % of torque_max
    monkeypatch.setattr(tune, "totals", lambda ev, stat: {"hover": {"ise": 1.0, "iadu": 1.0}})
    v = tune.score(ev, ref, Objective(), tmax)["constraints"][2]
    assert v == pytest.approx(1 + 0.06 / (0.05 * 2.0))
    assert tune.score(ref, ref, Objective(), tmax)["constraints"][2] == 0.0


def test_hover_seeds_are_the_flights_of_simulate_seed(checks_once) -> None:
    """The real evaluation on the SIH preset (the paper's gains, tiny Monte-Carlo): one hover
    per noise seed seed .. seed+2, each the flight `designer simulate --seed S` makes (the same
    detector), the constraint's cycles the worst per axis; deterministic (the flights: the
    design's checks run once, the three evaluations share their rows)."""
    from designer.sim.kernel import simulate_compiled
    from designer.sim.run import limit_cycles, plant_config
    from designer.sim.scenarios import get_scenario

    d = _sih_start()
    spec = TuneSpec(plant="sih", flights=1, duration=1.0, seed=4, hover_seeds=3,
                    scenarios=("hover",))
    ev = tune.evaluate(d, spec)
    assert ev["rejected"] is None and len(ev["cycles_by_seed"]) == 3
    hov = replace(get_scenario("hover"), duration=8.0)
    for i, got in enumerate(ev["cycles_by_seed"]):
        res = simulate_compiled(d, hov, plant_config("sih"), n=1, seed=4 + i, record=True)
        want = [None if p is None else [float(p.freq), float(p.amp)] for p in limit_cycles(res)]
        assert got == want, i
    assert ev["cycles"] == tune.worst_cycles(ev["cycles_by_seed"])
    amps = [c[0][1] for c in ev["cycles_by_seed"] if c[0] is not None]
    assert len(set(amps)) > 1  # the seeds are different noise realisations
    again = tune.evaluate(d, spec)
    assert again["cycles_by_seed"] == ev["cycles_by_seed"] and again["mc"] == ev["mc"]
    one = tune.evaluate(d, replace(spec, hover_seeds=1))
    assert one["cycles_by_seed"] == ev["cycles_by_seed"][:1]


def test_a_failing_candidate_is_rejected_without_flying() -> None:
    d = default_design()
    bad = replace(d, controller=replace(d.controller, k2=(-1.0, 16.5, 16.5)))
    ev = tune.evaluate(bad, TuneSpec(flights=2, duration=1.0))
    assert ev["rejected"].startswith("check FAIL: ") and "Hurwitz (manifold)" in ev["rejected"]
    assert ev["mc"] == {} and ev["cycles"] is None


# ----------------------------------------------------------------------------- fast stand-in


def fake_evaluate(design, spec):  # noqa: ANN001
    """Analytic metrics: ISE falls and IADU rises with k1; k1_roll > 60 fails a check; a
    'limit cycle' while k1_yaw > 20 (every hover seed) or k1_pitch > 45 (the last seed only);
    the real Reaching time and Actuators rows (cheap, exact)."""
    c = design.controller
    rows = [r.to_dict() for r in (check_reaching(design), check_actuators(design))]
    if c.k1[0] > 60:
        rows.append({"check": "Hurwitz (manifold)", "verdict": "FAIL", "value": "", "rule": "",
                     "fix": ""})
        return {"rejected": "check FAIL: Hurwitz (manifold)", "checks": rows, "mc": {},
                "cycles": None, "seconds": 0.0}
    mc = {}
    for s in spec.scenarios:
        def st(v: float) -> dict:
            return {"p50": v, "p95": 1.5 * v, "max": 2 * v, "worst_flight": 0}
        mc[s] = {m: {a: st(f(k1, k2, design.observer.L)) for a, k1, k2 in
                     zip(AXES, c.k1, c.k2, strict=True)}
                 for m, f in (("ise", lambda k1, k2, L: 1.0 / k1 + 0.01 * (k2 - 16) ** 2 + L),
                              ("iadu_applied", lambda k1, k2, L: k1 + k2),
                              ("iadu", lambda k1, k2, L: k1),
                              ("max_error_deg", lambda k1, k2, L: 1.0))}
    last = spec.hover_seeds - 1
    by_seed = [[None, [3.0, 0.02] if c.k1[1] > 45 and 0 < i == last else None,
                [4.0, 0.05] if c.k1[2] > 20 else None] for i in range(spec.hover_seeds)]
    return {"rejected": None, "checks": rows, "mc": mc, "cycles_by_seed": by_seed,
            "cycles": tune.worst_cycles(by_seed), "seconds": 0.0}


@pytest.fixture
def fast(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(tune, "evaluate", fake_evaluate)


def test_search_is_seeded_rejects_are_counted_and_never_a_result(fast, tmp_path: Path) -> None:
    d = default_design()
    spec = TuneSpec(budget=24, batch=4, seed=5, scenarios=("hover", "load"))
    r1, r2 = run_tune(d, spec), run_tune(d, spec)
    assert [c.params for c in r1.candidates] == [c.params for c in r2.candidates]
    assert len(r1.candidates) == 24 and r1.candidates[0].params == r1.start.params
    assert r1.rejected and all(c.design.controller.k1[0] > 60 for c in r1.rejected)
    assert all(c.design.controller.k1[0] <= 60 for c in r1.accepted)
    b = r1.best
    assert b.accepted and b.feasible and b.score["cycle_axes"] == []
    assert b.design.controller.k1[2] <= 20 and max(b.score["ise_by_scenario"].values()) <= 1
    assert b.score["J"] == min(c.score["J"] for c in r1.candidates if c.feasible)
    other = run_tune(d, replace(spec, seed=6))
    assert [c.params for c in other.candidates][1:] != [c.params for c in r1.candidates][1:]
    # the Pareto front: nobody accepted dominates a member
    front = r1.pareto()
    for f in front:
        assert not any(c.score["ise_ratio"] < f.score["ise_ratio"]
                       and c.score["iadu_ratio"] < f.score["iadu_ratio"] for c in r1.accepted)
    # the result (least J = ISE + W IADU among the feasible) is on the feasible front
    assert b in r1.pareto(feasible=True) and all(c.feasible for c in r1.pareto(feasible=True))
    files = write_outputs(r1, d, tmp_path)
    text = files["tuned"].read_text()
    assert text.startswith("# Tuned by `designer tune`") and d.digest() in text
    assert "seed 5" in text and "Objective: p95 ISE + 0.2 * p95 IADU" in text
    assert load_design(files["tuned"]).controller == b.design.controller
    tomllib.loads(text)
    assert files["pareto.png"].stat().st_size > 10_000
    md = files["tune.md"].read_text()
    assert "### Pareto front" in md and f"candidate {b.number}" in md and "start p50" in md
    doc = json.loads(files["tune.json"].read_text())
    assert doc["best"] == b.number and len(doc["candidates"]) == 24
    lines = files["trials.csv"].read_text().splitlines()
    assert len(lines) == 26 and sum(",rejected," in x for x in lines) == len(r1.rejected)


def test_a_cycle_at_one_hover_seed_is_a_violation(fast) -> None:
    """The stand-in's pitch 'cycle' shows at the last of 3 hover seeds only: with 3 seeds such
    candidates are infeasible (with 1 they would pass), so the result avoids them."""
    d = default_design()
    r3 = run_tune(d, TuneSpec(budget=24, batch=4, seed=5))
    r1 = run_tune(d, TuneSpec(budget=24, batch=4, seed=5, hover_seeds=1))
    assert r1.candidates[0].params == r3.candidates[0].params  # the same warm start
    high = [c for c in r3.accepted if c.design.controller.k1[1] > 45]
    assert high, "the stand-in's seed-dependent cycle was never sampled"
    assert all("pitch" in c.score["cycle_axes"] and not c.feasible for c in high)
    assert r3.best.design.controller.k1[1] <= 45
    one = [c for c in r1.accepted if c.design.controller.k1[1] > 45]
    assert one and all("pitch" not in c.score["cycle_axes"] for c in one)


def test_require_pass_gives_every_check_pass(fast) -> None:
    """The SIH vehicle (torque_max above the hover torque, Table I's nu): with --require-pass
    and --torque-max hover the result has every row PASS; the start does not."""
    s = _sih_start()
    r = run_tune(s, TuneSpec(budget=16, batch=4, seed=3, require_pass=True, torque_max="hover"))
    assert r.exempt == () and not r.start.feasible and not r.start.score["all_pass"]
    b = r.best
    assert b.feasible and b.score["all_pass"]
    assert all(x["verdict"] == "PASS" for x in b.evaluation["checks"])
    assert b.design.vehicle.torque_max == (1.961, 1.961, 0.1961)
    assert b.design.controller.nu >= 1.0
    # without --require-pass the Actuators WARN is left out, and reported
    r = run_tune(s, TuneSpec(budget=16, batch=4, seed=3))
    assert r.exempt == ("Actuators",) and r.best.feasible and not r.best.score["all_pass"]
    assert "but Actuators" in tune_report.constraints_text(r)
    with pytest.raises(TuneError, match="--require-pass"):
        run_tune(s, TuneSpec(budget=4, require_pass=True))


def test_search_with_the_new_options_is_seeded(fast, tmp_path: Path) -> None:
    """kp, kd, the yaw cutoff, the observer's motor model and an absolute L range: every
    candidate carries them, the run is seeded, the report shows them."""
    s = _sih_start()
    spec = TuneSpec(budget=12, batch=4, seed=2, gains="kpkd", cutoff_axes=("yaw",),
                    torque_input="motors", L_range=(0.3, 2.0), torque_max="hover",
                    require_pass=True)
    r1, r2 = run_tune(s, spec), run_tune(s, spec)
    assert [c.params for c in r1.candidates] == [c.params for c in r2.candidates]
    assert r1.candidates[1].design.controller.k1 == s.controller.k1  # the warm start
    for c in r1.candidates:
        d = c.design
        assert d.observer.torque_input == "motors" and 0.3 <= d.observer.L <= 2.0
        assert d.controller.torque_cutoff[:2] == (0.0, 0.0)
        assert 0.5 <= d.controller.torque_cutoff[2] <= 5.0
        kp, kd = tune_report._zone_gains(d)
        assert kp == pytest.approx([c.params[f"kp_{a}"] for a in AXES], rel=2e-3)
        assert kd == pytest.approx([c.params[f"kd_{a}"] for a in AXES], rel=2e-3)
    assert r1.start.design is s
    files = write_outputs(r1, s, tmp_path)
    md = files["tune.md"].read_text()
    assert "| kp |" in md and "| torque_cutoff |" in md
    assert "| torque_input | applied | motors |" in md
    assert "kp eps_e^(1 - alpha1) (--gains kpkd)" in md
    assert "torque_cutoff |" in files["pareto.md"].read_text().splitlines()[2]
    tuned = load_design(files["tuned"])
    assert tuned.observer.torque_input == "motors" and tuned.controller.torque_cutoff[2] > 0
    header = files["trials.csv"].read_text().splitlines()[0]
    assert "kp_roll" in header and header.endswith(",cutoff_yaw")


def test_ctrl_c_keeps_the_best_so_far(fast) -> None:
    calls = []

    def stop(result):
        calls.append(len(result.candidates))
        if len(calls) == 2:
            raise KeyboardInterrupt

    r = run_tune(default_design(), TuneSpec(budget=40, batch=4, seed=1), on_batch=stop)
    assert r.interrupted and len(r.candidates) == 8 and r.best is not None


def test_cli_exit_codes_and_outputs(fast, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                    capsys) -> None:
    out = tmp_path / "t"
    args = ["tune", "--budget", "8", "--workers", "1", "--out", str(out), "-q"]
    assert main(args + ["-o", str(tmp_path / "tuned.toml")]) == 0
    assert (tmp_path / "tuned.toml").is_file() and (out / "pareto.png").is_file()
    assert "### Result: candidate" in capsys.readouterr().out
    # bad input: exit 2, nothing written
    for bad in (["--budget", "0"], ["--objective", "speed"], ["--scenario", "nope"],
                ["--plant", "euler"], ["--statistic", "p99"], ["--seed", "-1"],
                ["--hover-seeds", "0"], ["--torque-max", "max"], ["--gains", "pid"],
                ["--torque-input", "sensor"], ["--torque-cutoff", "up"],
                ["--torque-cutoff", "yaw,yaw"], ["--cutoff-range", "0", "5"],
                ["--cutoff-range", "5", "0.5", "--torque-cutoff", "yaw"],
                ["--L-range", "2", "1"], ["--gains", "kpkd", "--no-linear-zone"],
                ["--gains", "kpkd", "--kp-range", "60", "1"], ["--kd-range", "-1", "2"]):
        assert main(["tune", "--workers", "1", "--out", str(tmp_path / "bad")] + bad) == 2, bad
        assert not (tmp_path / "bad").exists()
    (tmp_path / "file").write_text("x")
    assert main(["tune", "--workers", "1", "--out", str(tmp_path / "file")]) == 2
    capsys.readouterr()

    # --require-pass on a vehicle whose torque_max exceeds its hover torque: refused up front
    sih = tmp_path / "sih.toml"
    sih.write_text(design_to_toml(_sih_start()))
    assert main(["tune", str(sih), "--require-pass", "--workers", "1", "--out",
                 str(tmp_path / "rp")]) == 2
    err = capsys.readouterr().err
    assert "no candidate can PASS Actuators" in err and "--torque-max hover" in err
    assert not (tmp_path / "rp").exists()
    assert main(["tune", str(sih), "--require-pass", "--torque-max", "hover", "--budget", "12",
                 "--hover-seeds", "2", "--workers", "1", "--out", str(tmp_path / "rp")]) == 0
    text = (tmp_path / "rp" / "tuned.toml").read_text()
    assert "every check PASS." in text and "no WARN row (--require-pass)" in text
    assert "noise seeds 0–1, the worst counting" in text
    assert load_design(tmp_path / "rp" / "tuned.toml").vehicle.torque_max == (1.961, 1.961,
                                                                                0.1961)
    # without it the result says which row it could not change; not on a terminal (and not
    # -q), progress is a line per tenth of the budget
    assert main(["tune", str(sih), "--budget", "8", "--workers", "1", "--out",
                 str(tmp_path / "ex")]) == 0
    err = capsys.readouterr().err
    assert "WARNs on Actuators, which no candidate can change" in err
    assert "tune: 4/8 candidates in " in err and "tune: 8/8 candidates in " in err

    # every candidate rejected: exit 1, no tuned design
    def all_fail(design, spec):  # noqa: ANN001
        ev = fake_evaluate(design, spec)
        if design.source == "<tune candidate>":
            return {**ev, "rejected": "check FAIL: Hurwitz (manifold)", "mc": {}, "cycles": None}
        return ev

    monkeypatch.setattr(tune, "evaluate", all_fail)
    assert main(["tune", "--budget", "4", "--workers", "1", "--out", str(tmp_path / "f")]) == 1
    assert not (tmp_path / "f" / "tuned.toml").exists()
    assert "No candidate passed the checks" in (tmp_path / "f" / "tune.md").read_text()
    assert "no candidate passed" in capsys.readouterr().err

    # Ctrl-C during an evaluation: the best so far is written, exit 130
    n = []

    def interrupted(design, spec):  # noqa: ANN001
        n.append(1)
        if len(n) == 7:
            raise KeyboardInterrupt
        return fake_evaluate(design, spec)

    monkeypatch.setattr(tune, "evaluate", interrupted)
    assert main(["tune", "--budget", "40", "--workers", "1", "--out", str(tmp_path / "i")]) == 130
    assert (tmp_path / "i" / "tuned.toml").is_file()
    assert "interrupted" in (tmp_path / "i" / "tune.md").read_text()


# ----------------------------------------------------------------------------- the real thing
# (the real evaluation in process and on two Dask workers: tests/test_dask.py)


def _sih_start():
    from test_sim_sih import sih_design

    d = sih_design()
    return replace(d, vehicle=replace(d.vehicle, motor_time_constant=0.05))


@pytest.mark.slow
def test_tune_on_the_sih_preset_removes_the_limit_cycle(tmp_path: Path) -> None:
    """The must-show of issue 13: from the paper's gains on the SIH vehicle (50 ms motors), a
    tuned design without a hover limit cycle at any of 3 noise seeds, ISE no worse than the
    start, every check PASS (--require-pass, torque_max the frame's hover torque).  At f33fcdf
    (default space) no candidate met every constraint (every one WARNed on Small-signal gain:
    docs/results/tune_sih.md).  With the smooth variant's keys
    searched (--gains kpkd --kp-range 1 60 --kd-range 1 20 --torque-input motors
    --torque-cutoff yaw, budget 400, docs/tune_sih_pass/) 52 candidates had every check PASS
    and ISE no worse than the start, none was free of a ~2 Hz yaw hover peak; with the D term
    searched too (--rate-d roll,pitch,yaw, four runs of 200-400, docs/results/tune_sih_lead.md)
    the fifth (the spec below, 300 candidates, ~30 minutes) found candidate 294, which meets
    every constraint (docs/tune_sih_lead/); a hand-placed design with the D term does too (the
    next test)."""
    from designer.analysis import run_checks
    from designer.sim.montecarlo import dask_client

    start = _sih_start()
    spec = TuneSpec(plant="sih", budget=300, seed=0, hover_seeds=3, require_pass=True,
                    torque_max="hover", gains="kpkd", kp_range=(30.0, 250.0),
                    kd_range=(5.0, 25.0), zone_range=((0.02, 0.1), (0.2, 1.0)),
                    torque_input="motors", cutoff_axes=("yaw",), rate_d_axes=AXES,
                    rate_d_range=(0.3, 1.0))
    with dask_client(workers=2) as client:
        r = run_tune(start, spec, client=client)
    b = r.best
    assert b is not None and b.feasible, "no candidate met every constraint"
    assert b.evaluation["cycles_by_seed"] == [[None, None, None]] * 3
    assert max(b.score["ise_by_scenario"].values()) <= 1.0
    rows = run_checks(b.design)
    assert all(x.verdict == "PASS" for x in rows), [(x.check, x.verdict) for x in rows]



@pytest.mark.slow
def test_hand_placed_lead_design_meets_every_constraint() -> None:
    """docs/tune_sih_lead/by_hand.toml (candidate 322 with rate_d 0.5 and the gains the lead
    allows), judged by tune's own evaluation against the SIH start: every check PASS, no hover
    cycle at noise seeds 0-2, ISE no worse than the start in both scenarios (measured: p95 ISE
    x0.817 / x0.583, motor IADU x1.44 / x1.41).  About a minute of one core."""
    from designer.design import load_design
    start = _sih_start()
    spec = TuneSpec(plant="sih", hover_seeds=3, require_pass=True, torque_max="hover",
                    gains="kpkd", torque_input="motors")
    d = load_design(Path(__file__).resolve().parents[1] / "docs" / "tune_sih_lead"
                    / "by_hand.toml")
    assert d.controller.rate_d == (0.5, 0.5, 0.5)
    ref, ev = tune.evaluate(start, spec), tune.evaluate(d, spec)
    assert ev["rejected"] is None
    sc = tune.score(ev, ref, tune.Objective.parse("ise+0.2*iadu"), d.vehicle.torque_max)
    assert all(r["verdict"] == "PASS" for r in ev["checks"]), sc["warns"]
    assert ev["cycles_by_seed"] == [[None, None, None]] * 3
    assert max(sc["ise_by_scenario"].values()) <= 1.0, sc["ise_by_scenario"]
    assert sc["constraints"] == [pytest.approx(max(sc["ise_by_scenario"].values()) - 1.0),
                                 0.0, 0.0]

def test_L_per_axis_is_searched_per_axis() -> None:
    """--L-per-axis (or a start with L per axis) searches L_roll, L_pitch, L_yaw, each around
    the start's axis value (or in --L-range); the candidates carry the tuple."""
    s = _sih_start()
    space = tune.search_space(s, TuneSpec(L_per_axis=True))
    assert "L" not in space and all(space[f"L_{a}"] == (0.2 * 1.2, 5.0 * 1.2) for a in AXES)
    p = tune.start_params(s, space)
    d = tune.apply_params(s, p | {"L_roll": 3.0, "L_pitch": 2.5, "L_yaw": 0.51234})
    assert d.observer.L == (3.0, 2.5, 0.5123)
    start = replace(s, observer=replace(s.observer, L=(3.0, 3.0, 0.5)))
    auto = tune.search_space(start, TuneSpec(L_range=(0.3, 4.0)))
    assert [auto[f"L_{a}"] for a in AXES] == [(0.3, 4.0)] * 3 and "L" not in auto
    assert tune.start_params(start, auto)["L_yaw"] == 0.5
    assert tune_report._L_values(d) == (3.0, 2.5, 0.5123) and tune_report._L_values(s) == (1.2,)


def test_zone_range_replaces_the_linear_zone_ranges() -> None:
    """--zone-range E_LO E_HI R_LO R_HI: the zone's ranges (the start's zone clipped into
    them); refused with --no-linear-zone or an empty range."""
    s = _sih_start()
    assert tune.search_space(s, TuneSpec())["eps_r"] == tune.ZONE_RANGES[1]
    spec = TuneSpec(gains="kpkd", zone_range=((0.02, 0.1), (0.2, 1.0)))
    space = tune.search_space(s, spec)
    assert space["eps_e"] == (0.02, 0.1) and space["eps_r"] == (0.2, 1.0)
    p = tune.start_params(s, space)
    assert 0.02 <= p["eps_e"] <= 0.1 and 0.2 <= p["eps_r"] <= 1.0
    with pytest.raises(TuneError, match="--zone-range"):
        tune.search_space(s, replace(spec, gains="k1k2", linear_zone=False))
    with pytest.raises(TuneError, match="eps_r"):
        tune.search_space(s, replace(spec, zone_range=((0.02, 0.1), (1.0, 0.2))))
    assert main(["tune", "--zone-range", "0.02", "0.1", "0.2"]) == 2
