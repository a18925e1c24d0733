"""``designer fly``: the paper's Section IV experiments flown in a running PX4 SITL over MAVLink.

Connects with pymavlink (default ``udpin:127.0.0.1:14540``, SITL's offboard port), checks the
expected controller (its ``<P>_EN`` parameter, its ``status`` through the MAVLink shell), sets
``SDLOG_PROFILE``'s high-rate bit, arms, takes off to 5 m and flies one experiment: the
offboard attitude set-points of ``stabilisation`` (IV.B, [20, -20, 15] deg, then a step to 0),
``tracking`` (IV.C, the yaw rate fed forward as ``body_yaw_rate``) or ``load`` (IV.D's 10 deg
steps; SIH has no payload, the 117 g load is left out), sent at ``--setpoint-rate`` with a
thrust that holds the altitude; or the ``mission`` (hover 15 s, 5 m north with a +90 deg yaw
turn, hover 10 s).  Then it lands and prints the ULog files of the flight (the logger's
``[logger] <file>`` message, the ``LOG_ENTRY`` list, new files of ``--log-dir``).  It never
builds or changes PX4's software (it sets ``SDLOG_PROFILE`` only); every wait is bounded, and
an error after arming lands the vehicle.  The experiments are :mod:`designer.sim.scenarios`'
built-ins (held by tests/test_fly.py).  docs/sih_vehicle.md: the vehicle and the flights.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from designer.fly_link import AUTO_SUB, DEFAULT_URL, PX4_MAIN, FlyError, Link, UsageError

EXPERIMENTS = ("stabilisation", "tracking", "load", "mission")
# the built-in modules' <P>_EN parameters (designer.codegen.px4.builtin_module_names(), held
# equal by tests/test_fly.py; this module stays light: `designer --help` imports it)
MODULE_PREFIXES = {"ctsm_att_control": "CTSM", "bssmc_att_control": "BSM",
                   "bssmc_sign_att_control": "BSS", "tc_att_control": "TCI",
                   "tc_explicit_att_control": "TCE", "anftsmc_att_control": "ANF",
                   "px4_cascade_att_control": "PXC"}
STOCK = "stock"  # PX4's own mc_att_control + mc_rate_control
FULL_RATE_BIT = 1 << 4  # SDLOG_PROFILE bit 4, "High rate" (logger/module.yaml)
TAKEOFF_ALT = 5.0  # m
MIN_RATE = 20.0  # Hz, the least set-point rate accepted
PRESTREAM = 1.0  # s of set-points before asking for offboard (PX4: COM_OF_LOSS_T)
LEAD = 2.0  # s at the experiment's initial attitude before its t = 0
SETTLE = 2.0  # s level after the experiment, before Hold
DEG = math.pi / 180.0
EARTH_RADIUS = 6371000.0  # m, for the 5 m reposition


# ----------------------------------------------------------------------------- experiments


@dataclass(frozen=True)
class Experiment:
    """An attitude set-point profile (the simulator's scenario without plant and load)."""

    name: str
    description: str
    duration: float  # s
    initial: tuple[float, float, float] = (0.0, 0.0, 0.0)  # rad, held before t = 0
    steps: tuple[tuple[float, int, float], ...] = ()  # (time s, axis, absolute value rad)
    sinusoids: tuple[tuple[int, float, float, float], ...] = ()  # (axis, amp rad, Hz, phase)
    note: str = ""

    def target(self, t: float) -> tuple[tuple[float, float, float], float | None]:
        """(roll, pitch, yaw) set-point in rad at time ``t`` (yaw relative to the start
        heading; before 0 the initial attitude), and the yaw rate fed forward (rad/s, None
        where the yaw has no sinusoid)."""
        if t < 0.0:
            return self.initial, self._yaw_rate(0.0)
        eta = [0.0, 0.0, 0.0]
        for time_s, axis, value in sorted(self.steps):
            if t >= time_s - 1e-12:
                eta[axis] = value
        for axis, amp, freq, phase in self.sinusoids:
            eta[axis] += amp * math.sin(2.0 * math.pi * freq * t + phase)
        return (eta[0], eta[1], eta[2]), self._yaw_rate(t)

    def _yaw_rate(self, t: float) -> float | None:
        yaw = [(a, f, p) for axis, a, f, p in self.sinusoids if axis == 2]
        if not yaw:
            return None
        return sum(a * 2.0 * math.pi * f * math.cos(2.0 * math.pi * f * t + p) for a, f, p in yaw)


def experiments() -> dict[str, Experiment]:
    """The offboard experiments of Section IV (the simulator's stabilisation, tracking, load)."""
    f = 0.05  # Hz: 0.1 pi rad/s
    steps = []
    for axis in range(3):
        t0 = 5.0 + 10.0 * axis
        steps += [(t0, axis, 10 * DEG), (t0 + 5.0, axis, 0.0)]
    return {
        "stabilisation": Experiment(
            "stabilisation", "from [20, -20, 15] deg to [0, 0, 0] (raw step)", 10.0,
            (20 * DEG, -20 * DEG, 15 * DEG)),
        "tracking": Experiment(
            "tracking", "[-10 sin(0.1 pi t), 10 sin(0.1 pi t), 15 cos(0.1 pi t)] deg", 40.0,
            (0.0, 0.0, 15 * DEG),
            sinusoids=((0, -10 * DEG, f, 0.0), (1, 10 * DEG, f, 0.0),
                       (2, 15 * DEG, f, math.pi / 2))),
        "load": Experiment(
            "load", "raw 10 deg steps: roll 5-10 s, pitch 15-20 s, yaw 25-30 s", 35.0,
            steps=tuple(steps),
            note="SIH models no payload: the 117 g load of Section IV.D is left out, only its "
                 "set-point steps are flown"),
    }


def euler_to_quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of the ZYX Euler angles (PX4's ``Quatf(Eulerf(roll, pitch, yaw))``)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


_LOG_PREFIX = re.compile(r"^(?:(?:INFO|WARN|ERROR|DEBUG|PANIC)\s+\[[^\]]*\]\s*)?")


def status_lines(out: str) -> list[str]:
    """The lines of a shell answer without PX4's ``INFO  [module] `` log prefix (a module's
    ``status`` prints through PX4_INFO, so every line has it)."""
    return [_LOG_PREFIX.sub("", ln.strip(), count=1) for ln in out.splitlines()]


def module_state(out: str) -> str | None:
    """The word after ``state:`` in a generated module's ``status`` (``active``,
    ``inactive``, ...), None without a state line."""
    for ln in status_lines(out):
        m = re.match(r"state:\s*([A-Za-z_]+)", ln)
        if m:
            return m.group(1)
    return None


def wrap(angle: float) -> float:
    """The angle in [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


# ----------------------------------------------------------------------------- the flight


@dataclass
class Options:
    url: str = DEFAULT_URL
    experiment: str = "stabilisation"
    module: str = "ctsm_att_control"
    en_param: str | None = None
    timeout: float = 10.0
    rate: float = 50.0
    time_scale: float = 1.0
    params_file: str | None = None
    log_dir: str | None = None


def read_params_file(path: str) -> dict[str, float | int]:
    """{name: value} of a QGroundControl parameter file (``designer generate``'s
    ``sih/<module>.params``); UsageError naming the line of a malformed one."""
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise UsageError(f"--params {path}: {exc.strerror or exc}") from None
    out: dict[str, float | int] = {}
    for n, line in enumerate(lines, 1):
        if not line.strip() or line.startswith("#"):
            continue
        cols = line.split("\t")
        try:
            if len(cols) != 5 or cols[4] not in ("6", "9"):
                raise ValueError
            out[cols[2]] = int(cols[3]) if cols[4] == "6" else float(cols[3])
        except ValueError:
            raise UsageError(f"--params {path}:{n}: not a QGroundControl parameter line "
                             "(vehicle-id, component-id, name, value, type 6 or 9, tab "
                             "separated)") from None
    return out


class Flight:
    """One experiment flown through a :class:`Link`."""

    def __init__(self, link: Link, opts: Options):
        self.link, self.o, self.say = link, opts, link.say
        self.m = link.mavlink
        self.hover = 0.5
        self.sp = ((0.0, 0.0, 0.0), None)  # (roll, pitch, yaw absolute), yaw rate
        self.z0 = 0.0  # m, NED z the thrust holds during the offboard experiments
        self.z_int = 0.0
        self.sp_times: list[float] = []
        self.started = time.time()
        self.shell_logs: list[str] = []  # the logger's files named by `logger status`

    def logger_file(self) -> None:
        """Note the file the logger writes, from ``logger status`` (the ``[logger] <file>``
        message is sent when the file opens: at PX4's boot in SITL, before we listen)."""
        out = self.link.shell("logger status")
        for ln in status_lines(out or ""):
            if ln.startswith("Log file:"):
                name = ln[len("Log file:"):].strip()
                if name and name not in self.shell_logs:
                    self.shell_logs.append(name)

    def hold(self, seconds: float) -> None:
        self.link.spin(lambda: False, seconds * self.o.time_scale)

    # -- before arming
    def preflight(self) -> None:
        link, o = self.link, self.o
        if o.module == STOCK:
            self._check_shell("mc_rate_control status", stock=True)
        else:
            en = o.en_param or f"{MODULE_PREFIXES[o.module]}_EN"
            value = link.param(en)
            if value != 1:
                raise FlyError(f"{en} = {value}: {o.module} is disabled; `param set {en} 1`")
            self.say(f"fly: {en} = 1")
            self._check_shell(f"{o.module} status", stock=False)
        profile = int(link.param("SDLOG_PROFILE"))
        if profile & FULL_RATE_BIT:
            self.say(f"fly: SDLOG_PROFILE = {profile} (high-rate bit set)")
        else:
            link.set_param("SDLOG_PROFILE", profile | FULL_RATE_BIT)
            self.say(f"fly: WARNING SDLOG_PROFILE was {profile}, set to "
                     f"{profile | FULL_RATE_BIT}; the logger reads it when it starts, so this "
                     f"flight's log keeps the old rates: restart PX4 (or start it with "
                     f"PX4_PARAM_SDLOG_PROFILE={profile | FULL_RATE_BIT}) for a full-rate log")
        try:
            self.hover = float(link.param("MPC_THR_HOVER"))
        except FlyError as exc:
            self.say(f"fly: {exc}; hover thrust 0.5 assumed")
        if o.params_file:
            self._compare_params(read_params_file(o.params_file))
        self.logger_file()

    def _check_shell(self, command: str, stock: bool) -> None:
        out = self.link.shell(command)
        if out is None:
            self.say(f"fly: no answer from PX4's MAVLink shell: `{command}` not read")
            return
        if "not running" in out:
            what = "PX4's mc_rate_control" if stock else self.o.module
            raise FlyError(f"{what} is not running (`{command}`: not running)")
        if not stock:
            lines = status_lines(out)
            geometry = [ln for ln in lines if ln.startswith("allocator geometry")]
            if geometry and "differ" in geometry[0]:
                self.say(f"fly: WARNING {geometry[0]}: CA_ROTOR* are not the design's (use "
                         "the generated sih/airframe lines)")
            if module_state(out) is None:
                raise FlyError(f"`{command}` printed no state line: is {self.o.module} a "
                               f"designer module? It said: {out.strip()[:200]}")
        self.say(f"fly: `{command}`: running")

    def _compare_params(self, want: dict[str, float | int]) -> None:
        bad = []
        for name, value in want.items():
            got = self.link.param(name)
            same = got == value if isinstance(value, int) else \
                math.isclose(float(got), value, rel_tol=1e-6, abs_tol=1e-9)
            if not same:
                bad.append(f"{name} = {got:g} (file {value:g})")
        if bad:
            raise FlyError(f"the vehicle is not the one of {self.o.params_file}: "
                           + ", ".join(bad) + "; use the generated sih/airframe lines")
        self.say(f"fly: {len(want)} parameters equal {self.o.params_file}")

    # -- flying
    def run(self) -> list[str]:
        link = self.link
        self.preflight()
        before = link.log_list()
        m = self.m
        for msg_id, hz in ((m.MAVLINK_MSG_ID_ATTITUDE, 50),
                           (m.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 30),
                           (m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 10)):
            try:
                link.command(self.m.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz,
                             what=f"message interval of {msg_id}")
            except FlyError as exc:
                self.say(f"fly: {exc} (the stream's default rate is used)")
        link.wait(lambda: link.s.glob is not None and link.s.local is not None
                  and link.s.attitude is not None, self.o.timeout, "position and attitude")
        try:
            self.takeoff()
            if self.o.experiment == "mission":
                self.mission()
            else:
                self.attitude_experiment(experiments()[self.o.experiment])
            self.land()
        except BaseException:
            if link.armed():
                self._emergency_land()
            raise
        self.hold(SETTLE)
        self.logger_file()
        return self.ulogs(before)

    def takeoff(self) -> None:
        link, m = self.link, self.m
        link.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1, what="arm")
        link.wait(link.armed, self.o.timeout, "armed (heartbeat)")
        self.say("fly: armed")
        alt = link.s.glob.alt / 1000.0 + TAKEOFF_ALT
        z_top = link.s.local.z - TAKEOFF_ALT
        link.command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt,
                     what="takeoff")
        link.wait(lambda: link.s.local.z <= z_top + 0.5 and link.mode()
                  == (PX4_MAIN["AUTO"], AUTO_SUB["LOITER"]), max(self.o.timeout, 60.0),
                  f"takeoff to {TAKEOFF_ALT:g} m and Hold")
        self.say(f"fly: airborne, {z_top + TAKEOFF_ALT - link.s.local.z:.1f} m above the "
                 "take-off point")
        if self.o.module != STOCK:
            out = link.shell(f"{self.o.module} status")
            if out is not None and module_state(out) != "active":
                raise FlyError(f"{self.o.module} is not the controller flying: its status "
                               f"says {out.strip()[:200]!r}")

    def _setpoint(self) -> None:
        (roll, pitch, yaw), yaw_rate = self.sp
        local = self.link.s.local
        thrust = self.hover / max(math.cos(roll) * math.cos(pitch), 0.5)
        if local is not None:  # NED: below the target (z > z0) or sinking (vz > 0) -> more
            err = local.z - self.z0
            self.z_int = min(max(self.z_int + err * self.link.stream_period, -5.0), 5.0)
            thrust += 0.08 * err + 0.08 * local.vz + 0.02 * self.z_int
        thrust = min(max(thrust, 0.05), 0.95)
        mask = self.m.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE | \
            self.m.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
        if yaw_rate is None:
            mask |= self.m.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
        boot_ms = int(time.monotonic() * 1000) & 0xFFFFFFFF
        self.link.conn.mav.set_attitude_target_send(
            boot_ms, *self.link.target, mask, euler_to_quat(roll, pitch, yaw), 0.0, 0.0,
            yaw_rate or 0.0, thrust)
        self.sp_times.append(time.monotonic())

    def attitude_experiment(self, exp: Experiment) -> None:
        link, scale = self.link, self.o.time_scale
        self.hold(5.0)
        yaw0 = link.s.attitude.yaw
        self.say(f"fly: {exp.name}: {exp.description}, yaw relative to {yaw0 / DEG:.1f} deg")
        if exp.note:
            self.say(f"fly: {exp.note}")
        self.sp, self.z0 = ((0.0, 0.0, yaw0), None), link.s.local.z  # the altitude held
        link.stream, link.stream_period = self._setpoint, 1.0 / self.o.rate
        link._next_sp = time.monotonic()
        link.spin(lambda: False, PRESTREAM)
        link.set_mode("OFFBOARD")
        t0 = time.monotonic() + LEAD * scale

        def step() -> bool:
            if link.mode() != (PX4_MAIN["OFFBOARD"], 0):
                raise FlyError(f"PX4 left offboard mode during {exp.name} (now "
                               f"{link.mode_name()}){link._recent()}")
            t = (time.monotonic() - t0) / scale
            (r, p, y), rate = exp.target(t)
            self.sp = ((r, p, wrap(yaw0 + y)), None if rate is None else rate / scale)
            return t >= exp.duration

        link.wait(step, (LEAD + exp.duration) * scale + self.o.timeout, exp.name)
        self.sp = ((0.0, 0.0, yaw0), None)
        self.hold(SETTLE)
        link.set_mode("AUTO", "LOITER")
        link.stream = None
        self.say(f"fly: {exp.name} flown, {len(self.sp_times)} set-points")

    def mission(self) -> None:
        link, m = self.link, self.m
        self.hold(15.0)
        g, yaw0 = link.s.glob, link.s.attitude.yaw
        x0 = link.s.local.x
        lat = g.lat + round(5.0 / EARTH_RADIUS / DEG * 1e7)
        yaw = wrap(yaw0 + math.pi / 2)  # radians: PX4 main reads param 4 so (docs/px4.md)
        self.say(f"fly: 5 m north, yaw {yaw0 / DEG:.1f} -> {yaw / DEG:.1f} deg")
        # PX4 takes COMMAND_INT in MAV_FRAME_GLOBAL_INT only (else UNSUPPORTED_MAV_FRAME); z AMSL
        link.command_int(m.MAV_CMD_DO_REPOSITION, m.MAV_FRAME_GLOBAL_INT,
                         (-1.0, m.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0.0, yaw),
                         lat, g.lon, g.alt / 1000.0, what="reposition")
        link.wait(lambda: abs(link.s.local.x - x0 - 5.0) < 0.3
                  and abs(wrap(link.s.attitude.yaw - yaw)) < 5 * DEG,
                  max(self.o.timeout, 30.0), "the 5 m move and the yaw turn")
        self.hold(10.0)

    def land(self) -> None:
        link = self.link
        link.command(self.m.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan,
                     what="land")
        self.say("fly: landing")
        link.wait(lambda: not link.armed(), max(self.o.timeout, 90.0), "landing and disarm")
        self.say("fly: landed and disarmed")

    def _emergency_land(self) -> None:
        self.link.stream = None
        try:
            self.link.command(self.m.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan,
                              math.nan, what="land after the error")
            self.say("fly: landing after the error")
        except FlyError as exc:
            self.say(f"fly: could not command a landing: {exc}")

    def ulogs(self, before: dict[int, tuple[int, int]] | None) -> list[str]:
        """The names of the ULog files this flight produced, as far as PX4 tells them (a name
        the logger gave, relative to PX4's rootfs, as the file of ``--log-dir`` it is)."""
        named = [(n, "logger") for n in self.link.s.ulogs]
        named += [(n, "logger status") for n in self.shell_logs if n not in self.link.s.ulogs]
        shown: set[Path] = set()
        out = []
        for name, source in named:
            path = self._in_log_dir(name)
            if path is not None:
                shown.add(path)
            out.append(f"{path or name} ({source})")
        after = self.link.log_list()
        if after is not None:
            for i, (t_utc, size) in sorted(after.items()):
                # new, or written during the flight (SITL logs from boot until disarm)
                if t_utc >= self.started - 60 if before is None else \
                        before.get(i) != (t_utc, size):
                    stamp = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(t_utc))
                    out.append(f"log id {i}: {stamp} UTC, {size / 1e6:.1f} MB (LOG_ENTRY)")
        if self.o.log_dir:
            for p in sorted(Path(self.o.log_dir).rglob("*.ulg")):
                if p.stat().st_mtime >= self.started and p not in shown:
                    out.append(str(p))
        return out

    def _in_log_dir(self, name: str) -> Path | None:
        """``--log-dir``'s file for the logger's ``./log/<day>/<file>.ulg``, if it is there."""
        parts = Path(name).parts
        if not self.o.log_dir or "log" not in parts:
            return None
        path = Path(self.o.log_dir).joinpath(*parts[parts.index("log") + 1:])
        return path if path.is_file() else None


