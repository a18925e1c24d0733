"""`designer simulate` flies a user's law (a Law from a .py file the design names, or --law FILE)
beside the paper's law and the rivals: its generated C core, under its own name, in every
scenario and the Monte-Carlo, labelled by its title; its gains the design's section of the law,
else the law's own (the equal-effort rule only for a law with an ``omega`` row the design leaves
out).  The user law here is docs/examples/pd_law.py, copied into a temporary folder."""

from __future__ import annotations

import ctypes
import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from designer import laws
from designer.cli import main
from designer.design import default_design
from designer.laws.frontend import core_param_vector
from designer.laws.loading import init_toml, load
from designer.sim import montecarlo
from designer.sim.cstep import CStep, design_law, law_library
from designer.sim.kernel import simulate_compiled
from designer.sim.metrics import label
from designer.sim.montecarlo import MonteCarloSpec, run_montecarlo, sample_parameters
from designer.sim.plants import PlantConfig
from designer.sim.plots import COLORS, color
from designer.sim.rival_tuning import OMEGA_RANGE, make_controller
from designer.sim.run import resolve_arguments, run_simulation
from designer.sim.scenarios import load_scenario
from designer.sim.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "pd_law.py"
TITLE = "PD attitude law with model feed-forward (pd)"  # the example's title and name
# a short stabilisation: 1.5 s from [10, -8, 6] deg at rest to level
SCENARIO = ('[scenario]\nname = "s"\nduration = 1.5\ninitial_attitude = [10.0, -8.0, 6.0]\n'
            "filter = false\n")
# the kernel's f64 core against the law's own numpy oracle on the numpy plant (the built-in
# controllers' bound, tests/test_sim_cstep.py); the f32 core within its float32 bound
F64_TORQUE = 1e-9
F32_TORQUE = 1e-4  # of torque_max
# a user law with a bandwidth row left to a rule outside the law: PD gains kp = w^2,
# kd = 2 0.8 w from omega
OMEGA_LAW = '''
from designer.law import Layout
from designer.laws.base import (INERTIA, TORQUE_MAX, TORQUE_OUTPUTS, Law, model_torque,
                                omega_of, omega_param, tracking_errors)

PARAMS = (omega_param("bw", "bandwidth of kp = w^2, kd = 1.6 w"), INERTIA, TORQUE_MAX)


def derive(B, p):
    J, w = p["J"], p["omega"]
    a = [(J[1] - J[2]) / J[0], (J[2] - J[0]) / J[1], (J[0] - J[1]) / J[2]]
    return {"kp": [x * x for x in w], "kd": [1.6 * x for x in w], "J": J, "a": a,
            "torque_max": p["torque_max"]}


def step(B, opts, x, sig, h, p):
    e, r = tracking_errors(B, sig)
    u, u_sat = model_torque(B, [-p["kp"][i] * e[i] - p["kd"][i] * r[i] for i in range(3)],
                            sig, p)
    return {}, {"torque": u_sat, "torque_cmd": u}


LAW = Law(name="bw", title="PD law of one bandwidth", params=PARAMS, state=Layout(()),
          outputs=Layout(TORQUE_OUTPUTS), options=lambda d: {}, init=lambda B, o, s: {},
          step=step, values=lambda d, given: {"omega": tuple(omega_of("bw", given))},
          derive=derive, derived=Layout((("kp", 3, ""), ("kd", 3, ""), ("J", 3, ""),
                                         ("a", 3, ""), ("torque_max", 3, ""))))
'''


@pytest.fixture(autouse=True)
def _own_registry(monkeypatch: pytest.MonkeyPatch) -> None:
    """Each test registers its user laws in a registry of its own."""
    monkeypatch.setattr(laws, "USER_LAWS", {})


