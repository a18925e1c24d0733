"""`designer log`: reading PX4 ULogs, flight phases, metrics, spectral peaks, the CLI."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from designer.attitude import attitude_error, quaternion_from_euler
from designer.cli import main
from designer.flightlog import compute_metrics, read_ulog
from designer.flightlog.metrics import (
    AttitudeSeries,
    detect_phases,
    intersect,
    state_intervals,
)
from designer.flightlog.reading import FlightLog
from designer.signals import Spectrum, dominant_peak, in_intervals, spectrum, welch

ULOG = Path(__file__).resolve().parents[2] / "shared" / "data" / "ulog"
STOCK, CTSM = ULOG / "sih_stock.ulg.xz", ULOG / "sih_ctsm_sihdesign.ulg.xz"
SMALL, EVENTS = ULOG / "sample_log_small.ulg", ULOG / "sample_px4_events.ulg"
shared = pytest.mark.skipif(not ULOG.is_dir(), reason=f"shared flight logs absent: {ULOG}")


@pytest.fixture(scope="module")
def metrics():
    """Metrics of every shared log, computed once."""
    if not ULOG.is_dir():
        pytest.skip(f"shared flight logs absent: {ULOG}")
    return {p.name: compute_metrics(read_ulog(p)) for p in sorted(ULOG.glob("*.ulg*"))}


def osc_row(out: str, label: str) -> list[str]:
    line = next(x for x in out.splitlines() if x.startswith(label))
    return re.split(r"\s{2,}", line[len(label):].strip())


# ---------------------------------------------------------------- shared logs

@shared
def test_sih_yaw_limit_cycle_found_and_stock_clean(metrics):
    ctsm, stock = metrics[CTSM.name], metrics[STOCK.name]
    yaw = ctsm.spectra["torque"].peaks[2]
    assert yaw is not None and 4.0 <= yaw.freq <= 5.0, yaw
    err_yaw = ctsm.spectra["error"].peaks[2]
    assert err_yaw is not None and 4.0 <= err_yaw.freq <= 5.0
    assert stock.spectra["torque"].peaks[2] is None
    assert stock.spectra["error"].peaks[2] is None


@shared
def test_sih_figures_of_the_flights(metrics):
    """The figures quoted for these flights (issue 9), with this module's definitions."""
    ctsm, stock = metrics[CTSM.name], metrics[STOCK.name]
    assert ctsm.torque_tv[2] == pytest.approx(7.5, abs=0.5)
    assert stock.torque_tv[2] < 0.1
    assert ctsm.motor_tv == pytest.approx(8.2, abs=0.3)
    assert stock.motor_tv == pytest.approx(3.6, abs=0.2)
    assert np.degrees(ctsm.err_rms).mean() < np.degrees(stock.err_rms).mean()
    assert 0.85 < np.degrees(ctsm.err_rms).mean() < 1.0
    assert 1.0 < np.degrees(stock.err_rms).mean() < 1.15
    for m in (ctsm, stock):
        assert m.failsafe == [] and m.failure_flags == []
        assert m.motors.shape[1] == 4


@shared
def test_sih_phases(metrics):
    for name in (STOCK.name, CTSM.name):
        ph = metrics[name].phases
        assert ph.modes == ["takeoff", "hold", "land"]
        (a, b), = ph.airborne
        (t0, t1), = ph.takeoff
        (l0, l1), = ph.landing
        assert t0 == a and l1 == b and t1 <= ph.hover[0][0] and ph.hover[-1][1] <= l0
        assert max(hi - lo for lo, hi in ph.hover) > 8.0
        # the 5 m / 90 deg reposition (about 36-40 s) is not hover
        assert not in_intervals(np.array([37.5]), ph.hover)[0]


@shared
def test_every_shared_log_gives_finite_numbers(metrics):
    assert len(metrics) >= 4
    for name, m in metrics.items():
        for key in ("err_rms", "err_max", "err_angle_rms", "ise", "iadu", "torque_tv",
                    "motor_tv", "motor_sat"):
            v = getattr(m, key)
            assert isinstance(v, str) or np.all(np.isfinite(v)), (name, key, v)
        assert not isinstance(m.err_rms, str), name  # every shared log has attitude + setpoint


