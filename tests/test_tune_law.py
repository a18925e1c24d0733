"""`designer tune --law NAME|FILE` (designer/tune_law.py): a built-in law's bandwidth searched
from the equal-effort rule's, a user law's own rows through the CLI, the tuned design loading
back with the law and its tuned rows; a law whose rows the search cannot take refused before
any flight (exit 2, the law and why named, nothing written).  Tiny budgets and short flights."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import pytest
from test_sim_user_law import EXAMPLE, SCENARIO

from designer import laws
from designer.cli import main
from designer.design import default_design
from designer.laws import LAWS
from designer.laws.loading import load
from designer.sim.rival_tuning import judged_setup, tune_law
from designer.sim.run import plant_config
from designer.sim.scenarios import get_scenario
from designer.tune import TuneSpec, run_tune
from designer.tune_law import LAW_RANGE, law_problem
from designer.tune_report import write_outputs

pytestmark = pytest.mark.xdist_group("tune_law")
TINY = TuneSpec(plant="rigid", scenarios=("load",), budget=1, batch=1, flights=2, duration=1.0,
                hover_seeds=1)
# a law with no row of its own section: its gains are constants of the file
FIXED_LAW = EXAMPLE.read_text().replace(
    'name="pd"', 'name="fixedpd"').replace(
    "PARAMS = (\n", "_UNUSED = (\n").replace(
    "def values(", "PARAMS = (INERTIA, TORQUE_MAX)\n\n\ndef values(").replace(
    'return {"kp": p["kp"], "kd": p["kd"],',
    'return {"kp": [100.0 + 0 * j for j in J], "kd": [16.0 + 0 * j for j in J],')
# a law whose row may be 0: a log-uniform search cannot take it
ZERO_LAW = EXAMPLE.read_text().replace('name="pd"', 'name="zpd"').replace(
    'axes_param("pd",', 'axes_param("zpd",').replace(
    '"proportional gain kp per axis (1/s^2)", 1e-3,',
    '"proportional gain kp per axis (1/s^2)", 0.0,').replace(
    '{"kp": (BANDWIDTH**2,) * 3,', '{"kp": (0.0,) * 3,')


@pytest.fixture(autouse=True)
def _own_registry(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(laws, "USER_LAWS", {})


def test_a_built_in_law_s_bandwidth_is_searched_from_the_rule_s(tmp_path: Path) -> None:
    d, law = default_design(), LAWS["bssmc"]
    problem = law_problem(d, law, TINY)
    sc = replace(get_scenario("load"), duration=1.0, metric_window=None)
    # the equal-effort rule's omega on the tune's plant, Table II's load scenario
    rule = {"omega": tune_law(d, "bssmc", judged_setup(plant_config("rigid"), sc)).omega["bssmc"]}
    assert list(problem.space) == ["omega_roll", "omega_pitch", "omega_yaw"]
    assert list(problem.first[0].values()) == pytest.approx(list(rule["omega"]), rel=1e-12)
    for (lo, hi), w in zip(problem.space.values(), rule["omega"], strict=True):
        assert (lo, hi) == pytest.approx((max(0.01, w * LAW_RANGE[0]), w * LAW_RANGE[1]))
    assert problem.start.law_value("bssmc.omega") == pytest.approx(rule["omega"])
    res = run_tune(d, TINY, problem=problem)
    assert res.law == "bssmc" and res.start.accepted and len(res.candidates) == 1
    assert res.candidates[0].params == res.start.params  # the sampler starts at the start
    print(f"\nbssmc: start J {res.start.score['J']:.4g}, candidates "
          + ", ".join(f"{c.score['J']:.4g}" if c.score else c.evaluation["rejected"]
                      for c in res.candidates))
    for c in res.candidates:  # every candidate sets the searched rows, nothing else changes
        assert c.design.law == "bssmc"
        assert c.design.law_value("bssmc.omega") == tuple(
            float(f"{c.params[k]:.4g}") for k in problem.space)
        assert c.design.controller == d.controller and c.design.vehicle == d.vehicle
        assert [r["check"] for r in c.evaluation["checks"]] == [
            "Parameter ranges", "Linear closed loop", "Discrete closed loop",
            "Small-signal gain", "Deployed closed loop", "Actuators", "Loop timing", "PX4 names"]
    files = write_outputs(res, d, tmp_path / "t")
    tuned, again = load(files["tuned"])
    assert again is law and tuned.law_value("bssmc.omega") == res.best.design.law_value(
        "bssmc.omega")
    md = files["tune.md"].read_text()
    assert "law bssmc on the rigid preset" in md and "| omega_yaw |" in md


def test_a_user_law_through_the_cli(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    shutil.copy(EXAMPLE, tmp_path / "pd_law.py")
    (tmp_path / "s.toml").write_text(SCENARIO)
    (tmp_path / "res").mkdir()
    monkeypatch.chdir(tmp_path)
    args = ["tune", "--law", "pd_law.py", "--plant", "rigid", "--scenario", "s.toml",
            "--budget", "1", "--batch", "1", "--flights", "2", "--hover-seeds", "1",
            "--workers", "1", "-q", "--out", "t", "-o", "res/tuned.toml", "--rows", "kd"]
    assert main(args) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert "law pd on the rigid preset" in out and "| kd_roll |" in out
    assert "| kp_roll |" not in out  # --rows kd: kp stays the law's own
    text = (tmp_path / "res" / "tuned.toml").read_text()
    assert 'law = "../pd_law.py"' in text  # relative to the tuned file's folder
    tuned, law = load(tmp_path / "res" / "tuned.toml")
    assert law is not None and law.name == "pd"
    kd = tuned.law_value("pd.kd")
    assert kd is not None and all(4.0 <= x <= 64.0 for x in kd)  # 0.25-4x the law's 16
    assert tuned.law_value("pd.kp") is None
    # the default rows of a law without a rule row: every row of its section
    d, law = load(None, "pd_law.py")
    problem = law_problem(d, law, TINY)
    assert list(problem.space) == [f"{r}_{a}" for r in ("kp", "kd")
                                   for a in ("roll", "pitch", "yaw")]
    assert problem.first[0]["kp_roll"] == 100.0 and problem.space["kd_yaw"] == (4.0, 64.0)
    # PX4's cascade (no rule row): every row of [px4_cascade], its elements named by axis
    problem = law_problem(default_design(), LAWS["px4_cascade"], TINY)
    assert {"att_p_yaw", "yaw_weight", "rate_d_roll", "rate_d_pitch", "dgyro_cutoff"} <= set(
        problem.space) and "rate_d_yaw" not in problem.space
    assert problem.space["yaw_weight"] == (0.1, 1.0)  # 0.25-4x 0.4, within the row's [0.01, 1]
    assert problem.start.law_values == ()  # nothing given by a rule


def test_what_the_search_cannot_take_is_refused_before_any_flight(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "fixed.py").write_text(FIXED_LAW)
    (tmp_path / "zero.py").write_text(ZERO_LAW)
    monkeypatch.chdir(tmp_path)
    cases = {
        ("--law", "fixed.py"): "law fixedpd has no row of its own design section [fixedpd]",
        ("--law", "zero.py", "--rows", "kp"): "cannot search zpd.kp: the start's value 0 gives "
                                             "the range [0, 0] within [0, 100000]",
        ("--law", "bssmc", "--gains", "kpkd"): "tune --law bssmc: --gains is an option of the "
                                              "paper's law's search",
        ("--law", "tc", "--no-nu", "--L-range", "1", "2"): "--no-nu, --L-range are options",
        ("--law", "bssmc", "--rows", "nope"): "law bssmc's searchable rows are omega, k, phi",
        ("--rows", "omega"): "--rows omega: names rows of a law other than the paper's",
    }
    for extra, message in cases.items():
        assert main(["tune", "--workers", "1", "--out", "t", *extra]) == 2, extra
        err = capsys.readouterr().err
        assert message in err, (extra, err)
        assert "Traceback" not in err and not (tmp_path / "t").exists()
