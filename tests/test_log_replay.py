"""``designer log --replay`` (designer/flightlog/replay.py): a SIH log's set-points flown again
through the module layer on the SIH preset, phase by phase against the flight."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from designer.cli import main
from designer.design import load_design
from designer.flightlog import read_ulog
from designer.flightlog.replay import PHASES, compare, replay_scenario, within
from designer.sim.run import SIH_PLANT

ULOG = Path(__file__).resolve().parents[2] / "shared" / "data" / "ulog"
LOG, DESIGN = ULOG / "sih_ctsm_sihdesign.ulg.xz", ULOG / "sih_design.toml"
pytestmark = pytest.mark.skipif(not LOG.exists(), reason=f"{LOG} absent (../shared not here)")


@pytest.fixture(scope="module")
def flight():
    return read_ulog(LOG), load_design(DESIGN)


def test_the_scenario_is_the_logs_setpoints(flight) -> None:
    log, design = flight
    rp = replay_scenario(log, design)
    eta_d, rate, _ = rp.scenario.reference(design)
    assert eta_d.shape == (rp.scenario.times(design).size, 3)
    # the 5 m move's +90 deg yaw turn is in the set-points, and its rate is fed forward
    assert np.ptp(np.unwrap(eta_d[:, 2])) == pytest.approx(np.pi / 2, abs=0.1)
    assert np.abs(rate[:, 2]).max() > 0.1
    assert 20.0 < rp.setpoint_rate_hz <= 260.0
    assert {k for k, v in rp.phases.items() if v} == set(PHASES)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_roll_and_pitch_errors_and_torque_variation_are_the_flights(flight, seed: int) -> None:
    """What docs/simulation.md claims of the replay: roll and pitch error RMS and torque
    variation within 1.5x of the flight's in every phase (the TV at 0.87-1.04x since the
    preset's gyro low-pass is PX4's second-order one; 1.7-1.8x with the first-order one; yaw
    is not matched: stated there)."""
    log, design = flight
    rows = compare(log, design, SIH_PLANT, seed=seed)
    assert [r["phase"] for r in rows] == list(PHASES)
    ok = within(rows, "err_rms")
    assert ok[:, :2].all(), ok
    ok = within(rows, "torque_tv")
    assert ok[:, :2].all(), ok


@pytest.fixture(scope="module")
def px4match():
    return (read_ulog(ULOG / "sih_ctsm_px4match.ulg.xz"),
            load_design(ULOG / "sih_px4match_design.toml"))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_px4match_yaw_is_the_flights_with_sih_damping(px4match, seed: int) -> None:
    """sih_ctsm_px4match (its slow yaw observer): with SIH_KDW's damping in the preset the
    hover and move yaw error RMS are the flight's within 1.5x (0.95-1.05x; 0.27 and 0.8x
    without the damping), and the roll/pitch error and torque variation in every phase."""
    log, design = px4match
    rows = compare(log, design, SIH_PLANT, seed=seed)
    err, tv = within(rows, "err_rms"), within(rows, "torque_tv")
    assert err[:, :2].all() and tv[:, :2].all(), (err, tv)
    yaw = {r["phase"]: ok for r, ok in zip(rows, err[:, 2], strict=True)}
    assert yaw["hover"] and yaw["move"], rows


def test_px4match_hover_yaw_is_not_the_flights_without_the_damping(px4match) -> None:
    """The contrast: the same replay without SIH_KDW (the preset before issue 26) gives a hover
    yaw error RMS outside 1.5x of the flight's (0.27-0.32x measured)."""
    log, design = px4match
    rows = compare(log, design, SIH_PLANT.with_(angular_damping=0.0), seed=0)
    hover = [r["phase"] for r in rows].index("hover")
    assert not within(rows, "err_rms")[hover, 2], rows[hover]


def test_cli(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["log", str(LOG), "--replay", "--design", str(DESIGN), "--out",
                 str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert text.count("\n| ") == 1 + len(PHASES) and "| hover |" in text
    assert (tmp_path / "replay.md").read_text() == text
    assert main(["log", str(LOG), "--replay"]) == 2
    assert "--replay needs --design" in capsys.readouterr().err
