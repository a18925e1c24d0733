"""`designer log --table2`: the paper's ISE and IADU over a designer fly experiment's window.

The flights are small ULog files written here (the fields PX4 main logs, at PX4's rates): a
stabilisation flown as ``designer fly`` flies it, with a known attitude and torque, so the
window, ISE and IADU have closed forms; the shared logs (../shared/data/ulog, skipped when
absent) are missions without an offboard experiment.
"""

from __future__ import annotations

import csv
import math
import struct
from pathlib import Path

import numpy as np
import pytest

from designer.attitude import quaternion_from_euler
from designer.cli import main
from designer.design import default_design
from designer.flightlog import read_ulog
from designer.flightlog.table2 import (
    fit_window,
    flown_rows,
    groups,
    profile_end,
    scenario_target,
    table_rows,
)
from designer.geometry import torque_authority
from designer.sim.scenarios import load_steps, tracking

ULOG = Path(__file__).resolve().parents[2] / "shared" / "data" / "ulog"
DEG = math.pi / 180.0
OFF_START, TAU, TC = 1.0, 3.3, 0.5  # offboard start, the experiment's t = 0, decay (s)
ETA0 = np.array([20.0, -20.0, 15.0]) * DEG

_TYPES = {"uint64_t": "Q", "uint8_t": "B", "float": "f", "bool": "?"}


class ULogWriter:
    """Just enough of the ULog format (PX4's dev guide, "ULog File Format") for pyulog."""

    def __init__(self) -> None:
        self.buf = bytearray(b"ULog\x01\x12\x35\x01" + struct.pack("<Q", 0))
        self._msg(b"B", bytes(16) + bytes(24))  # flag bits: no (in)compat flags, no appendix
        self.formats: dict[str, list[tuple[str, str, int]]] = {}
        self.ids: dict[str, int] = {}
        self.data: list[tuple[int, bytes, bytes]] = []  # (time us, message type, payload)

    def _msg(self, kind: bytes, payload: bytes) -> None:
        self.buf += struct.pack("<HB", len(payload), kind[0]) + payload

    def topic(self, name: str, fields: list[tuple[str, str, int]]) -> None:
        """fields: (type, name, array length or 0); timestamp first, implicitly."""
        self.formats[name] = fields
        spec = "uint64_t timestamp;" + "".join(
            f"{t}[{n}] {f};" if n else f"{t} {f};" for t, f, n in fields)
        self._msg(b"F", f"{name}:{spec}".encode())

    def param(self, name: str, value: float) -> None:
        key = f"float {name}".encode()
        self._msg(b"P", bytes([len(key)]) + key + struct.pack("<f", value))

    def samples(self, name: str, t: np.ndarray, **columns: np.ndarray) -> None:
        if name not in self.ids:
            self.ids[name] = len(self.ids)
        msg_id = self.ids[name]
        for k, tk in enumerate(t):
            body = struct.pack("<Q", int(round(tk * 1e6)))
            for typ, field, n in self.formats[name]:
                vals = np.atleast_1d(columns[field][k])
                body += struct.pack("<" + _TYPES[typ] * max(n, 1), *vals.tolist())
            self.data.append((int(round(tk * 1e6)), b"D", struct.pack("<H", msg_id) + body))

    def message(self, t: float, text: str) -> None:
        us = int(round(t * 1e6))  # level '6' (54): info
        self.data.append((us, b"L", bytes([54]) + struct.pack("<Q", us) + text.encode()))

    def write(self, path: Path) -> Path:
        for name, msg_id in self.ids.items():
            self._msg(b"A", bytes([0]) + struct.pack("<H", msg_id) + name.encode())
        for _, kind, payload in sorted(self.data, key=lambda x: x[0]):
            self._msg(kind, payload)
        path.write_bytes(bytes(self.buf))
        return path


