"""designer fly against a fake PX4 on 127.0.0.1 (a small pymavlink autopilot in a thread:
heartbeats, COMMAND_ACK, PARAM_VALUE, attitude and position streams, the MAVLink shell, the log
list): the checks before arming, the set-points at the stated rate, the modes requested, the
experiments equal to the simulator's scenarios, timeouts, a silent peer and a closed port."""

from __future__ import annotations

import argparse
import math
import os
import socket
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from designer import fly, fly_link  # noqa: E402
from designer.attitude import quaternion_from_euler  # noqa: E402
from designer.codegen.px4 import builtin_module_names  # noqa: E402
from designer.codegen.sih import render_sih  # noqa: E402
from designer.design import default_design  # noqa: E402
from designer.sim.scenarios import BUILTIN  # noqa: E402

mavutil.set_dialect("common")
M = mavutil.mavlink
SCALE = "0.05"  # --time-scale of the flights: every hold and experiment 20x shorter
# as PX4 main's shell prints a generated module's status: every line through PX4_INFO
STATUS = ("INFO  [ctsm_att_control] state: inactive; core ctsm_f32, design hash "
          "f7dfca8e045c75b5, api main\n"
          "INFO  [ctsm_att_control] armed: 0, attitude control: 1, rate control: 1, landed: 1\n"
          "INFO  [ctsm_att_control] allocator geometry: CA_ROTOR* match the design's X quad\n"
          "ctsm_att_control: cycle: 3814 events, 0us elapsed, 0.00us avg, min 0us max 0us "
          "0.000us rms\npxh> ")
LOGGER_ON = ("INFO  [logger] Running in mode: all\nINFO  [logger] Full File Logging Running:\n"
             "INFO  [logger] Log file: ./log/2026-01-01/00_00_00.ulg\n"
             "INFO  [logger] Wrote 5.68 MiB (avg 265.00 KiB/s)\npxh> ")
