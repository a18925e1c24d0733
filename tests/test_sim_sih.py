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
FLOWN_YAW_HZ = 4.35  # `designer log sih_ctsm_sihdesign.ulg.xz` (docs/results/px4_sitl_flights.md)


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


SMOOTH = Path(__file__).resolve().parents[1] / "docs" / "sih_smooth" / "design.toml"


def test_simulate_montecarlo_on_the_sih_preset_flies_around_it(tmp_path):
    """`designer simulate --plant sih --montecarlo N` randomises around the SIH preset (50 ms
    motors both ways, its per-axis gyro noise), not the rigid plant's 8-20 ms motors."""
    import json

    from designer.cli import main

    out = tmp_path / "mc"
    # the load scenario, which the Monte-Carlo flew whatever --scenario said until it flew the
    # scenarios named (on the stabilisation one, 1 of these 6 smooth-variant flights diverges)
    rc = main(["simulate", str(SMOOTH), "--plant", "sih", "--scenario", "load",
               "--controllers", "ctsmbaadc", "--no-plots", "-q", "--montecarlo", "6",
               "--out", str(out)])
    assert rc == 0
    mc = json.loads((out / "montecarlo.json").read_text())
    p = mc["parameters"]
    assert 0.040 <= p["motor_tau_up"]["min"][0] <= p["motor_tau_up"]["max"][0] <= 0.060
    assert p["motor_tau_down"] == p["motor_tau_up"]  # SIH_T_TAU both ways
    assert [round(x, 12) for x in p["gyro_noise"]["max"]] <= [0.28, 0.14, 0.06]
    assert p["gyro_noise"]["max"][2] < p["gyro_noise"]["max"][1] < p["gyro_noise"]["max"][0]
    assert "motor lag up 40–60 ms (down 1×)" in (out / "montecarlo.md").read_text()


def test_the_montecarlo_of_each_preset_is_one_rule():
    """simulate and tune build the same spec; the rigid plant's Monte-Carlo is the one it always
    was (8-20 ms up, 2x down, the same draws)."""
    import math

    import numpy as np

    from designer import tune
    from designer.sim.montecarlo import MonteCarloSpec, preset_spec, sample_parameters
    from designer.sim.run import SIH_PLANT

    sih = preset_spec("sih", scenario="hover", controllers=("ctsmbaadc",), duration=1.0)
    assert tune.mc_spec("sih", "hover", 1.0) == sih
    assert sih.base == SIH_PLANT and sih.motor_tau_up == pytest.approx((0.04, 0.06))
    assert sih.motor_down_ratio == 1.0
    # the default spec, named after its preset (the label montecarlo.md prints)
    assert preset_spec("rigid") == MonteCarloSpec(preset="rigid")
    assert preset_spec("euler").motor_tau_up == (0.0, 0.0)
    d = default_design()
    got = sample_parameters(d, preset_spec("rigid"), 50, 7)
    rng = np.random.default_rng(np.random.SeedSequence(7).spawn(1)[0])  # the former draws
    ang = rng.uniform(0.0, 2.0 * math.pi, 50)
    up = rng.uniform(0.008, 0.020, 50)
    inertia = 1.0 + rng.uniform(-0.3, 0.3, (50, 3))
    gyro = rng.uniform(0.0, 2 * 0.007, 50)
    att = rng.uniform(0.0, 2 * 0.0002, 50)
    assert np.array_equal(got["motor_tau_up"][:, 0], up)
    assert np.array_equal(got["motor_tau_down"][:, 0], 2.0 * up)
    assert np.array_equal(got["inertia_scale"], inertia)
    assert np.array_equal(got["gyro_noise"][:, 0], gyro)
    assert np.array_equal(got["att_noise"][:, 0], att)
    assert np.array_equal(got["load_position"][:, 0], d.vehicle.arm_length * np.cos(ang))
    g = sample_parameters(d, sih, 50, 7)["gyro_noise"]  # per axis, SIH's ratios
    assert g.shape == (50, 3) and np.allclose(g[:, 1] / g[:, 0], 0.5)
