"""The command line: exit codes, stdout for results, stderr for errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from designer.analysis import CHECKS
from designer.cli import main
from designer.design import default_design, load_design


def run(*args: str) -> subprocess.CompletedProcess:
    """The command in a process of its own: for what the process itself shows (--help)."""
    return subprocess.run(
        [sys.executable, "-m", "designer.cli", *args], capture_output=True, text=True, timeout=300
    )


def cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of the command run in-process."""
    code = main(list(args))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_help():
    r = run("--help")
    assert r.returncode == 0 and "check" in r.stdout and "Exit status" in r.stdout


def test_check_builtin_passes(capsys, checks_once):
    code, out, err = cli(capsys, "check")
    assert code == 0, err
    assert "Lemma 1 exponents" in out and "0.538462" in out and "0 FAIL" in out
    assert err == ""


def test_check_json(capsys, checks_once):
    assert main(["check", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["ok"] is True and len(doc["checks"]) == len(CHECKS)
    assert {c["verdict"] for c in doc["checks"]} <= {"PASS", "WARN"}


def test_check_alpha1_fails_with_fix(design_file, capsys):
    path = design_file(("alpha1 = 0.5385", "alpha1 = 0.6"))
    assert main(["check", str(path)]) == 1
    out = capsys.readouterr().out
    assert "FAIL" in out and "7/13" in out and "0.538462" in out


def test_check_negative_k2_fails_hurwitz(design_file, capsys):
    path = design_file(("k2 = [23.0, 16.5, 16.5]", "k2 = [23.0, -1.0, 16.5]"))
    assert main(["check", str(path), "--json"]) == 1
    doc = json.loads(capsys.readouterr().out)
    verdicts = {c["check"]: c["verdict"] for c in doc["checks"]}
    assert verdicts["Hurwitz (manifold)"] == "FAIL"


def test_bad_input_exit_2_on_stderr(design_file, capsys):
    path = design_file(("L = 1.2", "L = nan"))
    assert main(["check", str(path)]) == 2
    cap = capsys.readouterr()
    assert cap.out == ""
    assert str(path) in cap.err and "observer.L = nan" in cap.err and "finite" in cap.err


def test_usage_error_exit_2(capsys):
    code, _, err = cli(capsys, "check", "--no-such-flag")
    assert code == 2 and "usage" in err


def test_init_writes_loadable_commented_file(tmp_path, capsys):
    p = tmp_path / "d.toml"
    assert main(["init", str(p)]) == 0
    text = p.read_text()
    assert "# " in text and "[controller]" in text
    assert load_design(p) == default_design()
    assert main(["init", str(p)]) == 2  # refuses to overwrite
    assert "exists" in capsys.readouterr().err
    assert main(["init", str(p), "--force"]) == 0


def test_init_stdout(capsys):
    assert main(["init", "-"]) == 0
    assert "[observer]" in capsys.readouterr().out


@pytest.mark.parametrize("cmd", ["init", "check"])
def test_subcommand_help(cmd):
    r = run(cmd, "--help")
    assert r.returncode == 0 and "usage" in r.stdout


def test_simulate_and_report(tmp_path, capsys, checks_once):
    # the commands' plumbing, not the numbers: the stabilisation's first second
    sc = tmp_path / "short.toml"
    sc.write_text('[scenario]\nname = "short"\nduration = 1.0\n'
                  'initial_attitude = [20.0, -20.0, 15.0]\n')
    out = tmp_path / "sim"
    code, stdout, err = cli(capsys, "simulate", "--scenario", str(sc), "--controllers",
                            "ctsmbaadc,px4", "--plant", "euler", "--no-plots", "-q", "--out",
                            str(out))
    assert code == 0, err
    assert "| CTSMBAADC |" in stdout and "ISE" in stdout
    assert (out / "table2_short.csv").is_file()
    code, _, err = cli(capsys, "report", "--out", str(out))
    assert code == 0, err
    text = (out / "report.md").read_text()
    assert "Lemma 1 exponents" in text and "CTSMBAADC" in text


def test_simulate_montecarlo_runs_the_chosen_controllers(tmp_path, capsys, checks_once):
    out = tmp_path / "sim"
    # PX4's cascade, the one rival without a tuning flight, on the compiled rigid plant: the
    # selection is under test, not the rivals' tuning (tests/test_sim_kernel.py flies every
    # rival on randomised Monte-Carlo flights)
    code, _, err = cli(capsys, "simulate", "--scenario", "stabilisation", "--controllers",
                       "ctsmbaadc,px4", "--plant", "ideal-rigid", "--no-plots", "-q",
                       "--montecarlo", "3", "--out", str(out))
    assert code == 0, err
    mc = (out / "montecarlo.md").read_text()
    assert "| CTSMBAADC | ise |" in mc and "| PX4 cascade | ise |" in mc
    assert "TC" not in mc and "BSSMC" not in mc and "ANFTSMC" not in mc


def test_simulate_montecarlo_drop_diverged_lists_them(tmp_path, checks_once):
    out = tmp_path / "sim"
    assert main(["simulate", "--scenario", "stabilisation", "--controllers", "ctsmbaadc",
                 "--plant", "ideal-rigid", "--no-plots", "-q", "--montecarlo", "2",
                 "--drop-diverged", "--out", str(out)]) == 0
    mc = json.loads((out / "montecarlo.json").read_text())
    assert mc["diverged"] == {"ctsmbaadc": []} and mc["n"] == 2


def test_simulate_montecarlo_flies_the_scenarios_named(tmp_path, capsys, checks_once):
    """--montecarlo flies each --scenario given (it flew the load scenario whatever --scenario
    said), one file set per scenario when there are several; load when none is given."""
    common = ["--controllers", "ctsmbaadc", "--plant", "ideal-rigid", "--no-plots", "-q",
              "--montecarlo", "2"]
    one = tmp_path / "one"
    assert main(["simulate", "--scenario", "stabilisation", *common, "--out", str(one)]) == 0
    assert json.loads((one / "montecarlo.json").read_text())["scenario"] == "stabilisation"
    assert "scenario stabilisation, seed 0" in (one / "montecarlo.md").read_text()
    two = tmp_path / "two"
    assert main(["simulate", "--scenario", "tracking", "--scenario", "stabilisation", *common,
                 "--out", str(two)]) == 0
    for name in ("tracking", "stabilisation"):
        assert json.loads((two / f"montecarlo_{name}.json").read_text())["scenario"] == name
        assert (two / f"montecarlo_{name}.csv").is_file()
    both = (two / "montecarlo.md").read_text()
    assert 0 < both.index("scenario tracking,") < both.index("scenario stabilisation,")
    assert not (two / "montecarlo.json").exists()
    assert both in capsys.readouterr().out
    default = tmp_path / "default"
    assert main(["simulate", *common, "--out", str(default)]) == 0
    assert json.loads((default / "montecarlo.json").read_text())["scenario"] == "load"


def test_simulate_montecarlo_names_the_plant_preset(tmp_path, checks_once):
    """montecarlo.md says around which preset the noise is drawn ("the sih plant preset's"), not
    "the base plant's"; a spec built by hand, with no preset, still says the base plant."""
    from designer.sim.montecarlo import MonteCarloSpec, run_montecarlo

    sc = tmp_path / "short.toml"
    sc.write_text('[scenario]\nname = "short"\nduration = 0.5\n')
    out = tmp_path / "sim"
    assert main(["simulate", "--scenario", str(sc), "--controllers", "ctsmbaadc", "--plant",
                 "sih", "--no-plots", "-q", "--montecarlo", "2", "--out", str(out)]) == 0
    mc = (out / "montecarlo.md").read_text()
    assert "gyro and attitude noise 0–2× the sih plant preset's," in mc
    assert json.loads((out / "montecarlo.json").read_text())["spec"]["preset"] == "sih"
    spec = MonteCarloSpec(scenario=str(sc), controllers=("ctsmbaadc",))
    run_montecarlo(default_design(), 2, 0, tmp_path / "own", spec=spec)
    assert "0–2× the base plant's," in (tmp_path / "own" / "montecarlo.md").read_text()


def test_simulate_backends_print_the_same_table(tmp_path, capsys, checks_once):
    tables = []
    for backend in ("compiled", "numpy"):
        out = tmp_path / backend
        code, _, err = cli(capsys, "simulate", "--scenario", "stabilisation", "--controllers",
                           "ctsmbaadc,px4", "--backend", backend, "--no-plots", "-q", "--out",
                           str(out))
        assert code == 0, err
        tables.append((out / "table2_stabilisation.md").read_text())
    assert tables[0] == tables[1]  # the printed digits (4 significant)


def test_simulate_bad_controller_exit_2(tmp_path, capsys):
    code, _, err = cli(capsys, "simulate", "--controllers", "nope", "--out", str(tmp_path / "s"))
    assert code == 2 and "unknown controller" in err
    assert not (tmp_path / "s").exists()


def test_report_without_results_exit_2(tmp_path, capsys):
    code, _, err = cli(capsys, "report", "--out", str(tmp_path / "none"))
    assert code == 2 and "designer simulate" in err


def test_generate_refuses_failing_design_and_writes_nothing(design_file, tmp_path, capsys):
    path = design_file(("alpha1 = 0.5385", "alpha1 = 0.6"))
    out = tmp_path / "gen"
    code, _, err = cli(capsys, "generate", str(path), "-o", str(out))
    assert code == 1 and "Lemma 1" in err
    assert not out.exists()


def test_generate_bad_input_writes_nothing(design_file, tmp_path, capsys):
    path = design_file(('c_prefix = "ctsm"', 'c_prefix = "a b"'))
    out = tmp_path / "gen"
    code, _, err = cli(capsys, "generate", str(path), "-o", str(out))
    assert code == 2 and "module.c_prefix" in err
    assert not out.exists()


def test_check_fits_100_columns_details_under_verbose(capsys, checks_once):
    assert main(["check"]) == 0
    out = capsys.readouterr().out
    assert max(len(line) for line in out.splitlines()) <= 100
    assert "\033[" not in out  # not a terminal: no colour
    assert "Routh" not in out and "rules: --verbose or --json" in out
    assert "fix: nu >= 1" in out  # a WARN row shows its fix
    assert main(["check", "--verbose"]) == 0
    out = capsys.readouterr().out
    assert max(len(line) for line in out.splitlines()) <= 100
    assert "rule: 0 < alpha2 < 1" in out


def test_check_colour_only_on_a_terminal_without_no_color(monkeypatch, checks_once):
    import io

    from designer.cli import use_colour

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    monkeypatch.delenv("NO_COLOR", raising=False)
    monkeypatch.setenv("TERM", "xterm")
    assert use_colour(Tty()) and not use_colour(io.StringIO())
    monkeypatch.setenv("NO_COLOR", "1")
    assert not use_colour(Tty())
    monkeypatch.delenv("NO_COLOR")
    tty = Tty()
    monkeypatch.setattr(sys, "stdout", tty)
    assert main(["check"]) == 0
    assert "\033[33mWARN" in tty.getvalue() and "\033[32mPASS" in tty.getvalue()


def test_laws_lists_every_registered_law_and_its_parameters(capsys):
    from designer.laws import LAWS
    from designer.parameters import CTSMBAADC_PARAMS

    assert main(["laws", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [x["name"] for x in doc] == ["ctsmbaadc", *LAWS]
    assert {"bssmc", "bssmc_sign", "tc", "tc_explicit", "anftsmc", "px4_cascade"} <= set(LAWS)
    tables = {"ctsmbaadc": CTSMBAADC_PARAMS, **{n: law.params for n, law in LAWS.items()}}
    for law in doc:
        assert [(p["design_key"], p["min"], p["max"]) for p in law["parameters"]] == [
            (p.design_key, p.lo, p.hi) for p in tables[law["name"]]]
    assert main(["laws"]) == 0
    text = capsys.readouterr().out
    assert all(f"{name}: " in text for name in tables) and "bssmc.omega" in text