def _folder(tmp: Path, section: str = "", law_text: str | None = None,
            name: str = "pd_law.py") -> Path:
    """A folder holding the law file, design.toml naming it (``section``: lines appended to
    the law's own section, the file's last) and the short scenario s.toml."""
    tmp.mkdir(parents=True, exist_ok=True)
    if law_text is None:
        shutil.copy(EXAMPLE, tmp / name)
    else:
        (tmp / name).write_text(law_text)
    (tmp / "design.toml").write_text(init_toml(tmp / "design.toml", str(tmp / name)) + section)
    (tmp / "s.toml").write_text(SCENARIO)
    return tmp


def test_run_simulation_flies_the_user_law_s_c_core_beside_the_others(tmp_path: Path) -> None:
    f = _folder(tmp_path)
    d, law = load(f / "design.toml")
    assert law is not None and d.law == "pd_law.py" and law.name not in laws.LAWS
    res = run_simulation(d, [str(f / "s.toml")], ["ctsmbaadc", "px4"], f / "out",
                         plots=True, formats=("png",))
    runs = res.runs["s"]
    assert list(runs) == ["ctsmbaadc", "px4", "pd"]  # the design's law, after those asked for
    flown = laws.USER_LAWS["pd"]
    assert runs["pd"].extra["c_library"] == str(law_library(flown, d, "f32"))
    assert runs["pd"].traj.d_hat is None  # no observer output
    m = res.metrics["s"]["pd"]
    print(f"\npd on s: ISE {m['ise']}, settled {m['settling_time']} s, max error "
          f"{m['max_error_deg']} deg")
    # it flies, and its error settles (0.1 deg band) well inside the 1.5 s
    assert all(0.0 < t < 1.0 for t in m["settling_time"]), m["settling_time"]
    assert m["max_error_deg"] == pytest.approx([10.0, 8.0, 6.0], abs=0.05)
    err = runs["pd"].traj.error[-50:, 0, :]  # its last 0.125 s
    assert np.abs(np.rad2deg(err)).max() < 0.1
    # its Table II row, labelled by its title and name, in the tables, the json and the csv
    row = res.tables["s"][-1]
    assert row["controller"] == "pd" and row["label"] == TITLE == label("pd")
    assert f"| {TITLE} |" in (f / "out" / "table2_s.md").read_text()
    assert TITLE in (f / "out" / "table2_s.csv").read_text()
    assert "pd" in json.loads((f / "out" / "results.json").read_text())["metrics"]["s"]
    assert f"| s | {TITLE} |" in (f / "out" / "oscillations.md").read_text()
    tuning = (f / "out" / "tuning.md").read_text()
    assert f"* {TITLE}: kp = [100, 100, 100]; kd = [16, 16, 16]" in tuning  # its own values
    # its line in the figures, in a colour of its own
    assert (f / "out" / "figures" / "s_errors.png").is_file()
    assert color("pd") is not None and color("pd") not in COLORS.values()


def test_its_c_core_flies_its_gains_and_agrees_with_its_own_oracle(tmp_path: Path) -> None:
    f = _folder(tmp_path)
    d, _ = load(f / "design.toml")
    law = design_law(d)
    assert law is not None and law.name == "pd"
    sc = load_scenario(f / "s.toml")
    cfg = replace(PlantConfig(), **sample_parameters(d, MonteCarloSpec(), 3, 5))
    # the context flown holds the law's own values (kp = 100, kd = 16), the front end's rows
    step = CStep.of(d, "f64", "pd")
    assert step.core.law is law
    vec = core_param_vector(law, d, {})
    assert vec[:6] == [100.0] * 3 + [16.0] * 3
    c = step.core.controller_context()
    c.init(vec)
    ctx = ctypes.string_at(ctypes.addressof(c.ctx), step.ctx_template.size)
    np.testing.assert_array_equal(step.ctx_template, np.frombuffer(ctx, dtype=np.uint8))
    # the kernel's f64 C and the numpy path with the file's own oracle: the same flight
    rc = simulate_compiled(d, sc, cfg, n=3, seed=2, record=True, controller="pd",
                           precision="f64")
    oracle = make_controller("pd", d, 3)
    assert type(oracle).__name__ == "LawOracle"
    rn = simulate(d, sc, oracle, cfg, n=3, seed=2, record=True)
    dt = np.abs(rc.extra["record"]["torque"] - rn.traj.torque).max()
    print(f"\npd: f64 core (kernel) vs its numpy oracle (numpy plant): max |torque diff| "
          f"{dt:.2e} N m")
    assert dt <= F64_TORQUE
    assert np.abs(rc.extra["record"]["torque"]).max() > 0.1  # the flights do move
    r32 = simulate_compiled(d, sc, cfg, n=3, seed=2, record=True, controller="pd")
    d32 = (np.abs(r32.extra["record"]["torque"] - rn.traj.torque).max(axis=(0, 1))
           / np.array(d.vehicle.torque_max))
    assert np.all(d32 <= F32_TORQUE), d32


