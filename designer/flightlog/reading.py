"""Reading PX4 ULog files (``.ulg`` or ``.ulg.xz``) with pyulog into plain numpy arrays.

Only the topics the metrics use are parsed (first instance, ``multi_id`` 0), and the log's
parameters (their initial values: how fast the control topics were logged, ``SDLOG_PROFILE``,
``IMU_GYRO_RATEMAX``, ``IMU_INTEG_RATE``; the stock controllers' gains).  Times are seconds from the
log's start timestamp.  A file that is missing, empty, not a ULog, a damaged ``.xz`` (bad data
or check), or so truncated that no data message survives raises :class:`LogError` naming the
file; a log cut anywhere after its first data message (a ``.ulg`` or the ``.xz`` stream of a
``.ulg.xz``) is read up to the cut and flagged (``FlightLog.corrupt``, ``FlightLog.damage``).
"""

from __future__ import annotations

import contextlib
import io
import lzma
import re
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

TOPICS = (
    "vehicle_status",
    "vehicle_land_detected",
    "vehicle_local_position",
    "vehicle_attitude",
    "vehicle_attitude_setpoint",
    "vehicle_torque_setpoint",
    "actuator_motors",
    "failure_detector_status",
    "vehicle_imu_status",  # the gyro's rate: the rate loop's (designer.flightlog.metrics)
    "vehicle_attitude_groundtruth",  # SIH's true attitude (designer.flightlog.table2)
    "rate_ctrl_status",  # published by PX4's mc_rate_control: the stock controllers fly
    "vehicle_angular_velocity",  # the rate loop's input (designer.flightlog.px4_match)
    "vehicle_rates_setpoint",  # the attitude loop's output (designer.flightlog.px4_match)
)
XZ_CHUNK = 1 << 20  # bytes of compressed input per decompression step

# ULog logging levels: ASCII '0' (emergency) .. '7' (debug); warning is '4'
LEVELS = {48: "emergency", 49: "alert", 50: "critical", 51: "error", 52: "warning",
          53: "notice", 54: "info", 55: "debug"}
WARNING = 52
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


class LogError(ValueError):
    """A file that cannot be read as a PX4 ULog; the message names the file."""


@dataclass(frozen=True)
class Message:
    """One logged text message."""

    t: float  # s from the log start
    level: str  # "warning", "error", ...
    severity: int  # ASCII level code, lower is worse (52 = warning)
    text: str


@dataclass
class FlightLog:
    """The topics of one log as ``{topic: {field: array, "t": seconds}}``."""

    path: Path
    name: str
    topics: dict[str, dict[str, np.ndarray]]
    messages: list[Message]
    duration: float  # s, header start to the last timestamp
    info: dict[str, str] = field(default_factory=dict)
    corrupt: bool = False  # cut or damaged (pyulog, or the .xz stream cut); read up to it
    damage: str = ""  # what was cut or damaged, for the message
    params: dict[str, float] = field(default_factory=dict)  # initial values, by name

    def topic(self, name: str) -> dict[str, np.ndarray] | None:
        """The fields of a topic, or None when the log has no sample of it."""
        return self.topics.get(name)


def log_name(path: Path) -> str:
    """The file name without ``.ulg`` / ``.ulg.xz``."""
    name = path.name
    for suffix in (".xz", ".ulg"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
    return name


def _decompress_xz(path: Path) -> tuple[bytes, bool]:
    """The decompressed bytes of an .xz file and whether its stream was cut short (then what
    was decompressed before the cut); LogError naming the file for damaged data."""
    dec = lzma.LZMADecompressor()
    parts = []
    with open(path, "rb") as fh:
        while not dec.eof:
            block = fh.read(XZ_CHUNK)
            if not block:
                break
            try:
                parts.append(dec.decompress(block))
            except lzma.LZMAError as exc:
                raise LogError(f"{path}: damaged .xz file ({exc}): not a readable "
                               "compressed ULog") from None
    return b"".join(parts), not dec.eof


def _open_bytes(path: Path) -> tuple[bytes, str]:
    """The log's bytes and, for an .xz stream cut short, what was cut ("" otherwise)."""
    if not path.exists():
        raise LogError(f"{path}: no such file")
    if not path.is_file():
        raise LogError(f"{path}: not a file")
    cut = ""
    try:
        if path.name.endswith(".xz"):
            data, short = _decompress_xz(path)
            if short:
                cut = f"the .xz stream is cut after {len(data)} decompressed bytes"
        else:
            data = path.read_bytes()
    except OSError as exc:
        raise LogError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if not data:
        raise LogError(f"{path}: {'a cut .xz file: nothing decompresses' if cut else 'empty file'}"
                       "; a ULog starts with the 16-byte header 'ULog'")
    return data, cut


def read_ulog(path: str | Path) -> FlightLog:
    """Parse one ULog (decompressing ``.xz`` on the fly); raises :class:`LogError`."""
    from pyulog import ULog
    from pyulog.core import ULogException

    path = Path(path)
    data, cut = _open_bytes(path)
    if not data.startswith(b"ULog\x01\x12\x35"):
        raise LogError(f"{path}: not a ULog file (the first bytes are not the ULog magic "
                       f"'ULog\\x01\\x12\\x35')")
    sink = io.StringIO()
    try:
        with contextlib.redirect_stdout(sink):  # pyulog prints corruption notices to stdout
            ulog = ULog(io.BytesIO(data), list(TOPICS))
    except (ULogException, ValueError, IndexError, KeyError, struct.error) as exc:
        raise LogError(f"{path}: not a readable ULog ({exc})") from None
    t0 = ulog.start_timestamp
    topics: dict[str, dict[str, np.ndarray]] = {}
    for d in ulog.data_list:
        if d.multi_id != 0 or d.name in topics:
            continue
        ts = np.asarray(d.data["timestamp"], dtype=np.int64)
        if ts.size == 0:
            continue
        fields = {k: np.asarray(v) for k, v in d.data.items() if k != "timestamp"}
        fields["t"] = (ts - t0) * 1e-6
        topics[d.name] = fields
    if not topics and not ulog.logged_messages:  # nothing to measure, however it ended
        if not ulog.message_formats:
            raise LogError(f"{path}: truncated ULog: a header but no message definitions "
                           f"({len(data)} bytes)")
        raise LogError(f"{path}: no sample of the topics designer reads (vehicle_status, "
                       "vehicle_attitude, ...) and no logged message: a ULog cut before its "
                       f"data, or not a flight log ({len(data)} bytes" + (f"; {cut})" if cut
                                                                          else ")"))
    msgs = list(ulog.logged_messages)
    for tagged in getattr(ulog, "logged_messages_tagged", {}).values():
        msgs.extend(tagged)
    messages = sorted(
        (Message((m.timestamp - t0) * 1e-6, LEVELS.get(m.log_level, str(m.log_level)),
                 m.log_level, _ANSI.sub("", m.message).strip()) for m in msgs),
        key=lambda m: m.t,
    )
    info = {k: str(v) for k, v in ulog.msg_info_dict.items()
            if k in ("ver_hw", "sys_name", "ver_sw", "sys_os_name")}
    params = {k: float(v) for k, v in ulog.initial_parameters.items()}
    damage = "; ".join(x for x in (cut, "pyulog found the ULog cut or corrupt"
                                   if ulog.file_corruption else "") if x)
    return FlightLog(path=path, name=log_name(path), topics=topics, messages=messages,
                     duration=max(0.0, (ulog.last_timestamp - t0) * 1e-6), info=info,
                     corrupt=bool(damage), damage=damage, params=params)