def stabilisation_flight(path: Path, stock: bool = False, scale: float = 1.0) -> Path:
    """A stabilisation as designer fly flies it: OFFBOARD at 1 s, [20, -20, 15] deg from
    1.3 s, level from TAU = 3.3 s; the true attitude eta0 exp(-(t - TAU)/TC) (``scale`` times
    it), the estimate 0.5 deg off in roll (not measured: the ground truth is); torque x
    alternating 0 / 0.01 and y ramping 0.001 per sample at 400 Hz, z constant."""
    w = ULogWriter()
    w.topic("vehicle_status", [("uint8_t", "arming_state", 0), ("uint8_t", "nav_state", 0)])
    w.topic("vehicle_attitude_setpoint", [("float", "q_d", 4)])
    w.topic("vehicle_attitude_groundtruth", [("float", "q", 4)])
    w.topic("vehicle_attitude", [("float", "q", 4)])
    w.topic("vehicle_torque_setpoint", [("float", "xyz", 3)])
    w.topic("vehicle_imu_status", [("float", "gyro_rate_hz", 0)])
    if stock:
        w.topic("rate_ctrl_status", [("float", "rollspeed_integ", 0)])
    w.param("IMU_GYRO_RATEMAX", 400.0)
    end = 18.0
    w.samples("vehicle_status", np.array([0.0, 0.5, OFF_START, 16.0]),
              arming_state=np.array([1, 2, 2, 2]), nav_state=np.array([4, 4, 14, 4]))
    t_sp = np.round(np.arange(0.7, 16.0, 0.02), 6)
    eta_sp = np.where(((t_sp >= 1.3) & (t_sp < TAU - 1e-9))[:, None], ETA0, 0.0)
    w.samples("vehicle_attitude_setpoint", t_sp, q_d=quaternion_from_euler(eta_sp))
    t_gt = np.arange(0.0, end, 0.01)
    eta = np.where((t_gt < TAU)[:, None], ETA0,
                   ETA0 * np.exp(-np.clip(t_gt - TAU, 0, None) / TC)[:, None]) * scale
    w.samples("vehicle_attitude_groundtruth", t_gt, q=quaternion_from_euler(eta))
    t4 = np.arange(0.0, end, 0.0025)
    est = np.interp(t4, t_gt, eta[:, 0])[:, None] * [1, 0, 0] + [0.5 * DEG, 0, 0]
    w.samples("vehicle_attitude", t4, q=quaternion_from_euler(est))
    k = np.arange(t4.size)
    w.samples("vehicle_torque_setpoint", t4 + 0.00125,  # off the window's edges
              xyz=np.stack([0.01 * (k % 2), 0.001 * k, np.full(k.size, 0.2)], axis=-1))
    w.samples("vehicle_imu_status", np.array([0.0, 5.0, 10.0]), gyro_rate_hz=np.full(3, 400.0))
    if stock:
        w.samples("rate_ctrl_status", np.arange(0.0, end, 0.02),
                  rollspeed_integ=np.zeros(int(end / 0.02)))
    else:
        w.message(5.0, "[ctsm_att_control] state: active; core ctsm_f32")
    return w.write(path)


def expected_ise(scale: float = 1.0) -> np.ndarray:
    """sum_k (s eta0 exp(-k h / TC))^2 h over 10 s: (s eta0)^2 h / (1 - exp(-2 h / TC))."""
    h = 1 / 400
    return (scale * ETA0) ** 2 * h * (1 - math.exp(-2 * 10 / TC)) / (1 - math.exp(-2 * h / TC))


def test_window_ise_iadu_and_controller(tmp_path):
    log = read_ulog(stabilisation_flight(tmp_path / "f.ulg"))
    auth = torque_authority(default_design().vehicle)
    (row,) = flown_rows(log, auth)
    assert row.reason == "" and row.experiment == "stabilisation"
    assert row.controller == "ctsmbaadc" and row.attitude == "ground truth"
    # every tau in (last old set-point sample, first new] fits exactly: the latest is TAU
    assert row.window[0] == pytest.approx(TAU, abs=1e-6) and row.fit_rms < 1e-7  # float32 q
    assert row.window[1] - row.window[0] == pytest.approx(10.0) and row.speed == 1.0
    assert row.sp_gap == pytest.approx(0.02)
    # ground truth interpolated linearly from 100 Hz: exp's curvature over 10 ms gives
    # < (10 ms)^2 / (8 TC^2) = 5e-5 relative
    assert row.ise == pytest.approx(expected_ise(), rel=1e-4)
    # beside it the estimate's (roll only, 0.5 deg above the truth; pitch and yaw level)
    assert row.ise_estimate[1] == row.ise_estimate[2] == 0.0
    assert row.ise_estimate[0] > row.ise[0]
    # 4000 torque samples in the window: 3999 steps of 0.01 (x) and 0.001 (y), none in z
    assert row.iadu == pytest.approx(np.array([0.01, 0.001, 0.0]) * 3999 * auth, rel=1e-5)


def test_estimate_when_no_ground_truth(tmp_path):
    log = read_ulog(stabilisation_flight(tmp_path / "f.ulg"))
    del log.topics["vehicle_attitude_groundtruth"]
    (row,) = flown_rows(log, None, 400.0)
    assert row.attitude == "estimate" and row.unit == "normalised"
    # the estimate: roll only, 0.5 deg above the truth; pitch and yaw level
    assert row.ise[1] == row.ise[2] == 0.0
    assert row.ise[0] > expected_ise()[0]


def test_stock_is_found_from_rate_ctrl_status(tmp_path):
    (row,) = flown_rows(read_ulog(stabilisation_flight(tmp_path / "f.ulg", stock=True)))
    assert row.controller == "stock"


def test_fixed_experiment_that_does_not_match(tmp_path):
    (row,) = flown_rows(read_ulog(stabilisation_flight(tmp_path / "f.ulg")),
                        experiment="tracking")
    assert row.ise is None and "match no experiment" in row.reason