LOGGER_OFF = "INFO  [logger] Running in mode: all\nINFO  [logger] Not logging\npxh> "
ACTIVE = STATUS.replace("state: inactive", "state: active")


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FakePX4(threading.Thread):
    """A PX4 SITL as the driver sees it over MAVLink (system 1, component 1)."""

    def __init__(self, port: int, *, answer: bool = True, shell: bool = True,
                 params: dict | None = None, reject: dict | None = None,
                 status: str | None = STATUS, leave_offboard_after: float | None = None,
                 active: bool = True, boot_log: bool = False, log_dir=None,
                 ground_z: float = 0.0):
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                               source_component=1, dialect="common")
        self.answer, self.shell_on, self.status = answer, shell, status
        self.reject = reject or {}
        self.leave_offboard_after = leave_offboard_after
        self.active, self.boot_log, self.log_dir = active, boot_log, log_dir
        self.params = {"CTSM_EN": (1, 6), "SDLOG_PROFILE": (131, 6), "MPC_THR_HOVER": (0.5, 9)}
        self.params.update(params or {})
        self.mode, self.armed = (4, 3), False  # AUTO.LOITER on the ground
        self.landed = False  # True after the flight's landing (the boot log closed)
        # ground_z: the local z on the ground (PX4's EKF starts off the origin)
        self.ground_z = ground_z
        self.x, self.z, self.yaw, self.roll, self.pitch = 0.0, ground_z, 0.3, 0.0, 0.0
        self.lat, self.lon, self.alt = 473977420, 85455940, 488.0
        self.logs = [(1767225600, 1_000_000)]
        self.events: list[tuple[float, object]] = []
        self.commands: list[tuple[float, int, tuple]] = []
        self.setpoints: list[tuple[float, int, tuple, float, float]] = []
        self.param_sets: list[tuple[str, float]] = []
        self.shell_lines: list[str] = []
        self.mode_log: list[tuple[float, tuple[int, int]]] = []
        self.frames: list[tuple[int, int]] = []  # (command, frame) of each COMMAND_INT
        self._buf = b""
        self._quit = threading.Event()
        self._offboard_since: float | None = None

    def stop(self) -> None:
        self._quit.set()
        self.join(2.0)
        self.conn.close()

    def set_mode(self, mode: tuple[int, int]) -> None:
        self.mode = mode
        self.mode_log.append((time.monotonic(), mode))
        self._offboard_since = time.monotonic() if mode == (6, 0) else None

    # ---------------------------------------------------------------- what it answers
    def _ack(self, cmd: int, result: int = M.MAV_RESULT_ACCEPTED) -> None:
        self.conn.mav.command_ack_send(cmd, result)

    def _text(self, text: str) -> None:
        self.conn.mav.statustext_send(M.MAV_SEVERITY_INFO, text.encode())

    def _later(self, delay: float, action) -> None:
        self.events.append((time.monotonic() + delay, action))

    def _command(self, cmd: int, p: tuple) -> None:
        self.commands.append((time.monotonic(), cmd, p))
        if cmd in self.reject:
            self._text("Preflight Fail: fake refusal")
            self._ack(cmd, self.reject[cmd])
            return
        if cmd == M.MAV_CMD_DO_SET_MODE:
            mode = (int(p[1]), int(p[2]))
            recent = self.setpoints and time.monotonic() - self.setpoints[-1][0] < 0.5
            if mode == (6, 0) and not recent:  # PX4: no offboard signal, no offboard
                self._ack(cmd, M.MAV_RESULT_DENIED)
                return
            self.set_mode(mode)
        elif cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = p[0] == 1
            if not self.boot_log:  # the logger opens a file at arming
                self.logs.append((int(time.time()), 100_000))
                self._text("[logger] ./log/2026-01-01/00_00_00.ulg\t")
        elif cmd == M.MAV_CMD_NAV_TAKEOFF:
            self.set_mode((4, 2))

            def up():
                self.z = self.ground_z - (p[6] - self.alt)
                self.set_mode((4, 3))
            self._later(0.2, up)
        elif cmd == M.MAV_CMD_NAV_LAND:
            self.set_mode((4, 6))

            def down():
                self.z, self.armed, self.landed = self.ground_z, False, True
                t_utc, size = self.logs[-1]
                self.logs[-1] = (t_utc, size + 2_000_000)  # written during the flight
                if self.log_dir is not None:  # PX4: <rootfs>/log/<day>/<time>.ulg
                    (self.log_dir / "2026-01-01").mkdir(exist_ok=True)
                    (self.log_dir / "2026-01-01" / "00_00_00.ulg").write_bytes(b"ULog")
            self._later(0.2, down)
        elif cmd == M.MAV_CMD_DO_REPOSITION:
            def move():
                self.x += (p[4] - self.lat) * 1e-7 * math.pi / 180 * 6371000.0
                self.yaw = p[3]
            self._later(0.2, move)
        self._ack(cmd)

    def _param_value(self, name: str) -> None:
        value, kind = self.params[name]
        wire = struct.unpack("<f", struct.pack("<i", value))[0] if kind == 6 else value
        self.conn.mav.param_value_send(name.encode(), wire, kind, len(self.params), 65535)

    def _shell(self, data: bytes) -> None:
        self._buf += data
        while b"\n" in self._buf:
            line, self._buf = self._buf.split(b"\n", 1)
            cmd = line.decode().strip()
            self.shell_lines.append(cmd)
            if cmd.endswith(" status"):
                name = cmd[:-len(" status")]
                if name == "ctsm_att_control" and self.status is not None:
                    out = ACTIVE if self.armed and self.active else self.status
                elif name == "logger":  # SITL logs from boot (or arming) to disarm
                    out = LOGGER_ON if self.armed or (self.boot_log and not self.landed) \
                        else LOGGER_OFF
                elif name == "mc_rate_control":
                    out = "INFO  [mc_rate_control] Running\npxh> "
                elif name.endswith("_att_control"):
                    out = f"INFO  [{name}] not running\npxh> "
                else:
                    out = f"Invalid command: {name}\npxh> "
                data_out = f"{cmd}\r\n{out}".encode()
                for i in range(0, len(data_out), 70):
                    chunk = data_out[i:i + 70]
                    self.conn.mav.serial_control_send(
                        M.SERIAL_CONTROL_DEV_SHELL, M.SERIAL_CONTROL_FLAG_REPLY, 0, 0,
                        len(chunk), list(chunk.ljust(70, b"\0")))

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "SET_ATTITUDE_TARGET":
            self.setpoints.append((time.monotonic(), msg.type_mask, tuple(msg.q),
                                   msg.body_yaw_rate, msg.thrust))
            if self.mode == (6, 0):
                w, x, y, z = msg.q
                self.roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
                self.pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
                self.yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        if not self.answer:
            return
        if kind == "COMMAND_LONG":
            self._command(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4,
                                        msg.param5, msg.param6, msg.param7))
        elif kind == "COMMAND_INT":
            self.frames.append((msg.command, msg.frame))
            if msg.frame != M.MAV_FRAME_GLOBAL_INT:  # PX4 main: "frame invalid for command"
                self.commands.append((time.monotonic(), msg.command, ()))
                self._ack(msg.command, 9)  # MAV_RESULT_UNSUPPORTED_MAV_FRAME
                return
            self._command(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4,
                                        msg.x, msg.y, msg.z))
        elif kind == "PARAM_REQUEST_READ":
            if msg.param_id in self.params:
                self._param_value(msg.param_id)
            else:
                self.conn.mav.param_error_send(255, 0, msg.param_id.encode(), -1,
                                               M.MAV_PARAM_ERROR_DOES_NOT_EXIST)
        elif kind == "PARAM_SET":
            value = msg.param_value
            if msg.param_type == 6:
                value = struct.unpack("<i", struct.pack("<f", value))[0]
            self.param_sets.append((msg.param_id, value))
            self.params[msg.param_id] = (value, msg.param_type)
            self._param_value(msg.param_id)
        elif kind == "SERIAL_CONTROL" and self.shell_on and msg.count:
            self._shell(bytes(msg.data[:msg.count]))
        elif kind == "LOG_REQUEST_LIST":
            for i, (t_utc, size) in enumerate(self.logs):
                self.conn.mav.log_entry_send(i, len(self.logs), len(self.logs) - 1, t_utc, size)

    # ---------------------------------------------------------------- the loop
    def run(self) -> None:
        next_hb = next_stream = 0.0
        while not self._quit.is_set():
            now = time.monotonic()
            for due, action in [e for e in self.events if e[0] <= now]:
                self.events.remove((due, action))
                action()
            if self._offboard_since is not None and self.leave_offboard_after is not None \
                    and now - self._offboard_since > self.leave_offboard_after:
                self.set_mode((4, 3))  # a failsafe: Hold
                self._text("Failsafe: fake offboard loss")
            if now >= next_hb:
                base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                    M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
                custom = (self.mode[0] << 16) | (self.mode[1] << 24)
                self.conn.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base,
                                             custom, M.MAV_STATE_ACTIVE)
                next_hb = now + 0.1
            if now >= next_stream and self.answer:
                ms = int(now * 1000) & 0xFFFFFFFF
                self.conn.mav.attitude_send(ms, self.roll, self.pitch, self.yaw, 0, 0, 0)
                self.conn.mav.local_position_ned_send(ms, self.x, 0.0, self.z, 0, 0, 0)
                self.conn.mav.global_position_int_send(ms, self.lat, self.lon,
                                                       int(self.alt * 1000), 0, 0, 0, 0, 0)
                self.conn.mav.extended_sys_state_send(0, 2 if self.z < -0.5 else 1)
                next_stream = now + 0.02
            msg = self.conn.recv_match(blocking=True, timeout=0.002)
            while msg is not None:
                self._handle(msg)
                msg = self.conn.recv_match(blocking=False)