@shared
def test_cli_table_two_sih_logs(capsys):
    assert main(["log", str(STOCK), str(CTSM), "--design", str(ULOG / "sih_design.toml")]) == 0
    cap = capsys.readouterr()
    assert cap.err == ""
    assert all(len(line) <= 100 for line in cap.out.splitlines())
    stock_yaw, ctsm_yaw = osc_row(cap.out, "osc torque yaw")
    assert stock_yaw == "none"
    assert 4.0 <= float(ctsm_yaw.split(" Hz")[0]) <= 5.0 and "N m" in ctsm_yaw
    assert "torque TV [N m/s]" in cap.out and "sih_ctsm_sihdesign" in cap.out


@shared
def test_missing_topics_named(capsys):
    assert main(["log", str(SMALL)]) == 0
    out = capsys.readouterr().out
    assert "n/a (no topic vehicle_torque_setpoint)" in out
    assert "n/a (no topic actuator_motors)" in out
    assert "CUBEPILOT_CUBEORANGE" in out


@shared
def test_log_without_torque_topic(metrics):
    log = read_ulog(EVENTS)
    topics = {k: v for k, v in log.topics.items() if k != "vehicle_torque_setpoint"}
    m = compute_metrics(dataclasses.replace(log, topics=topics))
    assert m.iadu == m.torque_tv == "no topic vehicle_torque_setpoint"
    assert m.spectra["torque"] == "no topic vehicle_torque_setpoint"
    assert not isinstance(m.err_rms, str) and not isinstance(m.motor_tv, str)


