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
from designer.cli import main
from designer.design import AXES, default_design, load_design
from designer.tune import Objective, TuneError, TuneSpec, run_tune, write_outputs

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
    p = tune.start_params(d, space)
    for k, v in p.items():
        lo, hi = space[k]
        assert lo <= v <= hi, k
    back = tune.apply_params(d, p)
    assert back.controller.k1 == d.controller.k1 and back.controller.k2 == d.controller.k2
    assert back.observer == d.observer and back.vehicle == d.vehicle and back.loop == d.loop
    with pytest.raises(TuneError, match="k1_roll"):
        tune.search_space(replace(d, controller=replace(d.controller, k1=(0.0, 30.0, 30.0))),
                          TuneSpec())


def test_a_failing_candidate_is_rejected_without_flying() -> None:
    d = default_design()
    bad = replace(d, controller=replace(d.controller, k2=(-1.0, 16.5, 16.5)))
    ev = tune.evaluate(bad, TuneSpec(flights=2, duration=1.0))
    assert ev["rejected"].startswith("check FAIL: ") and "Hurwitz (manifold)" in ev["rejected"]
    assert ev["mc"] == {} and ev["cycles"] is None


# ----------------------------------------------------------------------------- fast stand-in


def fake_evaluate(design, spec):  # noqa: ANN001
    """Analytic metrics: ISE falls and IADU rises with k1; k1_roll > 60 fails a check; a
    'limit cycle' while k1_yaw > 20."""
    c = design.controller
    rows = [{"check": "Reaching time", "verdict": "WARN", "value": "", "rule": "", "fix": ""}]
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
    cycles = [None, None, [4.0, 0.05] if c.k1[2] > 20 else None]
    return {"rejected": None, "checks": rows, "mc": mc, "cycles": cycles, "seconds": 0.0}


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
                ["--plant", "euler"], ["--statistic", "p99"], ["--seed", "-1"]):
        assert main(["tune", "--workers", "1", "--out", str(tmp_path / "bad")] + bad) == 2, bad
        assert not (tmp_path / "bad").exists()
    (tmp_path / "file").write_text("x")
    assert main(["tune", "--workers", "1", "--out", str(tmp_path / "file")]) == 2
    capsys.readouterr()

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
    tuned design without a hover limit cycle, ISE no worse than the start, every check PASS
    but Reaching time and Actuators (the vehicle's, not the gains').  About 9 minutes on two
    cores (docs/simulation.md section 9: with a budget of 200 no candidate met every
    constraint)."""
    from designer.analysis import run_checks
    from designer.sim.montecarlo import dask_client

    start = _sih_start()
    with dask_client(workers=2) as client:
        r = run_tune(start, TuneSpec(plant="sih", budget=400, seed=0), client=client)
    b = r.best
    assert b is not None and b.feasible, "no candidate met every constraint"
    assert b.evaluation["cycles"] == [None, None, None]
    assert max(b.score["ise_by_scenario"].values()) <= 1.0
    rows = run_checks(b.design)
    assert all(x.verdict == "PASS" for x in rows if x.check not in tune.INHERENT_WARNS)
    assert next(x for x in rows if x.check == "Deployed closed loop").verdict == "PASS"
