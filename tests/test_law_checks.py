"""The check rows of any law (designer/analysis/law_checks.py): each built-in law passes with
the equal-effort rule's gains on the built-in design; a gain too high for the loop rate fails
the linear and the discrete rows; a value outside its row's range fails Parameter ranges and
skips the flights; `designer check --law` and `generate --law` act on the verdicts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from designer.analysis.law_checks import check_law
from designer.analysis.result import Verdict
from designer.cli import main
from designer.design import default_design
from designer.laws import LAWS, get

D = default_design()
OMEGA = {"omega": (12.0, 12.0, 6.0)}
# the twisting laws' gains grow as omega^3: about the equal-effort rule's bandwidths for them
# (1.13 / 0.87 / 0.85 and 1.03 / 0.87 / 0.89 rad/s on the built-in design)
OMEGA_OF = {"tc": {"omega": (1.1, 0.9, 0.9)}, "tc_explicit": {"omega": (1.0, 0.9, 0.9)}}
ROWS = ("Parameter ranges", "Linear closed loop", "Discrete closed loop", "Small-signal gain",
        "Deployed closed loop", "Actuators", "Loop timing", "PX4 names")


@pytest.mark.parametrize("name", tuple(LAWS))
def test_built_in_laws_have_no_failure(name: str) -> None:
    rows = check_law(D, get(name), OMEGA_OF.get(name, OMEGA))
    assert tuple(r.check for r in rows) == ROWS
    assert all(r.verdict is not Verdict.FAIL for r in rows), [r for r in rows]
    disc = rows[2]  # PX4's cascade too since its torque scale is PX4's (at 0.5x that on yaw
    assert disc.verdict is Verdict.PASS, disc  # it was still settling after 5 s: a WARN)
    small, deployed = rows[3], rows[4]
    if name in ("bssmc_sign", "tc", "tc_explicit", "anftsmc"):  # a sign or sig^a at rest:
        assert small.verdict is Verdict.WARN and "unstable at noise level" in small.fix
        assert deployed.verdict is Verdict.WARN and "limit cycle" in deployed.fix  # it cycles
    if name in ("bssmc", "px4_cascade"):  # smooth at rest: no cycle
        assert deployed.verdict is Verdict.PASS, deployed
    lin = rows[1]
    if name == "bssmc":  # smooth at rest inside its boundary layer: a linear part decides
        assert lin.verdict is Verdict.PASS and "spectral radius 0.98" in lin.value
    if name in ("bssmc_sign", "tc", "tc_explicit", "anftsmc"):  # sign, sig^(1/3), sig^(1/2)
        assert lin.verdict is Verdict.WARN and "not differentiable" in lin.value
    assert rows[-1].verdict is Verdict.PASS and f"module {name}_att_control" in rows[-1].value


def test_twisting_at_a_rival_s_bandwidth_chatters_on_eq_2_and_diverges_deployed() -> None:
    """12 rad/s is 1500x the twisting gains of the rule's ~1 rad/s (omega^3): forward Euler's
    sign integrator chatters at the torque limit on eq. 2 (WARN), and with the design's motor
    lag and a sample of delay the loop diverges (the Deployed closed loop row's FAIL)."""
    rows = check_law(D, get("tc_explicit"), OMEGA)
    disc, deployed = rows[2], rows[4]
    assert disc.verdict is Verdict.WARN and "chattering" in disc.value
    assert deployed.verdict is Verdict.FAIL and "diverged" in deployed.value


def test_px4_cascade_linear_part_by_differences_is_stable() -> None:
    lin = check_law(D, get("px4_cascade"), {})[1]
    assert lin.verdict is Verdict.PASS and "central differences" in lin.value
    rho = float(lin.value.split()[2])
    assert 0.99 < rho < 1.0  # the rate integrator's slow mode


def test_gain_too_high_for_the_loop_rate_fails() -> None:
    rows = check_law(D, get("bssmc"), {"omega": (900.0, 900.0, 900.0)})
    assert rows[1].verdict is Verdict.FAIL and float(rows[1].value.split()[2]) > 1.0
    assert rows[2].verdict is Verdict.FAIL


def test_value_outside_its_range_fails_and_skips_the_flights() -> None:
    rows = check_law(D, get("bssmc"), {"omega": (0.001, 12.0, 6.0)})
    assert rows[0].verdict is Verdict.FAIL and "bssmc.omega[0] = 0.001" in rows[0].value
    assert [r.verdict for r in rows[1:5]] == [Verdict.FAIL] * 4
    assert all("not run" in r.value for r in rows[1:5])


def _design_with(tmp_path: Path, omega: float) -> Path:
    p = tmp_path / "d.toml"
    assert main(["init", "--law", "bssmc", str(p)]) == 0
    text = p.read_text()
    assert "# omega = ..." in text
    lines = [f"omega = {omega}" if line.startswith("# omega = ...") else line
             for line in text.splitlines()]
    p.write_text("\n".join(lines) + "\n")
    return p


def test_cli_check_and_generate_act_on_the_verdicts(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    good = _design_with(tmp_path, 12.0)
    assert main(["check", str(good)]) == 0
    out = capsys.readouterr().out
    assert "law bssmc" in out and "0 FAIL" in out
    bad = tmp_path / "bad.toml"
    bad.write_text(good.read_text().replace("omega = 12.0", "omega = 900"))
    assert main(["check", str(bad)]) == 1
    assert main(["generate", str(bad), "-o", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "check failed: Linear closed loop" in err and not (tmp_path / "out").exists()
    assert main(["generate", str(bad), "-o", str(tmp_path / "out"), "--ignore-checks"]) == 0
    assert (tmp_path / "out" / "c" / "bssmc_f32.c").is_file()


def test_design_section_sets_the_gain_the_core_is_generated_with(tmp_path: Path) -> None:
    p = _design_with(tmp_path, 7.5)
    assert main(["generate", str(p), "-o", str(tmp_path / "g")]) == 0
    text = (tmp_path / "g" / "c" / "bssmc_f64.c").read_text()
    assert np.sum([line.strip() == "p->omega[0] = 7.5;" for line in text.splitlines()]) == 1
