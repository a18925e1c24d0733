"""The ``mission`` scenario (designer/sim/mission.py): its profile, its landed phases through
the PX4 feed, ``designer simulate --scenario mission`` and ``designer log --mission`` against
the SIH logs of ../shared/data/ulog."""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from designer.attitude import euler_from_quaternion
from designer.cli import main
from designer.design import default_design, load_design
from designer.flightlog import read_ulog
from designer.flightlog.metrics import flight_phases
from designer.flightlog.replay import compare_mission, mission_phases
from designer.sim.kernel import simulate_compiled
from designer.sim.mission import (
    ACC_HOR,
    JERK_AUTO,
    MOVE,
    PHASES,
    WANDER_EDGES,
    WANDER_RMS,
    XY_CRUISE,
    YAW_ACC,
    YAW_MAX,
    band_rms,
    mission,
    s_curve,
    wander,
    wander_spectrum,
)
from designer.sim.run import SIH_PLANT, resolve_arguments

ULOG = Path(__file__).resolve().parents[2] / "shared" / "data" / "ulog"
needs_logs = pytest.mark.skipif(not (ULOG / "sih_stock.ulg.xz").exists(),
                                reason=f"{ULOG} absent (../shared not here)")


@cache
def _log(name: str):
    return read_ulog(ULOG / f"{name}.ulg.xz")