def args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="designer")
    fly.add_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(["fly", *argv])


@pytest.fixture
def px4():
    """Start a fake PX4 for a driver listening on a free loopback port: px4(**behaviour)."""
    started = []

    def make(**behaviour) -> tuple[FakePX4, str]:
        port = free_port()
        fake = FakePX4(port, **behaviour)
        fake.start()
        started.append(fake)
        return fake, f"udpin:127.0.0.1:{port}"

    yield make
    for fake in started:
        fake.stop()


def flown(fake: FakePX4, url: str, experiment: str, capsys, *extra: str) -> tuple[int, str, str]:
    code = fly.main_fly(args("--connect", url, "--experiment", experiment, "--timeout", "3",
                             "--time-scale", SCALE, *extra))
    out, err = capsys.readouterr()
    return code, out, err


def commands(fake: FakePX4) -> list[int]:
    return [c for _, c, _ in fake.commands if c != M.MAV_CMD_SET_MESSAGE_INTERVAL]


def euler(q) -> tuple[float, float, float]:
    w, x, y, z = q
    return (math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
            math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))),
            math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def offboard_setpoints(fake: FakePX4) -> list[tuple[float, int, tuple, float, float]]:
    """The set-points received while the fake was in offboard mode."""
    (t_on,) = [t for t, m in fake.mode_log if m == (6, 0)]
    t_off = min(t for t, m in fake.mode_log if t > t_on)
    return [sp for sp in fake.setpoints if t_on <= sp[0] <= t_off]