@shared
@pytest.mark.parametrize("n", [0, 10, 100, 2000])
def test_truncated_log_exit_2(tmp_path, capsys, n):
    bad = tmp_path / "cut.ulg"
    bad.write_bytes(EVENTS.read_bytes()[:n])
    out = tmp_path / "out"
    assert main(["log", str(bad), "--out", str(out)]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and str(bad) in cap.err and "Traceback" not in cap.err
    assert not out.exists()


@shared
def test_log_cut_in_its_data_is_read_up_to_the_cut(tmp_path, capsys):
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(EVENTS.read_bytes()[:400_000])
    assert main(["log", str(cut)]) == 0
    assert "cut" in capsys.readouterr().out


@pytest.mark.parametrize("name, blob", [("notulog.ulg", b"hello, not a flight log\n" * 40),
                                        ("notxz.ulg.xz", b"ULog not compressed"),
                                        ("empty.ulg", b"")])
def test_not_a_ulog_exit_2(tmp_path, capsys, name, blob):
    bad = tmp_path / name
    bad.write_bytes(blob)
    assert main(["log", str(bad)]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and str(bad) in cap.err and "Traceback" not in cap.err


def test_missing_file_exit_2(tmp_path, capsys):
    assert main(["log", str(tmp_path / "nope.ulg")]) == 2
    assert "no such file" in capsys.readouterr().err


@shared
def test_one_bad_log_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(b"nonsense")
    out = tmp_path / "out"
    assert main(["log", str(EVENTS), str(bad), "--out", str(out)]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and str(bad) in cap.err and not out.exists()


@shared
def test_out_dir(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("kept")
    for _ in range(2):  # a second run replaces its own files
        assert main(["log", str(EVENTS), str(SMALL), "--out", str(out)]) == 0
    assert (out / "mine.txt").read_text() == "kept"
    summary = (out / "summary.md").read_text()
    assert "| osc torque yaw |" in summary and "## Definitions" in summary
    for f in ("attitude.csv", "torque.csv", "motors.csv", "phases.csv", "attitude.png",
              "torque.png", "spectrum.png"):
        assert (out / "sample_px4_events" / f).stat().st_size > 0, f
    assert not (out / "sample_log_small" / "torque.csv").exists()
    head = (out / "sample_px4_events" / "attitude.csv").read_text().splitlines()[0]
    assert head.startswith("t_s,phase,roll_deg") and "err_yaw_deg" in head
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt", "sample_log_small",
                                                     "sample_px4_events", "summary.md"]
    assert not list(tmp_path.glob(".out.tmp-*"))


def test_out_is_a_file_exit_2(tmp_path, capsys):
    f = tmp_path / "f"
    f.write_text("x")
    assert main(["log", "whatever.ulg", "--out", str(f)]) == 2
    assert "not a directory" in capsys.readouterr().err


# ---------------------------------------------------------------- synthetic: spectrum

T = np.arange(0.0, 20.0, 0.004)  # 250 Hz, 20 s


@pytest.mark.parametrize("f0", [1.7, 4.37, 12.9, 47.2])
def test_sinusoid_found_within_0_2_hz(f0):
    rng = np.random.default_rng(1)
    x = 0.1 * np.sin(2 * np.pi * f0 * T + 0.3) + 0.05 * rng.standard_normal(T.size)
    s = spectrum(T, x[:, None], [(0.0, 20.0)])
    peak = s.peaks[0]
    assert peak is not None and abs(peak.freq - f0) < 0.2
    assert peak.amp == pytest.approx(0.1, rel=0.1)


def test_white_and_red_noise_give_none():
    for seed in range(20):
        rng = np.random.default_rng(seed)
        white = rng.standard_normal(T.size)
        red = np.cumsum(rng.standard_normal(T.size)) * 0.01
        s = spectrum(T, np.stack([white, red], axis=1), [(0.0, 20.0)])
        assert s.peaks == [None, None], seed


def test_peak_below_1_hz_ignored_and_short_hover_refused():
    x = np.sin(2 * np.pi * 0.6 * T)
    assert spectrum(T, x[:, None], [(0.0, 20.0)]).peaks == [None]
    assert welch(T, x[:, None], [(0.0, 3.9)]) is None  # fewer than 3 windows of 2 s


def test_dominant_peak_prominence_rule():
    f = np.arange(0.0, 50.0, 0.5)
    p = np.ones_like(f)
    p[20] = 9.0  # 10 Hz, 9x the broadband: not significant
    assert dominant_peak(f, p) is None
    p[20] = 11.0
    assert dominant_peak(f, p).freq == pytest.approx(10.0, abs=0.25)
    p[60] = 40.0  # the larger peak is the dominant one
    assert dominant_peak(f, p).freq == pytest.approx(30.0, abs=0.25)


# ---------------------------------------------------------------- synthetic: phases

def _profile():
    """10 Hz: 1 s ground, climb 1 m/s for 3 s, hover 8 s, 5 m at 2 m/s, hover 6 s, sink 0.7
    m/s for ~4.3 s, 1 s on the ground (still airborne for the land detector)."""
    parts = [(1.0, 0, 0), (3.0, -1.0, 0), (8.0, 0, 0), (2.5, 0, 2.0), (6.0, 0, 0),
             (3.0 / 0.7, 0.7, 0), (1.0, 0, 0)]
    vz = np.concatenate([np.full(int(round(d * 10)), v) for d, v, _ in parts])
    vxy = np.concatenate([np.full(int(round(d * 10)), h) for d, _, h in parts])
    g = np.arange(vz.size) / 10.0
    z = np.cumsum(vz) / 10.0
    return g, z, vz, vxy


def test_detect_phases_synthetic():
    g, z, vz, vxy = _profile()
    takeoff, hover, landing = detect_phases(g, z, vz, vxy, np.zeros_like(g))
    assert takeoff[0] == 0.0 and takeoff[1] == pytest.approx(4.0, abs=0.15)
    assert len(hover) == 2
    assert hover[0] == pytest.approx((4.0, 12.0), abs=0.15)
    assert hover[1] == pytest.approx((14.5, 20.5), abs=0.15)
    assert landing[0] == pytest.approx(20.5, abs=0.15) and landing[1] == pytest.approx(g[-1] + 0.1)


def test_detect_phases_yaw_and_ground_contact_not_hover():
    g, z, vz, vxy = _profile()
    yaw_rate = np.where((g > 6) & (g < 8), np.radians(30.0), 0.0)
    ground = g > 17.0
    _, hover, _ = detect_phases(g, z, vz, vxy, yaw_rate, ground)
    assert [round(lo, 1) for lo, _ in hover] == [4.0, 8.0, 14.5]
    assert hover[-1][1] == pytest.approx(17.1, abs=0.15)


def test_detect_phases_hop_without_takeoff():
    g = np.arange(60) / 10.0
    vz = np.where(g < 1, -0.3, np.where(g > 5, 0.3, 0.0))
    z = np.cumsum(vz) / 10
    takeoff, hover, landing = detect_phases(g, z, vz, np.zeros_like(g), np.zeros_like(g))
    assert takeoff is None and landing is None and hover == [(1.0, 5.1)]


def test_intervals():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    assert state_intervals(t, [0, 1, 1, 0, 1], 6.0) == [(1.0, 3.0), (4.0, 6.0)]
    assert intersect([(0, 5), (6, 9)], [(1, 7)]) == [(1, 5), (6, 7)]
    assert in_intervals(np.array([0.5, 1.0, 5.0]), [(1.0, 5.0)]).tolist() == [False, True, False]


# ---------------------------------------------------------------- synthetic: metrics

def test_attitude_error_body_frame_and_wrap():
    d = np.radians
    e = attitude_error(quaternion_from_euler(d([2.0, 0, 0])), quaternion_from_euler([0, 0, 0]))
    assert np.degrees(e) == pytest.approx([2.0, 0, 0], abs=1e-9)
    e = attitude_error(quaternion_from_euler(d([0, 0, 179.0])),
                       quaternion_from_euler(d([0, 0, -179.0])))
    assert np.degrees(e) == pytest.approx([0, 0, -2.0], abs=1e-9)


def _synthetic_log() -> FlightLog:
    """Armed 1-9 s, airborne 2-8 s; constant 1 deg roll error; torque ramps; 3 rotors
    switching 0.4 <-> 0.6 every 0.5 s, rotor 0 held at full command over 3-4 s."""
    t = np.arange(0.0, 10.0, 0.01)
    q = quaternion_from_euler(np.tile(np.radians([1.0, 0, 0]), (t.size, 1)))
    q_d = quaternion_from_euler(np.zeros((t.size, 3)))
    motors = {f"control[{i}]": np.full(t.size, np.nan) for i in range(8)}
    for i in range(3):
        motors[f"control[{i}]"] = np.where(np.floor(2 * t + 1e-9) % 2 == 0, 0.6, 0.4)
    motors["control[0]"] = np.where((t >= 3) & (t < 4), 1.0, motors["control[0]"])
    topics = {
        "vehicle_status": {"t": np.array([0.0, 1.0, 9.0]), "arming_state": np.array([1, 2, 1]),
                           "nav_state": np.array([4, 2, 2]), "failsafe": np.array([0, 0, 0]),
                           "failure_detector_status": np.array([0, 0, 0])},
        "vehicle_land_detected": {"t": np.array([0.0, 2.0, 8.0]),
                                  "landed": np.array([1, 0, 1])},
        "vehicle_attitude": {"t": t, **{f"q[{i}]": q[:, i] for i in range(4)}},
        "vehicle_attitude_setpoint": {"t": t, **{f"q_d[{i}]": q_d[:, i] for i in range(4)}},
        "vehicle_torque_setpoint": {"t": t, "xyz[0]": t * 0.1, "xyz[1]": np.zeros_like(t),
                                    "xyz[2]": -t},
        "actuator_motors": {"t": t, **motors},
    }
    return FlightLog(Path("synthetic.ulg"), "synthetic", topics, [], 10.0)


def test_metric_definitions_on_a_synthetic_log():
    m = compute_metrics(_synthetic_log())
    assert m.phases.armed == [(1.0, 9.0)] and m.phases.airborne == [(2.0, 8.0)]
    assert m.phases.modes == ["position"] and m.phases.missing["phases"].startswith("no topic")
    assert m.airborne_s == pytest.approx(6.0)
    assert np.degrees(m.err_rms) == pytest.approx([1.0, 0, 0], abs=1e-9)
    assert m.ise[0] == pytest.approx(np.radians(1.0) ** 2 * 6.0, rel=0.01)
    # torque: slopes 0.1 and -1 per s, 599 steps of 0.01 s inside the 6 s airborne
    assert m.torque_tv == pytest.approx(np.array([0.1, 0, 1.0]) * 5.99 / 6.0, rel=0.01)
    # motors: 11 switches of 0.2 in 2-8 s; rotor 0 trades 3 of them (3.0, 3.5, 4.0) for
    # 0.4 -> 1.0 -> 0.6: (2 * 2.2 + 2.6) / (3 rotors * 6 s)
    assert m.motors.shape[1] == 3
    assert m.motor_tv == pytest.approx(7.0 / 18.0, rel=1e-6)
    assert m.motor_sat == pytest.approx(1.0 / 6.0, abs=0.01)
    assert m.failsafe == [] and m.failure_flags == []
    assert m.spectra["torque"] == "no topic vehicle_local_position"
    assert isinstance(m.att, AttitudeSeries)
    assert not isinstance(m.spectra["torque"], Spectrum)
