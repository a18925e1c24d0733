"""The smooth SIH variant (docs/sih_smooth/design.toml), as flown in PX4 SIH.

What the flights relied on, checked in simulation on the SIH preset
(docs/results/sih_smooth.md, "The smooth SIH variant"), at each of three noise seeds against
the simulated PX4 cascade (with its 2 Hz yaw torque filter) on the same draws: every check
passes; no hover limit cycle; the normalised torque varies less on roll and pitch, the yaw
torque at most twice as much, and the motor commands at most 1.3x as much.  Measured on the
preset as PX4 SIH has it (PX4's second-order gyro low-pass, SIH_KDW; issue 26), 20 s hover,
seeds 0-2: torque TV 1.04-1.07 / 0.51-0.52 / 0.029-0.032 /s against 4.50-4.62 / 2.22-2.26 /
0.032-0.033, motor TV 0.82-0.84 against 3.55-3.61 (the cascade at PX4's torque scale and with
its D-term low-pass factor PX4's AlphaFilter's, 2026-12-24; against the former 0.71x / 0.5x
cascade 3.54-3.63 / 1.74-1.78 / 0.016-0.017, motor 2.79-2.84; with the former first-order
filter, 12 s:
2.07-2.14 / 1.01-1.04 / 0.032-0.033 against 7.60-7.88 / 3.70-3.82 / 0.019-0.020, motor
1.63-1.67 against 6.01-6.12).  The 20 s hover: at 12 s the detector finds a yaw peak at 1.28 Hz
of 0.0016 N m (0.8 % of torque_max) at seed 1, gone at 20 and 30 s (the Limit cycle row: none,
margin 7.2).  Not claimed: the simulated hover's attitude-error RMS, which is larger than the
cascade's (0.27-0.33 / 0.15-0.18 / 0.15 deg against 0.19-0.20 / 0.09-0.11 / 0.04-0.06: the
noise alone drives it, where the stiffer cascade wins; the SIH flight, with its position loop
and yaw turn, has 1.28 deg against stock's 1.97)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from designer.analysis import run_checks
from designer.analysis.result import Verdict
from designer.design import load_design
from designer.sim.kernel import simulate_compiled
from designer.sim.run import limit_cycles, log_comparable, plant_config
from designer.sim.scenarios import hover

DESIGN = Path(__file__).resolve().parents[1] / "docs" / "sih_smooth" / "design.toml"


@pytest.fixture(scope="module")
def design():
    return load_design(DESIGN)


def test_every_check_passes(design):
    rows = run_checks(design)
    bad = [(r.check, r.verdict.name, r.value) for r in rows if r.verdict is not Verdict.PASS]
    assert not bad, bad


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sih_hover_is_smooth_and_without_a_cycle(design, seed):
    sc = hover()  # 20 s: at 12 s seed 1's yaw shows a 1.28 Hz peak of 0.0016 N m (see above)
    cfg = plant_config("sih")
    res = simulate_compiled(design, sc, cfg, seed=seed, record=True)
    assert limit_cycles(res) == [None, None, None]
    ours = log_comparable(res, design)
    px4 = log_comparable(simulate_compiled(design, sc, cfg, seed=seed, record=True,
                                           controller="px4"), design)
    print(f"\nSIH hover, seed {seed}: torque TV {ours['torque_tv'].round(4)} vs PX4 "
          f"{px4['torque_tv'].round(4)}; motor TV {ours['motor_tv']:.3g} vs {px4['motor_tv']:.3g}")
    assert np.all(ours["torque_tv"][:2] < px4["torque_tv"][:2])
    assert ours["torque_tv"][2] <= 2.0 * px4["torque_tv"][2]
    assert ours["motor_tv"] <= 1.3 * px4["motor_tv"]