def test_the_design_s_section_of_the_law_sets_its_gains(tmp_path: Path) -> None:
    own = _folder(tmp_path / "own")
    soft = _folder(tmp_path / "soft", "kp = [25.0, 25.0, 25.0]\nkd = [8.0, 8.0, 8.0]\n")
    ise = {}
    for f in (own, soft):
        d, _ = load(f / "design.toml")
        res = run_simulation(d, [str(f / "s.toml")], ["ctsmbaadc"], f / "out", plots=False)
        ise[f.name] = np.array(res.metrics["s"]["pd"]["ise"])
        if f is soft:
            assert CStep.of(d, "f32", "pd").core.law is laws.USER_LAWS["pd"]
            assert core_param_vector(laws.USER_LAWS["pd"], d, {})[:6] == [25.0] * 3 + [8.0] * 3
            assert "kp = [25, 25, 25]; kd = [8, 8, 8]" in (f / "out" / "tuning.md").read_text()
    print(f"\npd ISE: own gains (w = 10 rad/s) {ise['own']}, the design's (w = 5) {ise['soft']}")
    assert np.all(ise["soft"] > 1.5 * ise["own"])  # half the bandwidth: a slower error


def test_the_montecarlo_flies_it_and_a_fresh_worker_loads_it(tmp_path: Path) -> None:
    f = _folder(tmp_path)
    d, _ = load(f / "design.toml")
    spec = MonteCarloSpec(scenario=str(f / "s.toml"), controllers=("ctsmbaadc",), duration=1.0)
    summary = run_montecarlo(d, 6, seed=1, spec=spec, out_dir=f / "out")
    assert list(summary["controllers"]) == ["ctsmbaadc", "pd"]
    ise = summary["controllers"]["pd"]["ise"]
    assert all(0.0 < ise[ax]["p50"] <= ise[ax]["max"] for ax in ("roll", "pitch", "yaw"))
    assert f"| {TITLE} | ise |" in (f / "out" / "montecarlo.md").read_text()
    # a Dask worker is a process where nothing is registered: its job loads the design's law
    params = sample_parameters(d, spec, 6, 1)
    job = (d, spec, params, "pd", 7, np.arange(6), True, None)
    here = montecarlo._chunk_job(job)
    laws.USER_LAWS.clear()
    there = montecarlo._chunk_job(job)
    assert "pd" in laws.USER_LAWS
    np.testing.assert_array_equal(here["ise"], there["ise"])


