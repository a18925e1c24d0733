"""The MAVLink link of ``designer fly``: a connection to PX4 (pymavlink), our heartbeat, the
set-point stream, parameters, commands, the MAVLink shell and the log list, every wait bounded.

:mod:`designer.fly` flies the experiments over it; moved out of it to keep each file one
subject (the flight, the link).
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field

DEFAULT_URL = "udpin:127.0.0.1:14540"
OUR_SYSID, OUR_COMPID = 245, 190
PX4_MAIN = {"POSCTL": 3, "AUTO": 4, "OFFBOARD": 6}
AUTO_SUB = {"TAKEOFF": 2, "LOITER": 3, "LAND": 6}


# MAV_RESULT values an older pymavlink names MAV_RESULT_ENUM_END or not at all
MAV_RESULT_NAMES = {6: "MAV_RESULT_CANCELLED", 7: "MAV_RESULT_COMMAND_LONG_ONLY",
                    8: "MAV_RESULT_COMMAND_INT_ONLY", 9: "MAV_RESULT_UNSUPPORTED_MAV_FRAME",
                    10: "MAV_RESULT_PERMISSION_DENIED"}


def result_name(result: int) -> str:
    """MAV_RESULT's name of ``result`` (the number itself if unknown)."""
    if result in MAV_RESULT_NAMES:
        return MAV_RESULT_NAMES[result]
    entry = _mavutil().mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None and not entry.name.endswith("ENUM_END") \
        else f"MAV_RESULT {result}"


class FlyError(RuntimeError):
    """The flight cannot go on; the message says what did not answer or what was wrong."""


class UsageError(FlyError):
    """A bad option value (exit 2)."""



# ----------------------------------------------------------------------------- the link


def _mavutil():
    """pymavlink's mavutil with the common dialect over MAVLink 2 (PX4's)."""
    os.environ.setdefault("MAVLINK20", "1")
    try:
        from pymavlink import mavutil
    except ImportError:  # pragma: no cover - the [fly] extra
        raise UsageError("designer fly needs pymavlink: pip install 'designer[fly]'") from None
    mavutil.set_dialect("common")
    return mavutil


def connection_string(url: str) -> str:
    """pymavlink's connection string for ``url``: its own forms (``udpin:``, ``udpout:``,
    ``tcp:``, ...) as they are, MAVSDK's ``udp://[host]:port`` (listen) and
    ``tcp://host:port``; UsageError otherwise."""
    m = re.fullmatch(r"(udp|udpin|tcp)://([^:/]*):(\d+)", url)
    if m:
        kind, host, port = m.groups()
        if kind == "tcp":
            return f"tcp:{host or '127.0.0.1'}:{port}"
        return f"udpin:{host or '0.0.0.0'}:{port}"
    if re.fullmatch(r"(udpin|udpout|udp|tcp|tcpin):[^:]+:\d+", url):
        return url
    raise UsageError(f"--connect {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, "
                     f"tcp:HOST:PORT or udp://[HOST]:PORT (default {DEFAULT_URL})")


@dataclass
class State:
    """What the vehicle last told us."""

    heartbeat: object | None = None
    heartbeat_at: float = 0.0
    attitude: object | None = None
    local: object | None = None
    glob: object | None = None
    acks: dict[int, int] = field(default_factory=dict)
    params: dict[str, float | int] = field(default_factory=dict)
    param_errors: dict[str, int] = field(default_factory=dict)
    texts: list[str] = field(default_factory=list)
    ulogs: list[str] = field(default_factory=list)
    shell: bytearray = field(default_factory=bytearray)
    shell_at: float = 0.0
    log_entries: dict[int, tuple[int, int]] = field(default_factory=dict)
    num_logs: int | None = None


