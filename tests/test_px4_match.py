"""``designer log --px4-match``: a stock PX4 log's inputs through the generated px4_cascade core,
open loop, against what PX4's mc_att_control and mc_rate_control logged.

The flight logs are ../shared/data/ulog's (skipped, with the reason, when absent).  Measured
on sih_stock.ulg.xz (PX4's SIH quad, 250 Hz, PX4's default gains) with the law of 47cc798,
over 11 022 ticks (44 s; stretches end at the 21 ticks after a sample the logger dropped, 50
ticks where PX4 ran the attitude loop first): rate set-point error RMS 9e-7 / 1.5e-6 / 2.4e-5
deg/s (float rounding), torque 0.0061 / 0.0074 / 0.0012 % of PX4's torque RMS (largest 3.4e-5
normalised), integrator 0.077 / 0.024 / 0.0004 %.  With the law before it (the yaw rate fed
forward at the set-point's angles), the same tool: rate set-point 0.53 / 0.32 / 0.068 deg/s,
torque 5.7 / 8.7 / 1.9 %, integrator 72 / 68 / 0.7 %, 452 ticks taken in the other order:
every bound below fails."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from designer.cli import main
from designer.flightlog.px4_match import match
from designer.flightlog.reading import read_ulog
from designer.laws import get
from designer.laws.px4_cascade import DEFAULTS, STOCK, STOCK_ZERO, stock_values

ULOG = Path(__file__).resolve().parents[2] / "shared" / "data" / "ulog"
STOCK_LOG, MODULE_LOG = ULOG / "sih_stock.ulg.xz", ULOG / "sih_ctsm_sihdesign.ulg.xz"
needs_logs = pytest.mark.skipif(not STOCK_LOG.exists(),
                                reason=f"{STOCK_LOG} absent (../shared not here)")
DEG = 180.0 / math.pi


@needs_logs
def test_the_core_computes_what_px4_logged(tmp_path: Path, capsys) -> None:
    """Rate set-point to float rounding (PX4's is 3.7-8.7 deg/s RMS); torque within 0.1 % of
    PX4's RMS per axis, integrator within 1 %, the other order of the loops on under 1 % of the
    ticks; the CLI prints and writes the same table."""
    m = match(read_ulog(STOCK_LOG))
    assert not isinstance(m, str), m
    assert m.seconds > 40 and m.samples > 10_000
    assert all(np.allclose(m.gains[row], DEFAULTS[row], rtol=1e-6) for row in STOCK)
    assert np.all(m.rate_sp_scale * DEG > 3.0)
    assert np.all(m.rate_sp_rms * DEG < 1e-3), m.rate_sp_rms * DEG
    assert np.all(m.torque_rms < 1e-3 * m.torque_scale), m.torque_rms / m.torque_scale
    assert np.all(m.integ_rms < 0.01 * m.integ_scale), m.integ_rms / m.integ_scale
    assert m.other_order < 0.01 * m.samples and m.gaps < 0.01 * m.samples
    assert main(["log", str(STOCK_LOG), "--px4-match", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr()
    assert "## sih_stock:" in out.out and "torque error RMS (normalised)" in out.out
    assert (tmp_path / "px4_match.md").read_text(encoding="utf-8") == out.out
    png = tmp_path / "px4_match_sih_stock.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    assert m.t.size == m.samples and m.torque_core.shape == m.torque_px4.shape == (m.samples, 3)


@needs_logs
def test_a_log_the_stock_controllers_did_not_fly_is_refused(tmp_path: Path, capsys) -> None:
    """The generated module's log: exit 2, the reason on stderr, nothing written."""
    assert main(["log", str(MODULE_LOG), "--px4-match", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "cannot --px4-match" in err and "rate_ctrl_status" in err
    assert not (tmp_path / "o").exists()


@needs_logs
def test_logs_without_the_topics_or_the_gains_are_refused(capsys) -> None:
    """A log with no torque set-point, and one whose PX4 has no MC_YAW_TQ_CUTOFF: exit 2,
    each named with what it lacks."""
    assert main(["log", str(ULOG / "sample_log_small.ulg"), "--px4-match"]) == 2
    assert "vehicle_torque_setpoint: not logged" in capsys.readouterr().err
    assert main(["log", str(ULOG / "sample_px4_events.ulg"), "--px4-match"]) == 2
    assert "the log's parameters have no value of MC_YAW_TQ_CUTOFF" in capsys.readouterr().err


@needs_logs
def test_px4_match_is_one_mode_of_log(capsys) -> None:
    assert main(["log", str(STOCK_LOG), "--px4-match", "--replay"]) == 2
    assert "--replay and --px4-match: choose one" in capsys.readouterr().err


def test_gains_come_from_the_stock_parameters() -> None:
    """Each row of the law that names PX4's own parameters takes their values; a missing one
    or a stock term the law has not (MC_YAWRATE_D, the rate feed-forwards) refuses, naming
    it."""
    law = get("px4_cascade")
    assert {p.name for p in law.params if p.stock} == set(STOCK)
    values = {n: 0.5 + i for i, n in enumerate(n for names in STOCK.values() for n in names)}
    gains = stock_values(values)
    assert not isinstance(gains, str)
    assert gains["att_p"] == (values["MC_ROLL_P"], values["MC_PITCH_P"], values["MC_YAW_P"])
    assert gains["rate_d"] == (values["MC_ROLLRATE_D"], values["MC_PITCHRATE_D"])
    missing = stock_values({k: v for k, v in values.items() if k != "MC_YAW_WEIGHT"})
    assert isinstance(missing, str) and "MC_YAW_WEIGHT" in missing
    for name in STOCK_ZERO:
        why = stock_values({**values, name: 0.01})
        assert isinstance(why, str) and f"{name} = 0.01" in why


def test_stock_names_are_px4s() -> None:
    """Every stock name of the law is a parameter of PX4's tree (the PX4 names snapshot)."""
    from designer.analysis.px4_names_data import PARAMS

    for name in (*[n for names in STOCK.values() for n in names], *STOCK_ZERO):
        assert name in PARAMS, name


def _stock_defaults() -> dict[str, float]:
    """PX4's default of every stock parameter the law reads, by PX4's name."""
    return {n: v for row in STOCK for n, v in zip(STOCK[row], DEFAULTS[row], strict=True)}


def test_replay_flies_the_logs_own_stock_gains() -> None:
    """``log --replay/--mission --controller px4``: the simulated cascade takes the gains the
    log's stock controllers flew, on every row the design's [px4_cascade] does not set, and
    says which differ; PX4's defaults (every shared log) change nothing."""
    from dataclasses import replace

    from designer.design import default_design
    from designer.flightlog.reading import FlightLog
    from designer.flightlog.replay import with_stock_gains

    design = default_design()
    defaults = _stock_defaults()

    def log(**params: float) -> FlightLog:
        return FlightLog(path=Path("x.ulg"), name="x", topics={}, messages=[], duration=1.0,
                         params={**defaults, **params})

    assert with_stock_gains(design, log()) == (design, "")
    assert with_stock_gains(design, FlightLog(Path("y.ulg"), "y", {}, [], 1.0)) == (design, "")
    flown, note = with_stock_gains(design, log(MC_ROLLRATE_P=0.21, MC_YAW_P=3.5))
    assert flown.law_value("px4_cascade.rate_p") == (0.21, 0.15, 0.2)
    assert flown.law_value("px4_cascade.att_p") == (4.0, 4.0, 3.5)
    assert "rate_p 0.21 / 0.15 / 0.2" in note and "att_p 4 / 4 / 3.5" in note
    assert "int_lim" not in note
    own = replace(design, law_values=(("px4_cascade.rate_p", (0.3, 0.3, 0.3)),))
    flown, note = with_stock_gains(own, log(MC_ROLLRATE_P=0.21))
    assert flown == own and note == ""  # the design's own row wins


def test_a_cascade_with_its_d_term_off_is_accepted() -> None:
    """PX4 lets MC_*RATE_D, MC_*RATE_I and the integrator limits be 0 (the term off): the
    law's rows accept 0, the generated core initialises with them, and the step is then
    P only."""
    from designer.design import default_design
    from designer.laws.frontend import core_param_vector
    from designer.sim.cstep import core

    law, design = get("px4_cascade"), default_design()
    zero = {"rate_d": (0.0, 0.0), "rate_i": (0.0, 0.0, 0.0), "int_lim": (0.0, 0.0, 0.0)}
    assert all(p.lo == 0.0 for p in law.params if p.name in zero)
    params = {**_stock_defaults(), "MC_ROLLRATE_D": 0.0, "MC_PITCHRATE_D": 0.0}
    gains = stock_values(params)
    assert not isinstance(gains, str) and gains["rate_d"] == (0.0, 0.0)
    compiled = core("px4", design, "f32")
    ctl = compiled.controller_context()
    vector = core_param_vector(law, design, {**gains, **zero})
    assert ctl.init(vector) == 0
    q = (1.0, 0.0, 0.0, 0.0)
    first = ctl.step(q, (0.0, 0.0, 0.0), q, 0.004)
    moved = ctl.step(q, (0.5, 0.0, 0.0), q, 0.004)  # a rate step: no D kick, no integral
    p_roll = DEFAULTS["rate_p"][0] * DEFAULTS["rate_k"][0]
    assert first["torque_cmd"][0] == 0.0
    scale = law.param_layout.split(law.param_vector(design))["torque_scale"][0]
    assert moved["torque_cmd"][0] == pytest.approx(-0.5 * p_roll * scale, rel=1e-6)