def test_a_law_with_an_omega_row_is_tuned_by_the_rule_unless_the_design_sets_it(
        tmp_path: Path) -> None:
    ruled = _folder(tmp_path / "ruled", law_text=OMEGA_LAW, name="bw_law.py")
    d, _ = load(ruled / "design.toml")
    res = run_simulation(d, [str(ruled / "s.toml")], ["ctsmbaadc"], ruled / "out", plots=False)
    gains = res.tuning["s"]
    w = np.array(gains.omega["bw"])
    print(f"\nbw tuned by the equal-effort rule: omega {w}, ISE {gains.achieved_ise['bw']} "
          f"(target {gains.target_ise})")
    assert list(gains.omega) == ["bw"]  # no rival flown: only the law is tuned
    assert np.all((OMEGA_RANGE[0] <= w) & (w <= OMEGA_RANGE[1]))
    assert np.all(np.array(gains.achieved_ise["bw"]) <= np.array(gains.target_ise))
    assert res.metrics["s"]["bw"]["ise"] == pytest.approx(gains.achieved_ise["bw"], rel=1e-12)
    assert "| PD law of one bandwidth (bw) |" in (ruled / "out" / "tuning.md").read_text()
    # the design's [bw] omega: flown as set, nothing tuned
    fixed = _folder(tmp_path / "fixed", "omega = [8.0, 8.0, 8.0]\n", OMEGA_LAW, "bw_law.py")
    d, _ = load(fixed / "design.toml")
    res = run_simulation(d, [str(fixed / "s.toml")], ["ctsmbaadc"], fixed / "out", plots=False)
    assert res.tuning == {}
    text = (fixed / "out" / "tuning.md").read_text()
    assert "* PD law of one bandwidth (bw): omega = [8, 8, 8]" in text


def test_a_law_registered_again_under_its_name_is_built_afresh(tmp_path: Path) -> None:
    fast = _folder(tmp_path / "fast")
    slow = _folder(tmp_path / "slow", law_text=EXAMPLE.read_text().replace(
        "BANDWIDTH, DAMPING = 10.0, 0.8", "BANDWIDTH, DAMPING = 5.0, 0.8"))
    out = {}
    for f in (fast, slow, fast):
        d, _ = load(f / "design.toml")
        res = run_simulation(d, [str(f / "s.toml")], ["ctsmbaadc"], f / "out", plots=False)
        out.setdefault(f.name, []).append((res.metrics["s"]["pd"]["ise"],
                                           res.runs["s"]["pd"].extra["c_library"]))
    (ise_a, lib_a), (ise_b, lib_b) = out["fast"]
    assert ise_a == ise_b and lib_a == lib_b  # the same law again: the same flight
    assert out["slow"][0][1] != lib_a and out["slow"][0][0] != ise_a  # the other file's law


def test_names_the_simulator_refuses(tmp_path: Path) -> None:
    # a user law named as one of the simulator's own controllers
    f = _folder(tmp_path / "px4", law_text=EXAMPLE.read_text().replace('name="pd"', 'name="px4"'))
    d, _ = load(f / "design.toml")
    with pytest.raises(ValueError, match="the simulator has a controller of that name"):
        resolve_arguments(d, ["stabilisation"], None)
    # the user law's name is a controller only for a design naming it
    with pytest.raises(KeyError, match="unknown controller 'pd'"):
        resolve_arguments(default_design(), ["stabilisation"], ["ctsmbaadc", "pd"])
    with pytest.raises(ValueError, match="built-in law's name"):
        laws.register(replace(laws.LAWS["tc"], title="another tc"))
    with pytest.raises(TypeError):
        laws.register("pd")  # type: ignore[arg-type]
    assert laws.register(laws.LAWS["tc"]) is laws.LAWS["tc"] and laws.USER_LAWS == {}


def test_designer_simulate_with_law_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    # --law FILE on the built-in design: the file's law flown beside --controllers
    f = _folder(tmp_path)
    monkeypatch.chdir(f)
    code = main(["simulate", "--law", "pd_law.py", "--scenario", "s.toml", "--controllers",
                 "ctsmbaadc", "--no-plots", "-q", "--out", "o"])
    out = capsys.readouterr()
    assert code == 0, out.err[-2000:]
    assert f"| {TITLE} | " in out.out and "| CTSMBAADC | " in out.out
    rows = json.loads((f / "o" / "results.json").read_text())["tables"]["s"]
    assert [r["controller"] for r in rows] == ["ctsmbaadc", "pd"]