# ----------------------------------------------------------------------------- flights


def test_stabilisation_flown_at_the_stated_rate(px4, capsys):
    fake, url = px4()
    code, out, err = flown(fake, url, "stabilisation", capsys)
    assert code == 0, err
    # arm, take off, offboard, Hold, land: in this order
    assert commands(fake) == [M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF,
                              M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_NAV_LAND]
    modes = [(int(p[1]), int(p[2])) for _, c, p in fake.commands if c == M.MAV_CMD_DO_SET_MODE]
    assert modes == [(6, 0), (4, 3)]
    takeoff = [p for _, c, p in fake.commands if c == M.MAV_CMD_NAV_TAKEOFF][0]
    assert takeoff[6] == pytest.approx(fake.alt + 5.0)  # 5 m above the ground, AMSL
    assert fake.param_sets == [("SDLOG_PROFILE", 147)]  # 131 + the high-rate bit
    assert "ctsm_att_control status" in fake.shell_lines
    # the stream: >= 1 s before offboard was asked for, then 50 Hz throughout
    first_mode = min(t for t, c, _ in fake.commands if c == M.MAV_CMD_DO_SET_MODE)
    assert first_mode - fake.setpoints[0][0] >= 0.9
    sps = offboard_setpoints(fake)
    times = [t for t, *_ in sps]
    gaps = sorted(b - a for a, b in zip(times, times[1:], strict=False))
    rate = (len(times) - 1) / (times[-1] - times[0])
    assert 45.0 <= rate <= 55.0, rate
    assert gaps[int(0.95 * len(gaps))] < 1.5 / 50 and gaps[-1] < 0.25
    # the profile: held at [20, -20, 15] deg (yaw from the start heading), then level
    angles = [euler(q) for _, _, q, _, _ in sps]
    yaw0 = 0.3
    runs = [a for i, a in enumerate(angles) if i == 0 or a != angles[i - 1]]
    level, offset = (0.0, 0.0, yaw0), (20 * fly.DEG, -20 * fly.DEG, yaw0 + 15 * fly.DEG)
    assert len(runs) == 3  # level (before offboard), the offset, level (the step at t = 0)
    for got, want in zip(runs, (level, offset, level), strict=True):
        assert got == pytest.approx(want, abs=1e-6)
    held = sum(1 for a in angles if a == runs[1]) / 50.0
    assert held == pytest.approx(fly.LEAD * float(SCALE), abs=0.06)
    assert all(mask & M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE for _, mask, *_ in sps)
    assert all(0.05 <= thrust <= 0.95 for *_, thrust in sps)
    # the ULog names: the logger's message and the new LOG_ENTRY
    assert "./log/2026-01-01/00_00_00.ulg (logger)" in out
    assert "log id 1: " in out and "log id 0: " not in out
    assert "WARNING SDLOG_PROFILE was 131, set to 147" in out


