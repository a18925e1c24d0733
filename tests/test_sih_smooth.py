"""The smooth SIH variant (docs/sih_smooth/design.toml), as flown in PX4 SIH.

What the flights relied on, checked in simulation on the SIH preset
(docs/results/sih_smooth.md, "The smooth SIH variant"), at each of three noise seeds against
the simulated PX4 cascade (with its 2 Hz yaw torque filter) on the same draws: every check
passes; no hover limit cycle; the normalised torque varies less on roll and pitch, the yaw
torque at most twice as much, and the motor commands at most 1.3x as much.  Measured (12 s,
seeds 0-2): torque TV 2.07-2.14 / 1.01-1.04 / 0.032-0.033 /s against 7.60-7.88 / 3.70-3.82 /
0.019-0.020, motor TV 1.63-1.67 against 6.01-6.12.  Not claimed: the simulated hover's
attitude-error RMS, which is larger than the cascade's (0.27-0.28 / 0.14-0.18 / 0.17-0.22 deg
against 0.19-0.21 / 0.10-0.11 / 0.06-0.09: the noise alone drives it, where the stiffer cascade
wins; the SIH flight, with its position loop and yaw turn, has 1.28 deg against stock's
1.97)."""

from __future__ import annotations

from dataclasses import replace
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
    sc = replace(hover(), duration=12.0)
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
