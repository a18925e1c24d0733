"""The SIH plant preset predicts the SIH flight: with the design that was flown in PX4's SIH
(its 50 ms motors), `designer simulate --plant sih` shows the yaw-torque limit cycle that the
flight log shows, within +-25 % in frequency, and PX4's cascade none.  (How the cycle scales
with the motor lag: tests/test_deployed_check.py.)"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from designer.design import default_design, load_design
from designer.sim.run import limit_cycles, run_simulation

ULOG = Path(__file__).resolve().parents[2] / "shared" / "data" / "ulog"
FLOWN_YAW_HZ = 4.35  # `designer log sih_ctsm_sihdesign.ulg.xz` (docs/px4.md)


def sih_design():
    """The design flown in SIH (../shared/data/ulog/sih_design.toml), built here so that the
    test runs without the shared folder."""
    d = default_design()
    return replace(
        d,
        vehicle=replace(d.vehicle, mass=1.0, arm_length=0.2828, inertia=(0.025, 0.025, 0.030),
                        max_motor_thrust=5.0, yaw_moment_coefficient=0.02,
                        torque_max=(2.828, 2.828, 0.4)),
        loop=replace(d.loop, rate_hz=250.0),
    )


def test_sih_design_file_is_the_one_built_here():
    path = ULOG / "sih_design.toml"
    if not path.exists():
        pytest.skip(f"shared design file absent: {path}")
    assert load_design(path).to_dict() == sih_design().to_dict()


def _flown_yaw_hz() -> float:
    log = ULOG / "sih_ctsm_sihdesign.ulg.xz"
    if not log.exists():
        return FLOWN_YAW_HZ
    from designer.flightlog.metrics import compute_metrics
    from designer.flightlog.reading import read_ulog

    peak = compute_metrics(read_ulog(log)).spectra["torque"].peaks[2]
    assert peak is not None
    return peak.freq


def test_sih_preset_shows_the_flight_s_yaw_limit_cycle(tmp_path):
    d = sih_design()
    res = run_simulation(d, ["hover"], ["ctsmbaadc", "px4"], tmp_path, plant="sih", plots=False)
    flown = _flown_yaw_hz()
    yaw = limit_cycles(res.runs["hover"]["ctsmbaadc"])[2]
    print(f"\nsimulated yaw limit cycle {yaw}, flown {flown:.2f} Hz")
    assert yaw is not None and abs(yaw.freq - flown) <= 0.25 * flown
    assert limit_cycles(res.runs["hover"]["px4"]) == [None, None, None]
    assert "Hz" in (tmp_path / "oscillations.md").read_text()