def test_tracking_feeds_the_yaw_rate_forward(px4, capsys):
    fake, url = px4()
    code, out, err = flown(fake, url, "tracking", capsys)
    assert code == 0, err
    sps = [sp for sp in offboard_setpoints(fake)
           if not sp[1] & M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE]
    assert len(sps) > 50
    scale = float(SCALE)
    w = 0.1 * math.pi
    rolls = []
    for _, _mask, q, yaw_rate, _ in sps:
        roll, pitch, yaw = euler(q)
        assert pitch == pytest.approx(-roll, abs=1e-5)  # -10 sin and 10 sin
        # yaw - yaw0 = 15 cos(w t), roll = -10 sin(w t): the rate is 1.5 w roll / scale
        assert yaw_rate == pytest.approx(1.5 * w * roll / scale, abs=2e-4)
        assert math.hypot(roll / (10 * fly.DEG), fly.wrap(yaw - 0.3) / (15 * fly.DEG)) \
            == pytest.approx(1.0, abs=1e-4)
        rolls.append(roll)
    assert max(rolls) == pytest.approx(10 * fly.DEG, abs=0.3 * fly.DEG)
    assert min(rolls) == pytest.approx(-10 * fly.DEG, abs=0.3 * fly.DEG)


def test_load_steps_without_the_load(px4, capsys):
    fake, url = px4()
    code, out, err = flown(fake, url, "load", capsys, "--setpoint-rate", "25")
    assert code == 0, err
    times = [t for t, *_ in offboard_setpoints(fake)]
    assert (len(times) - 1) / (times[-1] - times[0]) == pytest.approx(25.0, rel=0.1)
    assert "SIH models no payload: the 117 g load of Section IV.D is left out" in out
    seen = []
    for _, _, q, _, _ in offboard_setpoints(fake):
        r, p, y = (round(a / fly.DEG, 3) for a in euler(q))
        key = (r, p, round(fly.wrap((y * fly.DEG) - 0.3) / fly.DEG, 3))
        if not seen or seen[-1] != key:
            seen.append(key)
    z = (0.0, 0.0, 0.0)
    assert seen == [z, (10.0, 0.0, 0.0), z, (0.0, 10.0, 0.0), z, (0.0, 0.0, 10.0), z]


def test_mission(px4, capsys):
    fake, url = px4()
    code, out, err = flown(fake, url, "mission", capsys)
    assert code == 0, err
    assert commands(fake) == [M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF,
                              M.MAV_CMD_DO_REPOSITION, M.MAV_CMD_NAV_LAND]
    (p,) = [p for _, c, p in fake.commands if c == M.MAV_CMD_DO_REPOSITION]
    assert p[3] == pytest.approx(fly.wrap(0.3 + math.pi / 2), abs=1e-6)  # radians, +90 deg
    north = (p[4] - fake.lat) * 1e-7 * math.pi / 180 * 6371000.0
    assert north == pytest.approx(5.0, abs=0.02) and p[5] == fake.lon
    assert not fake.setpoints  # no offboard in the mission
    # PX4 main takes COMMAND_INT in MAV_FRAME_GLOBAL_INT only (UNSUPPORTED_MAV_FRAME else)
    assert fake.frames == [(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_INT)]


def test_px4s_refusal_of_a_frame_is_named():
    """pymavlink 2.4 calls MAV_RESULT 9 MAV_RESULT_ENUM_END: PX4 main's answer to a
    COMMAND_INT in another frame than GLOBAL_INT must be named as what it is."""
    assert fly_link.result_name(9) == "MAV_RESULT_UNSUPPORTED_MAV_FRAME"
    assert fly_link.result_name(M.MAV_RESULT_DENIED) == "MAV_RESULT_DENIED"
    assert fly_link.result_name(77) == "MAV_RESULT 77"