def test_repeats_grouped_mean_range_and_ranks(tmp_path):
    rows = []
    for i, (stock, scale) in enumerate([(False, 1.0), (False, 0.5), (True, 0.8)]):
        rows += flown_rows(read_ulog(stabilisation_flight(tmp_path / f"f{i}.ulg", stock,
                                                          scale)))
    (ctsm, stock) = table_rows(groups(rows))
    assert ctsm["controller"] == "ctsmbaadc" and ctsm["n"] == 2 and stock["n"] == 1
    mean = (expected_ise(1.0) + expected_ise(0.5)) / 2
    assert ctsm["ise_roll"] == pytest.approx(mean[0], rel=1e-4)
    assert ctsm["ise_roll_min"] == pytest.approx(expected_ise(0.5)[0], rel=1e-4)
    assert ctsm["ise_roll_max"] == pytest.approx(expected_ise(1.0)[0], rel=1e-4)
    # 0.625 (ctsm's mean of 1 and 0.25) < 0.64 (stock, 0.8^2): ctsm ranks first
    assert ctsm["ise_roll_rank"] == 1 and stock["ise_roll_rank"] == 2


def test_fit_finds_the_profiles_speed():
    """A tracking flown 2 % fast in simulated time (PX4 lagging the driver's wall clock)."""
    tau, speed = 12.345, 0.98
    t = np.arange(9.0, 60.0, 0.02)
    sp = scenario_target(tracking(), (t - tau) / speed)
    sp[t < tau - speed * 2.0] = 0.0  # before the lead: level
    got_tau, got_speed, rms = fit_window(t, sp, (9.5, 58.0), tracking())
    assert got_speed == pytest.approx(speed, abs=2.5e-4)  # the fine grid's half step
    assert got_tau == pytest.approx(tau, abs=2e-3) and rms < math.radians(0.02)
    # at speed 1 the best shift leaves a visible misfit
    assert fit_window(t, sp, (9.5, 58.0), tracking(), refine=False)[2] > math.radians(0.2)


def test_window_ends_at_the_drivers_level_set_point():
    """Tracking: at its end the driver sends level (yaw 15 deg -> the start heading), which
    roll and pitch (0 there) do not show; the window ends at that set-point, not after it."""
    tau, speed, yaw0 = 5.0, 0.98, 0.7
    t = np.arange(4.0, 50.0, 0.02)
    sp = scenario_target(tracking(), (t - tau) / speed)
    sp[:, 2] += yaw0
    stop = tau + speed * 40.0 - 0.05  # the level set-point 50 ms before the fitted end
    sp[t >= stop] = [0.0, 0.0, yaw0]
    assert profile_end(t, sp, tau, speed, tracking()) == pytest.approx(stop, abs=0.02)
    sp[t >= stop] = scenario_target(tracking(), (t[t >= stop] - tau) / speed) + [0, 0, yaw0]
    assert profile_end(t, sp, tau, speed, tracking()) == pytest.approx(tau + speed * 40.0)


def test_scenario_target_is_the_drivers_profile():
    t = np.array([-1.0, 0.0, 4.99, 5.0, 10.0, 15.0])
    sp = scenario_target(load_steps(), t) / DEG
    assert sp[:, 0] == pytest.approx([0, 0, 0, 10, 0, 0]) and sp[5, 1] == pytest.approx(10)
    tr = scenario_target(tracking(), np.array([-1.0, 0.0, 5.0])) / DEG
    assert tr[0] == pytest.approx([0, 0, 15]) and tr[2] == pytest.approx([-10, 10, 0], abs=1e-9)


def test_cli_table2_and_out(tmp_path, capsys):
    f1 = stabilisation_flight(tmp_path / "a.ulg")
    f2 = stabilisation_flight(tmp_path / "b.ulg", stock=True)
    design = tmp_path / "d.toml"
    assert main(["init", str(design)]) == 0
    out = tmp_path / "out"
    capsys.readouterr()
    assert main(["log", "--table2", str(f1), str(f2), "--design", str(design),
                 "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert "### stabilisation" in cap.out and "| ctsmbaadc | 1 |" in cap.out
    assert "| stock | 1 |" in cap.out and "IADU roll (N m)" in cap.out
    assert "Traceback" not in cap.err
    with (out / "table2.csv").open() as fh:
        got = list(csv.DictReader(fh))
    assert [r["controller"] for r in got] == ["ctsmbaadc", "stock"]
    assert float(got[0]["ise_pitch"]) == pytest.approx(expected_ise()[1], rel=1e-4)
    assert "# Table II, flown" in (out / "table2.md").read_text()


def test_cli_without_design_says_normalised(tmp_path, capsys):
    assert main(["log", "--table2", str(stabilisation_flight(tmp_path / "a.ulg"))]) == 0
    cap = capsys.readouterr()
    assert "IADU roll (normalised)" in cap.out and "normalised torque units" in cap.err


@pytest.mark.skipif(not ULOG.is_dir(), reason=f"shared flight logs absent: {ULOG}")
def test_mission_log_has_no_experiment(capsys):
    """sih_ctsm_px4match: a mission (takeoff, hover, reposition, land), no offboard."""
    assert main(["log", "--table2", str(ULOG / "sih_ctsm_px4match.ulg.xz")]) == 0
    cap = capsys.readouterr()
    assert "no OFFBOARD interval" in cap.err and "no OFFBOARD interval" in cap.out