def fly(opts: Options, say: Callable[[str], None] = print) -> list[str]:
    """Fly ``opts.experiment``; the ULog names.  FlyError (UsageError for bad options)."""
    if opts.experiment not in EXPERIMENTS:
        raise UsageError(f"--experiment {opts.experiment!r}: one of {', '.join(EXPERIMENTS)}")
    if opts.module != STOCK and opts.en_param is None and opts.module not in MODULE_PREFIXES:
        raise UsageError(f"--module {opts.module}: not a built-in law's module; name its "
                         "enable parameter with --en-param <PREFIX>_EN (or --module stock)")
    if not opts.rate >= MIN_RATE:
        raise UsageError(f"--setpoint-rate {opts.rate:g}: must be >= {MIN_RATE:g} Hz")
    if opts.params_file:
        read_params_file(opts.params_file)  # a bad file fails before connecting
    link = Link(opts.url, opts.timeout, say)
    try:
        link.connect()
        return Flight(link, opts).run()
    finally:
        link.close()


# ----------------------------------------------------------------------------- CLI


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a number > 0") from None
    if not 0 < value < math.inf:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number > 0")
    return value


def add_parser(sub) -> argparse.ArgumentParser:
    """``designer fly``'s sub-parser (the caller binds its function with set_defaults)."""
    s = sub.add_parser(
        "fly", help="fly the paper's experiments in a running PX4 SITL over MAVLink",
        description="Drive a running PX4 SITL over MAVLink: check the controller module, set "
        "the full-rate logging profile, arm, take off to 5 m, fly one experiment, land, and "
        "print the ULog files. Never builds or changes PX4's software. docs/sih_vehicle.md "
        "gives the vehicle, docs/px4.md the module.")
    s.add_argument("--connect", default=DEFAULT_URL, metavar="URL",
                   help=f"pymavlink connection (udpin:HOST:PORT listens, udpout:HOST:PORT, "
                   f"tcp:HOST:PORT, or udp://[HOST]:PORT); default {DEFAULT_URL}, PX4 SITL's "
                   "offboard port")
    s.add_argument("--experiment", choices=EXPERIMENTS, default="stabilisation",
                   help="stabilisation, tracking, load (offboard attitude set-points, Section "
                   "IV) or mission (takeoff, hover, 5 m with +90 deg yaw, land); default "
                   "stabilisation")
    s.add_argument("--module", default="ctsm_att_control", metavar="NAME",
                   help="the controller module expected to fly (checked by <PREFIX>_EN and its "
                   "status), or 'stock' for PX4's mc_att_control + mc_rate_control; default "
                   "ctsm_att_control")
    s.add_argument("--en-param", metavar="NAME",
                   help="the module's enable parameter when it is not a built-in law's")
    s.add_argument("--timeout", type=_positive, default=10.0, metavar="S",
                   help="longest wait for any answer (heartbeat, acknowledgement, parameter, "
                   "mode change; default 10 s); takeoff and landing get at least 60 and 90 s")
    s.add_argument("--setpoint-rate", type=_positive, default=50.0, metavar="HZ",
                   help=f"SET_ATTITUDE_TARGET rate (>= {MIN_RATE:g} Hz; default 50)")
    s.add_argument("--params", metavar="FILE",
                   help="a QGroundControl parameter file (designer generate's "
                   "sih/<module>.params): refuse to fly unless the vehicle has these values")
    s.add_argument("--log-dir", metavar="DIR",
                   help="PX4's log folder (e.g. build/px4_sitl_default/rootfs/log): also name "
                   "the .ulg files written there during the flight")
    s.add_argument("--time-scale", type=_positive, default=1.0, metavar="F",
                   help="multiply every hold and the experiment's time axis by F (tests, dry "
                   "runs; default 1, the paper's timing)")
    return s


def main_fly(args: argparse.Namespace) -> int:
    """``designer fly``: 0 flown, 1 the flight failed or PX4 did not answer, 2 bad options."""
    opts = Options(url=args.connect, experiment=args.experiment, module=args.module,
                   en_param=args.en_param, timeout=args.timeout, rate=args.setpoint_rate,
                   time_scale=args.time_scale, params_file=args.params, log_dir=args.log_dir)

    def say(text: str) -> None:
        print(text, flush=True)

    try:
        names = fly(opts, say)
    except UsageError as exc:
        print(f"designer fly: {exc}", file=sys.stderr)
        return 2
    except FlyError as exc:
        print(f"designer fly: {exc}", file=sys.stderr)
        return 1
    if names:
        say("fly: ULog files of this flight:")
        for name in names:
            say(f"  {name}")
    else:
        say("fly: no ULog file was announced or listed (give PX4's log folder with --log-dir)")
    return 0