class Link:
    """A MAVLink connection to PX4: our heartbeat at 1 Hz, an optional set-point stream,
    every wait bounded."""

    def __init__(self, url: str, timeout: float, say: Callable[[str], None]):
        self.mavutil = _mavutil()
        self.mavlink = self.mavutil.mavlink
        self.timeout, self.say = timeout, say
        self.url = connection_string(url)
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # pymavlink prints its retries
                self.conn = self.mavutil.mavlink_connection(
                    self.url, source_system=OUR_SYSID, source_component=OUR_COMPID,
                    dialect="common", retries=0, reconnect_delay=0.2)
        except (OSError, ValueError) as exc:
            reason = getattr(exc, "strerror", None) or str(exc)
            raise FlyError(f"cannot open {self.url}: {reason} (is PX4 SITL running, and is "
                           "the port free?)") from None
        self.s = State()
        self.target = (1, 1)
        self.stream: Callable[[], None] | None = None
        self.stream_period = 0.02
        self._next_hb = self._next_sp = 0.0
        self.no_shell = False

    def close(self) -> None:
        self.conn.close()

    # -- receiving
    def _handle(self, msg) -> None:
        kind = msg.get_type()
        s = self.s
        if kind == "HEARTBEAT":
            if msg.get_srcComponent() == 1 and msg.autopilot != self.mavlink.MAV_AUTOPILOT_INVALID \
                    and msg.type != self.mavlink.MAV_TYPE_GCS:
                s.heartbeat, s.heartbeat_at = msg, time.monotonic()
                self.target = (msg.get_srcSystem(), msg.get_srcComponent())
        elif s.heartbeat is not None and msg.get_srcSystem() != self.target[0]:
            return
        elif kind == "ATTITUDE":
            s.attitude = msg
        elif kind == "LOCAL_POSITION_NED":
            s.local = msg
        elif kind == "GLOBAL_POSITION_INT":
            s.glob = msg
        elif kind == "COMMAND_ACK":
            s.acks[msg.command] = msg.result
        elif kind == "PARAM_VALUE":
            value = msg.param_value
            if msg.param_type == self.mavlink.MAV_PARAM_TYPE_INT32:  # PX4: bytewise
                value = struct.unpack("<i", struct.pack("<f", value))[0]
            s.params[msg.param_id] = value
        elif kind == "PARAM_ERROR":
            s.param_errors[msg.param_id] = msg.error
        elif kind == "STATUSTEXT":
            text = msg.text.strip()
            s.texts.append(text)
            if text.startswith("[logger] "):
                s.ulogs.append(text[len("[logger] "):].strip())
            self.say(f"px4: {text}")
        elif kind == "SERIAL_CONTROL" and msg.flags & self.mavlink.SERIAL_CONTROL_FLAG_REPLY:
            s.shell += bytes(msg.data[:msg.count])
            s.shell_at = time.monotonic()
        elif kind == "LOG_ENTRY":
            s.num_logs = msg.num_logs
            if msg.num_logs:
                s.log_entries[msg.id] = (msg.time_utc, msg.size)

    def _service(self) -> None:
        now = time.monotonic()
        if now >= self._next_hb:
            self.conn.mav.heartbeat_send(self.mavlink.MAV_TYPE_GCS,
                                         self.mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                         self.mavlink.MAV_STATE_ACTIVE)
            self._next_hb = now + 1.0
        if self.stream is not None and now >= self._next_sp:
            self.stream()
            # next slot on the grid, not after a late one: the rate holds on average
            self._next_sp = max(self._next_sp + self.stream_period, now - self.stream_period)
        if self.s.heartbeat is not None and now - self.s.heartbeat_at > max(self.timeout, 3.0):
            raise FlyError(f"PX4 stopped answering: no heartbeat for "
                           f"{now - self.s.heartbeat_at:.1f} s on {self.url}")

    def spin(self, done: Callable[[], bool], timeout: float) -> bool:
        """Receive and service until ``done()`` (True) or ``timeout`` s passed (False)."""
        end = time.monotonic() + timeout
        while True:
            self._service()
            if done():
                return True
            now = time.monotonic()
            if now >= end:
                return False
            wake = min(end, self._next_hb, self._next_sp if self.stream else end)
            try:
                msg = self.conn.recv_match(blocking=True, timeout=max(wake - now, 0.0005))
                while msg is not None:
                    if msg.get_type() != "BAD_DATA":
                        self._handle(msg)
                    msg = self.conn.recv_match(blocking=False)
            except OSError as exc:
                raise FlyError(f"{self.url}: {exc.strerror or exc} (is PX4 SITL running?)") \
                    from None

    def wait(self, done: Callable[[], bool], timeout: float, what: str) -> None:
        if not self.spin(done, timeout):
            raise FlyError(f"{what}: nothing within {timeout:g} s{self._recent()}")

    def _recent(self) -> str:
        texts = self.s.texts[-3:]
        return f" (PX4 said: {' | '.join(texts)})" if texts else ""

    # -- requests
    def connect(self) -> None:
        self.say(f"fly: waiting for PX4's heartbeat on {self.url}")
        if not self.spin(lambda: self.s.heartbeat is not None, self.timeout):
            raise FlyError(f"no heartbeat from PX4 on {self.url} within {self.timeout:g} s: is "
                           "PX4 SITL running, and is this its offboard port (14540)?")
        hb = self.s.heartbeat
        if hb.autopilot != self.mavlink.MAV_AUTOPILOT_PX4:
            raise FlyError(f"the autopilot on {self.url} is not PX4 (MAV_AUTOPILOT {hb.autopilot})")
        self.say(f"fly: PX4 system {self.target[0]}, mode {self.mode_name()}")

    def _retry(self, send: Callable[[], None], done: Callable[[], bool], period: float) -> None:
        """``send()`` every ``period`` s until ``done()`` or ``self.timeout`` s passed."""
        end = time.monotonic() + self.timeout
        while time.monotonic() < end:
            send()
            if self.spin(done, min(period, end - time.monotonic())):
                return

    def command(self, cmd: int, *params: float, what: str) -> None:
        """COMMAND_LONG, resent every second until acknowledged; FlyError unless accepted."""
        p = (list(params) + [0.0] * 7)[:7]
        self.s.acks.pop(cmd, None)
        self._retry(lambda: self.conn.mav.command_long_send(*self.target, cmd, 0, *p),
                    lambda: cmd in self.s.acks, 1.0)
        self._check_ack(cmd, what)

    def command_int(self, cmd: int, frame: int, params: tuple[float, float, float, float],
                    x: int, y: int, z: float, what: str) -> None:
        self.s.acks.pop(cmd, None)
        self._retry(lambda: self.conn.mav.command_int_send(*self.target, frame, cmd, 0, 0,
                                                           *params, x, y, z),
                    lambda: cmd in self.s.acks, 1.0)
        self._check_ack(cmd, what)

    def _check_ack(self, cmd: int, what: str) -> None:
        result = self.s.acks.get(cmd)
        if result is None:
            raise FlyError(f"{what}: no COMMAND_ACK within {self.timeout:g} s{self._recent()}")
        if result not in (self.mavlink.MAV_RESULT_ACCEPTED, self.mavlink.MAV_RESULT_IN_PROGRESS):
            raise FlyError(f"{what}: PX4 answered {result_name(result)}{self._recent()}")

    def param(self, name: str) -> float | int:
        """The vehicle's value of parameter ``name`` (FlyError if unknown or unanswered)."""
        s = self.s
        s.params.pop(name, None)
        s.param_errors.pop(name, None)
        self._retry(lambda: self.conn.mav.param_request_read_send(*self.target, name.encode(), -1),
                    lambda: name in s.params or name in s.param_errors, 0.5)
        if name in s.param_errors:
            raise FlyError(f"parameter {name} not found on the vehicle (PARAM_ERROR "
                           f"{s.param_errors[name]})")
        if name not in s.params:
            raise FlyError(f"parameter {name}: no PARAM_VALUE within {self.timeout:g} s (not "
                           "in this PX4 build, or PX4 does not answer parameter requests)")
        return s.params[name]

    def set_param(self, name: str, value: int) -> None:
        """Set an int32 parameter; FlyError unless PX4 echoes the value."""
        as_float = struct.unpack("<f", struct.pack("<i", value))[0]
        self.s.params.pop(name, None)
        self._retry(lambda: self.conn.mav.param_set_send(*self.target, name.encode(), as_float,
                                                         self.mavlink.MAV_PARAM_TYPE_INT32),
                    lambda: self.s.params.get(name) == value or name in self.s.param_errors, 0.5)
        if self.s.params.get(name) != value:
            raise FlyError(f"setting {name} = {value}: PX4 did not confirm it within "
                           f"{self.timeout:g} s")

    def shell(self, command: str, timeout: float = 3.0) -> str | None:
        """Run ``command`` in PX4's MAVLink shell; its output, or None without a shell (then
        not asked again)."""
        m = self.mavlink
        if self.no_shell:
            return None
        self.s.shell = bytearray()
        data = (command + "\n").encode()
        flags = m.SERIAL_CONTROL_FLAG_RESPOND | m.SERIAL_CONTROL_FLAG_EXCLUSIVE
        for i in range(0, len(data), 70):
            chunk = data[i:i + 70]
            self.conn.mav.serial_control_send(m.SERIAL_CONTROL_DEV_SHELL, flags, 0, 0,
                                              len(chunk), list(chunk.ljust(70, b"\0")))

        def answered() -> bool:  # the prompt after the command's output, or 0.5 s quiet
            text = self.s.shell.decode(errors="replace")
            at = text.find(command)
            return bool(self.s.shell) and (time.monotonic() - self.s.shell_at > 0.5 or (
                at >= 0 and re.search(r"(pxh|nsh)> $", text[at:]) is not None))

        self.spin(answered, timeout)
        self.conn.mav.serial_control_send(m.SERIAL_CONTROL_DEV_SHELL, 0, 0, 0, 0, [0] * 70)
        if not self.s.shell:
            self.no_shell = True
            return None
        text = self.s.shell.decode(errors="replace").replace("\r", "")
        return re.sub(r"\x1b\[[0-9;]*[A-Za-z]", "", text)

    def log_list(self) -> dict[int, tuple[int, int]] | None:
        """The vehicle's ULog list, {id: (time_utc, size)}, or None if it does not answer."""
        self.s.log_entries, self.s.num_logs = {}, None
        self.conn.mav.log_request_list_send(*self.target, 0, 0xFFFF)
        done = self.spin(lambda: self.s.num_logs is not None
                         and len(self.s.log_entries) >= self.s.num_logs, min(self.timeout, 5.0))
        self.conn.mav.log_request_end_send(*self.target)
        return dict(self.s.log_entries) if done or self.s.log_entries else None

    # -- vehicle state
    def mode(self) -> tuple[int, int]:
        hb = self.s.heartbeat
        return ((hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF) if hb else (0, 0)

    def mode_name(self) -> str:
        main, sub = self.mode()
        names = {v: k for k, v in PX4_MAIN.items()}
        subs = {v: k for k, v in AUTO_SUB.items()}
        name = names.get(main, f"main {main}")
        return f"{name}.{subs.get(sub, sub)}" if main == PX4_MAIN["AUTO"] else name

    def armed(self) -> bool:
        hb = self.s.heartbeat
        return bool(hb and hb.base_mode & self.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def set_mode(self, main: str, sub: str | None = None) -> None:
        want = (PX4_MAIN[main], AUTO_SUB[sub] if sub else 0)
        label = f"{main}.{sub}" if sub else main
        self.command(self.mavlink.MAV_CMD_DO_SET_MODE,
                     self.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *want,
                     what=f"mode {label}")
        self.wait(lambda: self.mode() == want, self.timeout, f"mode {label} (heartbeat)")
        self.say(f"fly: mode {label}")