def test_refused_reposition_lands_and_names_the_result(px4, capsys):
    fake, url = px4(reject={M.MAV_CMD_DO_REPOSITION: 9})
    code, out, err = flown(fake, url, "mission", capsys)
    assert code == 1 and "reposition: PX4 answered MAV_RESULT_UNSUPPORTED_MAV_FRAME" in err, err
    assert commands(fake)[-1] == M.MAV_CMD_NAV_LAND and "landing after the error" in out


def test_takeoff_height_from_the_ground_not_the_origin(px4, capsys):
    """PX4's EKF puts the vehicle on the ground off z = 0 after boot (0.7 m in SITL): the
    height is said from the take-off point, and the takeoff waited for 5 m above it."""
    fake, url = px4(ground_z=0.7)
    code, out, err = flown(fake, url, "stabilisation", capsys)
    assert code == 0, err
    assert "fly: airborne, 5.0 m above the take-off point" in out


def test_module_status_as_px4_prints_it():
    """The real `status` lines carry PX4's `INFO  [module] ` prefix (PX4 SITL main)."""
    assert fly.module_state(STATUS) == "inactive"
    assert fly.module_state(STATUS.replace("state: inactive", "state: active")) == "active"
    assert fly.module_state("state: active; core x\n") == "active"  # without the prefix
    assert fly.module_state("INFO  [ctsm_att_control] not running\npxh> ") is None
    assert "allocator geometry: CA_ROTOR* match the design's X quad" in fly.status_lines(STATUS)


# ----------------------------------------------------------------------------- refusals


def _never_armed(fake: FakePX4) -> bool:
    return M.MAV_CMD_COMPONENT_ARM_DISARM not in commands(fake)


@pytest.mark.parametrize(("behaviour", "extra", "said"), [
    ({"params": {"CTSM_EN": (0, 6)}}, (), "CTSM_EN = 0: ctsm_att_control is disabled"),
    ({"status": None}, (), "ctsm_att_control is not running"),
    ({}, ("--module", "bssmc_att_control"), "parameter BSM_EN not found on the vehicle"),
    ({}, ("--module", "my_controller", "--en-param", "CTSM_EN"),
     "`my_controller status` printed no state line: is my_controller a designer module? It "
     "said: my_controller status\nInvalid command: my_controller"),
])
def test_checks_before_arming(px4, capsys, behaviour, extra, said):
    fake, url = px4(**behaviour)
    code, out, err = flown(fake, url, "mission", capsys, *extra)
    assert code == 1 and said in err, err
    assert _never_armed(fake)


def test_stock_controllers(px4, capsys):
    fake, url = px4()
    code, out, err = flown(fake, url, "mission", capsys, "--module", "stock")
    assert code == 0, err
    # no <P>_EN, no module status in flight; the logger's file before and after
    assert fake.shell_lines == ["mc_rate_control status", "logger status", "logger status"]


def test_a_module_that_is_not_flying_is_caught_in_the_hover(px4, capsys):
    fake, url = px4(active=False)  # its status stays "inactive" while armed and airborne
    code, out, err = flown(fake, url, "stabilisation", capsys)
    assert code == 1 and "ctsm_att_control is not the controller flying" in err, err
    assert commands(fake) == [M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF,
                              M.MAV_CMD_NAV_LAND]
    assert not fake.setpoints


def test_the_log_written_from_boot_and_the_log_folder(px4, capsys, tmp_path):
    fake, url = px4(boot_log=True, log_dir=tmp_path)
    (tmp_path / "old.ulg").write_bytes(b"ULog")
    os.utime(tmp_path / "old.ulg", (time.time() - 3600, time.time() - 3600))
    code, out, err = flown(fake, url, "mission", capsys, "--log-dir", str(tmp_path))
    assert code == 0, err
    assert "log id 0: 2026-01-01 00:00:00 UTC, 3.0 MB (LOG_ENTRY)" in out  # it grew
    assert "old.ulg" not in out and "(logger)" not in out
    # the logger's message went out at boot, before the driver listened: `logger status`
    # names the file (real SITL: SDLOG_MODE 1, the file from boot to disarm), relative to
    # PX4's rootfs: said once, as the file of --log-dir
    path = tmp_path / "2026-01-01" / "00_00_00.ulg"
    assert f"  {path} (logger status)\n" in out and out.count(str(path)) == 1, out
    fake, url = px4(boot_log=True)
    code, out, err = flown(fake, url, "mission", capsys)
    assert code == 0 and "  ./log/2026-01-01/00_00_00.ulg (logger status)\n" in out, err


