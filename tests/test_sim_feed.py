"""The simulator's PX4 feed (PlantConfig.feed = "px4", designer/sim/feed.py): the compiled loop
steps the core's generated module layer, the functions the PX4 module calls, with the uORB
fields as the module passes them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from designer.attitude import quaternion_from_euler
from designer.build import defined_symbols
from designer.design import default_design
from designer.law import params_vector
from designer.layer_build import CModule
from designer.sim import feed
from designer.sim.feed import START_US, LayerStep, timeline
from designer.sim.kernel import simulate_compiled
from designer.sim.plants import PlantConfig
from designer.sim.scenarios import tracking

ROOT = Path(__file__).resolve().parents[1]
D = default_design()


def _body(text: str) -> str:
    """The file after its "generated ... do not edit" preamble (which names the source)."""
    return text.split("*/\n", 1)[1]


def test_the_simulator_flies_the_module_layer_the_module_ships() -> None:
    layer = LayerStep.of(D, "f32", "ctsmbaadc")
    symbols = {name for _, name in defined_symbols(layer.lib)}
    assert "ctsm_f32_module_step" in symbols and "ctsm_f32_step" in symbols
    shipped = ROOT / "generated" / "px4" / D.module.name / "ctsm_f32_module.c"
    files = feed._sources(layer.step, D)  # what the library was compiled from
    assert _body(files["c/ctsm_f32_module.c"]) == _body(shipped.read_text())
    assert _body(files["c/ctsm_f32_module.h"]) == _body(shipped.with_suffix(".h").read_text())


def test_timeline() -> None:
    t, sp = timeline(D, 41, 0.0, 50.0, 0)
    period = round(D.dt * 1e6)
    assert t[0] == START_US and np.all(np.diff(t.astype(np.int64)) == period)
    every = round(D.loop.rate_hz / 50.0)
    assert list(sp[:every + 1]) == [0] * every + [every]
    tj, _ = timeline(D, 400, 200.0, 50.0, 3)
    d = np.diff(tj.astype(np.int64)) - period
    assert 100 < d.std() < 400 and np.all(np.abs(d) < period)
    with pytest.raises(ValueError, match="setpoint_rate_hz"):
        timeline(D, 4, 0.0, 0.0, 0)


def _replay_through_the_layer(cfg: PlantConfig, seed: int, k: int) -> tuple[int, int, int]:
    """Replay one compiled tracking flight through the layer by ctypes, field by field as the
    PX4 module fills its input (timestamps, the set-point held with its yaw rate, the report
    of the last published torque; nothing stepped on a lost sample): the torques agree bit for
    bit.  (samples whose yaw rate was fed, lost samples, steps after a loss)."""
    sc = tracking()
    r = simulate_compiled(D, sc, cfg, n=1, seed=seed, record=True)
    torque = r.extra["record"]["torque"][:k, 0]
    q, w = r.extra["c_inputs"]["q"][:k, 0], r.extra["c_inputs"]["omega"][:k, 0]
    layer = LayerStep.of(D, "f32", "ctsmbaadc")
    m = CModule(layer.lib, "f32", "ctsm_f32", D.dt, D.loop.stale_timeout, params_vector(D))
    n = sc.times(D).size
    ts, spk = timeline(D, n, cfg.dt_jitter_us, cfg.setpoint_rate_hz, seed)
    lost = feed.gaps(n, cfg.dt_gap_rate, seed)
    eta_d, eta_d_dot, _ = sc.reference(D)
    qref = quaternion_from_euler(eta_d)
    fed, last, after_loss = 0, 0, 0
    for i in range(k):
        if lost[i]:
            np.testing.assert_array_equal(torque[i], torque[i - 1], str(i))
            continue
        s = m.sample(timestamp_sample=int(ts[i]), setpoint_timestamp=int(ts[spk[i]]),
                     allocator_timestamp=last, now=int(ts[i]), q=q[i], omega=w[i],
                     q_sp=qref[spk[i]], yaw_sp_move_rate=eta_d_dot[spk[i], 2])
        out = m.step(s)
        fed += m.m.yaw_fed
        after_loss += bool(i and lost[i - 1])
        last = int(ts[i])
        np.testing.assert_array_equal(np.float32(out["torque"]), np.float32(torque[i]), str(i))
    return fed, int(lost[:k].sum()), after_loss


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_each_step_is_the_layers_step_with_the_fields_as_the_module_passes_them(seed: int) -> None:
    """Set-points at 50 Hz, 150 us of jitter; without motors the allocator reports nothing
    unallocated."""
    cfg = PlantConfig(feed="px4", allocation=False, dt_jitter_us=150.0, setpoint_rate_hz=50.0)
    fed, lost, _ = _replay_through_the_layer(cfg, seed, 600)
    assert lost == 0
    assert fed > 300  # the tracking's yaw set-point moves: its rate was fed forward


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lost_gyro_samples_skip_the_step(seed: int) -> None:
    """With dt_gap_rate a lost sample steps nothing (the torque held); the next step is given
    its own timestamp (the layer measures the longer dt) and the allocator report of the last
    published torque."""
    cfg = PlantConfig(feed="px4", allocation=False, dt_jitter_us=80.0, setpoint_rate_hz=50.0,
                      dt_gap_rate=0.1)
    _, lost, after_loss = _replay_through_the_layer(cfg, seed, 400)
    assert 20 < lost < 70 and after_loss > 10
    with pytest.raises(ValueError, match="dt_gap_rate"):
        feed.gaps(10, 0.5, 0)


def test_the_px4_feed_changes_what_the_core_is_given() -> None:
    """Same flight, both feeds: the paper's gives the exact reference (the core's filter on
    every axis for CTSMBAADC), PX4's the held set-point and the yaw rate: yaw tracks closer
    with the rate fed forward, roll and pitch follow a 50 Hz staircase."""
    sc = tracking()
    paper = simulate_compiled(D, sc, PlantConfig(), n=2, seed=4)
    px4 = simulate_compiled(D, sc, PlantConfig(feed="px4"), n=2, seed=4)
    assert px4.extra["feed"] == "px4" and paper.extra["feed"] == "paper"
    assert np.all(px4.acc.ise[:, 2] < paper.acc.ise[:, 2])
    assert np.all(px4.extra["c_status_samples"] == 0)
    with pytest.raises(ValueError, match="feed"):
        simulate_compiled(D, sc, PlantConfig(feed="mavlink"), n=1)


def test_simulate_feed_option(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from designer.cli import main
    assert main(["simulate", "--feed", "px4", "--plant", "euler", "--out",
                 str(tmp_path / "e"), "-q"]) == 2
    assert "compiled rigid plant only" in capsys.readouterr().err
    assert not (tmp_path / "e").exists()
    assert main(["simulate", "--feed", "px4", "--montecarlo", "2", "--out",
                 str(tmp_path / "m"), "-q"]) == 2
    assert "--montecarlo" in capsys.readouterr().err
    assert main(["simulate", "--feed", "px4", "--plant", "sih", "--scenario", "hover",
                 "--controllers", "ctsmbaadc", "--no-plots", "-q", "--out",
                 str(tmp_path / "ok")]) == 0
    assert "feed" in (tmp_path / "ok" / "table2_hover.md").read_text()
