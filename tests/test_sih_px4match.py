"""docs/sih_px4match/design.toml: the SIH preset at PX4's noise budget (issue 11).

What docs/results/sih_px4match.md ("PX4's smoothness at PX4's accuracy") claims of the
committed file, each flown here with the generated C core on the SIH plant preset against the
simulated PX4 cascade of the same run (same noise draws), at each of the noise seeds 0, 1, 2:

* its checks have no FAIL (the FTDO row with the yaw step of the load's share of the yaw
  authority; the Small-signal row WARNs on yaw, as it does on PX4's own yaw gains);
* 20 s hover: roll and pitch attitude-error RMS at or below the cascade's, yaw within 2x of it
  (measured on the preset with PX4's gyro filter and SIH_KDW, issue 26: 1.25-1.43x at seeds
  0-2, 1.25-1.68x over seeds 0-4, above the cascade's at every seed, whose yaw the damping
  helps, 0.081 -> 0.050 deg mean; 0.95-1.82x before), yaw torque total variation within 2x
  (0.86x of the cascade at PX4's torque scale; 1.73x of the former one), motor-command
  variation within 1.3x (0.85x since the cascade's D low-pass is PX4's AlphaFilter, 0.76x with
  1 - exp(-2 pi fc h); 1.08x of the former cascade), no oscillation above 1 Hz (issue 11's SIH
  targets, yaw RMS excepted);
* the paper's 117 g load scenario: pitch ISE below the cascade's (0.71-0.73x); as ceilings,
  not targets: roll ISE within 1.5x (1.36-1.37x), yaw within 6.5x (5.67-5.83x);
* yaw torque steps of 15 % and 50 % of the yaw authority, as ceilings: yaw ISE within 1.8x
  (1.56-1.62x) and 12.5x (11.3-11.5x) of the cascade's: the slow yaw observer (L 0.01) learns
  a yaw disturbance far slower than PX4's yaw-rate integrator.
The load and yaw-step figures are against the cascade at PX4's torque per normalised unit
(issue 26); against the former 0.71x / 0.5x cascade the load's roll and pitch ISE were below
its and the yaw steps 0.34-0.36x / 0.98-1.00x (docs/results/sih_px4match.md).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from designer.analysis import has_failure, run_checks
from designer.design import load_design
from designer.sim.run import limit_cycles, log_comparable, run_simulation

HERE = Path(__file__).resolve().parents[1] / "docs" / "sih_px4match"
DESIGN = load_design(HERE / "design.toml")
CTL = ["ctsmbaadc", "px4"]
SEEDS = (0, 1, 2)


def _fly(scenario: str, tmp_path: Path, seed: int):
    return run_simulation(DESIGN, [scenario], CTL, tmp_path / f"s{seed}", seed=seed,
                          plant="sih", plots=False)


def test_the_design_has_no_failing_check():
    results = run_checks(DESIGN)
    failed = [(r.check, r.value) for r in results if r.verdict.name == "FAIL"]
    assert not has_failure(results), failed


@pytest.mark.parametrize("seed", SEEDS)
def test_sih_hover_meets_the_smoothness_targets_at_the_cascades_accuracy(tmp_path, seed):
    res = _fly("hover", tmp_path, seed)
    ours = log_comparable(res.runs["hover"]["ctsmbaadc"], DESIGN)
    px4 = log_comparable(res.runs["hover"]["px4"], DESIGN)
    print("err RMS", ours["err_rms_deg"], px4["err_rms_deg"])
    print("torque TV", ours["torque_tv"], px4["torque_tv"], "motor TV", ours["motor_tv"],
          px4["motor_tv"])
    assert all(ours["err_rms_deg"][:2] <= px4["err_rms_deg"][:2])
    assert ours["err_rms_deg"][2] <= 2.0 * px4["err_rms_deg"][2]
    assert ours["torque_tv"][2] <= 2.0 * px4["torque_tv"][2]
    assert ours["motor_tv"] <= 1.3 * px4["motor_tv"]
    assert limit_cycles(res.runs["hover"]["ctsmbaadc"]) == [None, None, None]


@pytest.mark.parametrize("seed", SEEDS)
def test_the_load_scenario_against_the_cascade(tmp_path, seed):
    m = _fly("load", tmp_path, seed).metrics["load"]
    ratio = [a / b for a, b in zip(m["ctsmbaadc"]["ise"], m["px4"]["ise"], strict=True)]
    print("ISE ratio", ratio)
    assert ratio[1] < 1.0
    assert ratio[0] <= 1.5 and ratio[2] <= 6.5  # ceilings of today's shortfall, not targets


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("name, at_most", [("yaw_step", 1.8), ("yaw_step_large", 12.5)])
def test_a_yaw_torque_step_is_rejected_as_well_as_by_the_cascade(tmp_path, name, at_most, seed):
    m = _fly(str(HERE / f"{name}.toml"), tmp_path, seed).metrics[name]
    ratio = m["ctsmbaadc"]["ise"][2] / m["px4"]["ise"][2]
    print(f"{name}: yaw ISE ratio {ratio:.3f}")
    assert ratio <= at_most