def test_without_a_shell_the_parameter_check_still_runs(px4, capsys):
    fake, url = px4(shell=False)
    code, out, err = flown(fake, url, "mission", capsys)
    assert code == 0, err
    assert "no answer from PX4's MAVLink shell: `ctsm_att_control status` not read" in out


def test_an_unknown_module_needs_its_enable_parameter(capsys):
    code = fly.main_fly(args("--module", "my_att_control", "--timeout", "1"))
    assert code == 2
    assert "--en-param" in capsys.readouterr().err


def test_params_file_compared_with_the_vehicle(px4, capsys, tmp_path):
    files = render_sih(default_design())
    path = tmp_path / "ctsm.params"
    path.write_text(files["px4/ctsm_att_control/sih/ctsm_att_control.params"])
    want = fly.read_params_file(str(path))
    assert want["SIH_MASS"] == 1.636 and want["IMU_INTEG_RATE"] == 400
    vehicle = {k: (v, 6 if isinstance(v, int) else 9) for k, v in want.items()}
    vehicle["SIH_MASS"] = (1.0, 9)  # SIH's own quad
    fake, url = px4(params=vehicle)
    code, out, err = flown(fake, url, "mission", capsys, "--params", str(path))
    assert code == 1 and "SIH_MASS = 1 (file 1.636)" in err, err
    assert _never_armed(fake)
    vehicle["SIH_MASS"] = (1.636, 9)
    fake, url = px4(params=vehicle)
    code, out, err = flown(fake, url, "mission", capsys, "--params", str(path))
    assert code == 0 and f"{len(want)} parameters equal" in out, err
    bad = tmp_path / "bad.params"
    bad.write_text("1 1 SIH_MASS 1.636 9\n")  # spaces, not tabs
    assert fly.main_fly(args("--params", str(bad))) == 2
    assert "bad.params:1: not a QGroundControl parameter line" in capsys.readouterr().err


def test_sdlog_profile_already_full_rate_is_left_alone(px4, capsys):
    fake, url = px4(params={"SDLOG_PROFILE": (147, 6)})
    code, out, err = flown(fake, url, "mission", capsys)
    assert code == 0, err
    assert fake.param_sets == [] and "SDLOG_PROFILE = 147 (high-rate bit set)" in out


def test_refused_arming_is_reported_with_px4s_reason(px4, capsys):
    fake, url = px4(reject={M.MAV_CMD_COMPONENT_ARM_DISARM: M.MAV_RESULT_DENIED})
    code, out, err = flown(fake, url, "stabilisation", capsys)
    assert code == 1
    assert "arm: PX4 answered MAV_RESULT_DENIED" in err and "Preflight Fail" in err
    assert M.MAV_CMD_NAV_TAKEOFF not in commands(fake)


def test_leaving_offboard_lands_and_fails(px4, capsys):
    fake, url = px4(leave_offboard_after=0.2)
    code, out, err = flown(fake, url, "tracking", capsys)
    assert code == 1 and "PX4 left offboard mode during tracking (now AUTO.LOITER)" in err
    assert commands(fake)[-1] == M.MAV_CMD_NAV_LAND and "landing after the error" in out


# ----------------------------------------------------------------------------- no answer


def test_nobody_there_fails_within_the_timeout(capsys):
    t = time.monotonic()
    code = fly.main_fly(args("--connect", f"udpin:127.0.0.1:{free_port()}", "--timeout", "1"))
    assert code == 1 and time.monotonic() - t < 3.0
    assert "no heartbeat from PX4 on udpin:127.0.0.1:" in capsys.readouterr().err