def test_the_profile_is_the_sih_flights_mission() -> None:
    d = default_design()
    sc = mission(0)
    names = [n for n, _, _ in sc.phases]
    assert names == ["landed", "takeoff", "hover", "move", "hover", "landing", "landed"]
    for (_, _, b), (_, a, _) in zip(sc.phases[:-1], sc.phases[1:], strict=True):
        assert a == b  # contiguous
    assert sc.phases[-1][2] == sc.duration
    eta, rate, acc = sc.reference(d)
    landed = sc.landed(d)
    assert landed[:10].all() and landed[-10:].all() and not landed[landed.size // 2]
    # on the ground: level and no wander; the yaw turns by +90 deg at PX4's limits
    assert np.all(eta[landed, :2] == 0.0)
    assert eta[-1, 2] == pytest.approx(math.pi / 2, abs=1e-6)
    assert rate[:, 2].max() <= YAW_MAX + 1e-12 and np.abs(acc[:, 2]).max() <= YAW_ACC + 1e-12
    assert np.cumsum(rate[:, 2])[-1] * d.dt == pytest.approx(math.pi / 2, rel=1e-3)
    # the move's tilt is the jerk-limited 5 m move: rest to rest, its limits, its distance
    h = 1e-3
    a = s_curve(MOVE, ACC_HOR, JERK_AUTO, XY_CRUISE, h)
    v = np.cumsum(a) * h
    assert abs(a).max() <= ACC_HOR + 1e-9 and np.abs(np.diff(a)).max() <= JERK_AUTO * h + 1e-9
    assert abs(v[-1]) < 1e-6 and np.sum(v) * h == pytest.approx(MOVE, rel=1e-3)
    tilt = np.hypot(eta[~landed, 0], eta[~landed, 1])
    assert math.radians(15.0) < tilt.max() < math.atan(ACC_HOR / 9.80665) + math.radians(4.0)


def test_the_wander_has_its_spectrum() -> None:
    fs = 250.0
    x = wander(int(120 * fs), fs, seed=3)
    got = band_rms(np.degrees(x), fs)
    # each band's power is exact over the whole draw (a Hann-windowed estimate of it)
    assert got[2:, :] == pytest.approx(np.array(WANDER_RMS).T[2:], rel=0.15)
    assert not np.allclose(wander(1000, fs, 1), wander(1000, fs, 2))


@needs_logs
def test_the_wander_constants_are_the_logs_hovers() -> None:
    """WANDER_RMS is the median over the three SIH logs' hovers of wander_spectrum."""
    spectra = []
    for name in ("sih_ctsm_sihdesign", "sih_ctsm_px4match", "sih_stock"):
        log = _log(name)
        sp = log.topic("vehicle_attitude_setpoint")
        q = np.stack([sp[f"q_d[{i}]"] for i in range(4)], axis=1)
        spectra.append(wander_spectrum(sp["t"], euler_from_quaternion(q),
                                       flight_phases(log).hover))
    med = np.median(np.concatenate(spectra), axis=0)
    assert med.shape == (len(WANDER_EDGES) - 1, 2)
    assert med.T == pytest.approx(np.array(WANDER_RMS), abs=0.006)


def test_landed_phases_go_through_the_module_layer() -> None:
    """On the ground the core is given landed (zero torque) and the vehicle rests level;
    airborne it flies the mission through the PX4 feed."""
    d = default_design()
    sc = mission(1)
    res = simulate_compiled(d, sc, SIH_PLANT, n=1, seed=1, record=True)
    assert res.extra["feed"] == "px4" and res.extra["c_status_samples"][0] == 0
    rec = res.extra["record"]
    landed = sc.landed(d)
    first = np.flatnonzero(landed & ~np.roll(landed, 1))  # touch-down samples
    on = landed.copy()
    on[first] = False
    assert np.all(rec["torque_cmd"][on, 0] == 0.0)
    assert np.abs(rec["torque_cmd"][~landed, 0]).max(axis=0).min() > 0.0
    assert np.abs(rec["eta"][on, 0, :2]).max() < 1e-12
    # the mission's phases by the flights' rule: each of the four, in order
    ph = mission_phases(sc)
    assert all(ph[n] for n in PHASES)
    assert ph["takeoff"][0][1] <= ph["hover"][0][0] < ph["move"][0][0] < ph["landing"][0][0]


def test_the_mission_needs_the_compiled_rigid_plant() -> None:
    with pytest.raises(ValueError, match="PX4 feed"):
        resolve_arguments(default_design(), ["mission"], ["ctsmbaadc"], "rigid", "numpy")


def test_simulate_scenario_mission_writes_its_phases(tmp_path: Path, capsys) -> None:
    out = tmp_path / "sim"
    assert main(["simulate", "--plant", "sih", "--scenario", "mission", "--controllers",
                 "ctsmbaadc", "--no-plots", "--out", str(out)]) == 0
    text = (out / "phases_mission.md").read_text()
    for name in PHASES:
        assert f"| ctsmbaadc | {name} |" in text
    assert (out / "table2_mission.md").exists()


# what docs/simulation.md claims of the mission against each SIH log (its design, the
# controller it flew): the torque variation within 1.5x of the flight's in every phase on the
# first `tv` axes (roll, pitch, yaw), the error RMS on the phases and first axes named (the
# rest: stated there, with why)
CLAIMS = {
    "sih_ctsm_sihdesign": ("sih_design.toml", "ctsmbaadc", 2,
                           {"takeoff": 2, "hover": 2, "landing": 1}),
    "sih_ctsm_px4match": ("sih_px4match_design.toml", "ctsmbaadc", 3,
                          {"takeoff": 1, "hover": 2}),
    "sih_stock": ("sih_design.toml", "px4", 3,
                  {"takeoff": 2, "hover": 3, "move": 3, "landing": 2}),
}


@needs_logs
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_mission_against_the_sih_logs(seed: int) -> None:
    for name, (design, controller, tv, err_axes) in CLAIMS.items():
        rows = compare_mission(_log(name), load_design(ULOG / design), SIH_PLANT,
                               controller=controller, seed=seed)
        assert [r["phase"] for r in rows] == list(PHASES)
        ratio = {r["phase"]: {k: r["simulated"][k] / r["flown"][k]
                              for k in ("err_rms", "torque_tv")} for r in rows}
        for phase, r in ratio.items():
            assert np.all(np.abs(np.log(r["torque_tv"][:tv])) <= math.log(1.5)), (name, phase, r)
        for phase, axes in err_axes.items():
            r = ratio[phase]["err_rms"][:axes]
            assert np.all(np.abs(np.log(r)) <= math.log(1.5)), (name, phase, r)


@needs_logs
def test_log_mission_command(tmp_path: Path, capsys) -> None:
    log, design = ULOG / "sih_ctsm_sihdesign.ulg.xz", ULOG / "sih_design.toml"
    assert main(["log", str(log), "--mission", "--design", str(design), "--out",
                 str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "flown and the mission scenario flown" in text and "| move |" in text
    assert (tmp_path / "mission.md").read_text() == text
    assert main(["log", str(log), "--mission"]) == 2
    assert "--mission needs --design" in capsys.readouterr().err
    assert main(["log", str(log), "--mission", "--replay", "--design", str(design)]) == 2