def test_a_peer_that_never_answers_fails_within_seconds(px4, capsys):
    fake, url = px4(answer=False)  # heartbeats only
    t = time.monotonic()
    code = fly.main_fly(args("--connect", url, "--timeout", "1"))
    assert code == 1 and time.monotonic() - t < 4.0
    assert "parameter CTSM_EN: no PARAM_VALUE within 1 s" in capsys.readouterr().err
    assert _never_armed(fake)


@pytest.mark.parametrize("scheme", ["tcp", "udpout"])
def test_a_closed_port(capsys, scheme):
    port = free_port(socket.SOCK_STREAM if scheme == "tcp" else socket.SOCK_DGRAM)
    t = time.monotonic()
    code = fly.main_fly(args("--connect", f"{scheme}:127.0.0.1:{port}", "--timeout", "1"))
    err = capsys.readouterr().err
    assert code == 1 and time.monotonic() - t < 3.0, err
    said = "Connection refused" if scheme == "tcp" else "no heartbeat from PX4"
    assert said in err and "Traceback" not in err


@pytest.mark.parametrize(("url", "want"), [
    ("udp://:14540", "udpin:0.0.0.0:14540"), ("udp://127.0.0.1:14550", "udpin:127.0.0.1:14550"),
    ("tcp://127.0.0.1:5760", "tcp:127.0.0.1:5760"), ("udpout:127.0.0.1:14580", None),
])
def test_connection_strings(url, want):
    assert fly_link.connection_string(url) == (want or url)


def test_bad_options(capsys):
    for argv, said in ((("--connect", "serial0"), "--connect 'serial0'"),
                       (("--setpoint-rate", "10"), "must be >= 20 Hz")):
        assert fly.main_fly(args(*argv)) == 2
        assert said in capsys.readouterr().err


# ----------------------------------------------------------------------------- tables


def test_experiments_are_the_simulators_scenarios():
    """The offboard profiles are sim.scenarios' stabilisation, tracking and load (without its
    load) at every time."""
    for name, exp in fly.experiments().items():
        sc = BUILTIN[name]()
        assert exp.duration == sc.duration and exp.initial == sc.initial_attitude
        assert not sc.filter or not sc.steps  # raw steps, as flown
        assert exp.steps == tuple((s.time, s.axis, s.value) for s in sc.steps)
        assert exp.sinusoids == tuple((s.axis, s.amplitude, s.frequency, s.phase)
                                      for s in sc.sinusoids)
        assert all(s.offset == 0.0 for s in sc.sinusoids)
        d = default_design()
        ts = sc.times(d)[::97]
        ref, rate, _ = sc.reference(d)
        for i, t in zip(range(0, len(sc.times(d)), 97), ts, strict=True):
            eta, yaw_rate = exp.target(float(t))
            assert [fly.wrap(a) for a in eta] == pytest.approx(list(ref[i]), abs=1e-12)
            if exp.sinusoids:
                assert yaw_rate == pytest.approx(rate[i, 2], abs=1e-12)
    assert fly.experiments()["tracking"].target(-1.0)[0] == BUILTIN["tracking"]().initial_attitude


def test_quaternion_convention():
    for angles in ((0.3, -0.2, 1.1), (20 * fly.DEG, -20 * fly.DEG, 2.5)):
        want = quaternion_from_euler(np.array(angles))  # the project's ZYX convention
        assert fly.euler_to_quat(*angles) == pytest.approx(list(want), abs=1e-12)


def test_module_prefixes_are_the_built_in_modules():
    names = builtin_module_names()
    assert fly.MODULE_PREFIXES == {n.module: n.param_prefix for n in names.values()}


def test_fly_imports_light():
    """`designer --help` imports designer.fly through the parser: no pymavlink, no numpy."""
    code = ("import sys, designer.fly; "
            "print(sorted(m for m in ('pymavlink', 'numpy', 'casadi') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"
