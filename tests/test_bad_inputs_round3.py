"""The bad-input corpus, round 3 (issue 22): what came since the first corpus refuses bad
input as the old commands do — `tune`'s outputs and `--scheduler`, `designer log` on cut,
damaged or slowly logged flights, the scenario files' keys, and the help and table texts.

As in tests/test_bad_inputs.py, the CLI runs in-process in a temporary working directory
whose listing (paths and content hashes) is compared before and after each refusal: exit 2,
the key or file named, no traceback, nothing written or changed.  Loopback addresses only.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import lzma
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from test_bad_inputs import Case, design_text, run_case, scenario_text

import designer.sim.montecarlo as montecarlo
import designer.tune as tune
from designer.cli import check_table, main, terminal_width
from designer.cli_parser import CHECK_ROWS, SCENARIOS
from designer.design import AXES, default_design
from designer.flightlog import LogError, compute_metrics, read_ulog
from designer.flightlog.metrics import flight_phases, smooth
from designer.flightlog.reading import FlightLog
from designer.flightlog.report import format_table, report_text
from designer.sim.montecarlo import MonteCarloSpec, run_montecarlo
from designer.sim.run import run_simulation
from designer.sim.scenarios import BUILTIN
from designer.sim.simulate import Unstable
from designer.tune_report import MARKER

ULOG = Path(__file__).resolve().parents[2] / "shared" / "data" / "ulog"
EVENTS, SMALL, STOCK = (ULOG / "sample_px4_events.ulg", ULOG / "sample_log_small.ulg",
                        ULOG / "sih_stock.ulg.xz")
shared = pytest.mark.skipif(not ULOG.is_dir(), reason=f"shared flight logs absent: {ULOG} "
                            "(../shared from the repository)")
D = default_design()


def S(body: str) -> dict[str, str]:  # noqa: N802 - a scenario file named s.toml
    return {"s.toml": scenario_text(body)}


def _mkdir(name: str):
    return lambda t, _m: (t / name).mkdir()


def _damaged(blob: bytes) -> bytes:
    """``blob`` with its middle byte flipped."""
    k = len(blob) // 2
    return blob[:k] + bytes([blob[k] ^ 0xFF]) + blob[k + 1:]


STEP = '[[scenario.step]]\naxis = "roll"\n'
SIN = '[[scenario.sinusoid]]\naxis = "roll"\n'
DIST = "[[scenario.disturbance]]\n"
SIM = ["simulate", "--scenario", "s.toml", "--controllers", "ctsmbaadc", "--plant", "euler",
       "--no-plots", "-q", "--out", "sim"]
TUNE = ["tune", "--workers", "1", "--budget", "2", "-q", "--out", "t"]

CASES: list[Case] = [
    # ---- plausibility at load, from the one parameter table (item 4)
    Case("load-gyro-max-1e300", ["check", "d.toml"], 2,
         ["d.toml: loop.gyro_max = 1e+300", "must be <= 200", "GYRO_MAX"],
         {"d.toml": design_text(("gyro_max = 34.9", "gyro_max = 1e300"))}),
    Case("load-inertia-above-range", ["generate", "d.toml", "-o", "out"], 2,
         ["vehicle.inertia[2] = 50.0", "must be <= 10", "JZZ"],
         {"d.toml": design_text(("inertia = [0.0232, 0.0249, 0.0342]",
                                 "inertia = [0.0232, 0.0249, 50.0]"))}),
    Case("load-stale-timeout-1e300", ["check", "d.toml"], 2,
         ["loop.stale_timeout = 1e+300", "must be <= 10 s", "STALE_TMO"],
         {"d.toml": design_text(("stale_timeout = 0.1", "stale_timeout = 1e300"))}),
    Case("load-arm-1e308", ["check", "d.toml"], 2,
         ["vehicle.arm_length = 1e+308", "must be <= 10 m"],
         {"d.toml": design_text(("arm_length = 0.225", "arm_length = 1e308"))}),
    Case("load-yaw-coefficient-1e308", ["simulate", "d.toml", "--out", "sim"], 2,
         ["vehicle.yaw_moment_coefficient = 1e+308", "must be <= 1 m"],
         {"d.toml": design_text(("yaw_moment_coefficient = 0.016",
                                 "yaw_moment_coefficient = 1e308"))}),
    Case("load-dt-min-above-dt-max", ["check", "d.toml"], 2,
         ["loop.dt_min = 0.03", "must be <= loop.dt_max = 0.02"],
         {"d.toml": design_text(("dt_min = 0.0005", "dt_min = 0.03"))}),
    # ---- tune: its outputs, checked before the search (item 1)
    Case("tune-o-start-design", ["tune", "d.toml", *TUNE[1:], "-o", "d.toml"], 2,
         ["-o d.toml", "is the start design"], {"d.toml": design_text()}),
    Case("tune-o-start-design-spelled", ["tune", "d.toml", *TUNE[1:], "-o", "sub/../d.toml"], 2,
         ["is the start design"], {"d.toml": design_text()}, _mkdir("sub")),
    Case("tune-o-tuned-start", ["tune", "t.toml", *TUNE[1:], "-o", "t.toml"], 2,
         ["is the start design"], {"t.toml": f"{MARKER} on 2026-01-01\n" + design_text()}),
    Case("tune-o-foreign-file", [*TUNE, "-o", "mine.toml"], 2,
         ["-o mine.toml", "not written by designer tune", MARKER], {"mine.toml": "x = 1\n"}),
    Case("tune-o-foreign-default", TUNE, 2, ["t/tuned.toml", "not written by designer tune"],
         setup=lambda t, _m: ((t / "t").mkdir(), (t / "t" / "tuned.toml").write_text("mine"))),
    Case("tune-o-directory", [*TUNE, "-o", "sub"], 2, ["-o sub", "is a directory",
                                                       "sub/tuned.toml"], setup=_mkdir("sub")),
    Case("tune-o-default-is-dir", TUNE, 2, ["t/tuned.toml is a directory"],
         setup=lambda t, _m: (t / "t" / "tuned.toml").mkdir(parents=True)),
    Case("tune-o-empty", [*TUNE, "-o", ""], 2, ["-o: empty path"]),
    Case("tune-o-proc", [*TUNE, "-o", "/proc/designer-x.toml"], 2,
         ["/proc/designer-x.toml", "cannot write"]),
    Case("tune-o-sys", [*TUNE, "-o", "/sys/designer-x.toml"], 2,
         ["/sys/designer-x.toml", "cannot write"]),
    Case("tune-o-missing-parent", [*TUNE, "-o", "no/such/t.toml"], 2,
         ["no/such/t.toml: cannot write: no/such does not exist (create it first)"]),
    Case("tune-o-under-file", [*TUNE, "-o", "f/t.toml"], 2, ["f/t.toml", "is not a directory"],
         {"f": "x"}),
    Case("tune-out-proc", ["tune", "--workers", "1", "--out", "/proc/designer-x"], 2,
         ["/proc/designer-x", "cannot write"]),
    Case("tune-out-is-file", ["tune", "--workers", "1", "--out", "f"], 2,
         ["--out f", "exists and is not a directory"], {"f": "x"}),
    # ---- --scheduler's form (item 2; the peers are below)
    Case("tune-scheduler-not-url", [*TUNE, "--scheduler", "not a url"], 2,
         ["--scheduler 'not a url'", "HOST:PORT"]),
    Case("tune-scheduler-http", [*TUNE, "--scheduler", "http://127.0.0.1:8786"], 2,
         ["'http://127.0.0.1:8786'", "tcp://", "dashboard"]),
    Case("tune-scheduler-port-range", [*TUNE, "--scheduler", "tcp://127.0.0.1:99999"], 2,
         ["tcp://127.0.0.1:99999", "1-65535"]),
    Case("tune-scheduler-empty", [*TUNE, "--scheduler", ""], 2, ["--scheduler ''"]),
    Case("simulate-scheduler-not-url", [*SIM, "--montecarlo", "2", "--scheduler", "not a url"],
         2, ["--scheduler 'not a url'", "HOST:PORT"], S("duration = 1.0\n")),
    Case("simulate-scheduler-without-montecarlo", [*SIM, "--scheduler", "tcp://127.0.0.1:9"],
         2, ["--scheduler", "--montecarlo N"], S("duration = 1.0\n")),
    # ---- scenario files (item 6)
    Case("step-after-end", SIM, 2, ["s.toml", "scenario.step[0].time = 5", "[0, 2] s"],
         S(f"duration = 2.0\n{STEP}time = 5.0\nvalue = 10.0\n")),
    Case("step-before-start", SIM, 2, ["scenario.step[0].time = -1", "[0, 2]"],
         S(f"duration = 2.0\n{STEP}time = -1.0\nvalue = 10.0\n")),
    Case("step-value-1e300", SIM, 2, ["scenario.step[0].value = 1e+300", "[-180, 180] deg"],
         S(f"duration = 2.0\n{STEP}time = 1.0\nvalue = 1e300\n")),
    Case("disturbance-after-end", SIM, 2, ["scenario.disturbance[0].start = 3", "[0, 2]"],
         S(f"duration = 2.0\n{DIST}start = 3.0\ntorque = [0.1, 0.0, 0.0]\n")),
    Case("disturbance-stop-before-start", SIM, 2,
         ["scenario.disturbance[0].stop = 0.5", "must be >= its start (1 s)"],
         S(f"duration = 2.0\n{DIST}start = 1.0\nstop = 0.5\ntorque = [0.1, 0.0, 0.0]\n")),
    Case("disturbance-torque-1e9", SIM, 2, ["scenario.disturbance[0].torque[0] = 1e+09",
                                            "[-100, 100] N m"],
         S(f"duration = 2.0\n{DIST}start = 0.0\ntorque = [1e9, 0.0, 0.0]\n")),
    Case("sinusoid-above-nyquist", SIM, 2, ["scenario.sinusoid[0].frequency = 250",
                                            "Nyquist", "200 Hz"],
         S(f"duration = 2.0\n{SIN}amplitude = 0.01\nfrequency = 250.0\n")),
    Case("sinusoid-at-nyquist", SIM, 2, ["scenario.sinusoid[0].frequency = 200", "Nyquist"],
         S(f"duration = 2.0\n{SIN}amplitude = 0.01\nfrequency = 200.0\n")),
    Case("sinusoid-negative-frequency", SIM, 2, ["scenario.sinusoid[0].frequency = -1", ">= 0"],
         S(f"duration = 2.0\n{SIN}amplitude = 5.0\nfrequency = -1.0\n")),
    Case("sinusoid-amplitude-1e6", SIM, 2, ["scenario.sinusoid[0].amplitude = 1e+06"],
         S(f"duration = 2.0\n{SIN}amplitude = 1e6\nfrequency = 0.1\n")),
    Case("sinusoid-offset-720", SIM, 2, ["scenario.sinusoid[0].offset = 720"],
         S(f"duration = 2.0\n{SIN}amplitude = 1.0\nfrequency = 0.1\noffset = 720.0\n")),
    Case("sinusoid-rate-beyond-divergence", SIM, 2, ["scenario.sinusoid[0]", "35 rad/s"],
         S(f"duration = 2.0\n{SIN}amplitude = 90.0\nfrequency = 10.0\n")),
    Case("initial-roll-1000", SIM, 2, ["scenario.initial_attitude[0] = 1000"],
         S("duration = 2.0\ninitial_attitude = [1000.0, 0.0, 0.0]\n")),
    Case("load-mass-1e6", SIM, 2, ["scenario.load.mass = 1e+06", "[0, 100] kg"],
         S("duration = 2.0\n[scenario.load]\nmass = 1e6\nposition = [0.0, 0.2, 0.0]\n")),
    Case("load-position-1km", SIM, 2, ["scenario.load.position[1] = 1000", "[-10, 10] m"],
         S("duration = 2.0\n[scenario.load]\nmass = 0.1\nposition = [0.0, 1000.0, 0.0]\n")),
    Case("tune-scenario-above-nyquist", ["tune", "--workers", "1", "--scenario", "s.toml"], 2,
         ["s.toml", "scenario.sinusoid[0].frequency = 300", "Nyquist"],
         S(f"duration = 2.0\n{SIN}amplitude = 0.01\nfrequency = 300.0\n")),
    Case("tune-scenario-step-after-end", ["tune", "--workers", "1", "--scenario", "s.toml"], 2,
         ["scenario.step[0].time = 9"], S(f"duration = 2.0\n{STEP}time = 9.0\nvalue = 1.0\n")),
    Case("scenario-name-unicode", SIM, 2, ["scenario.name = 'é'"],
         {"s.toml": '[scenario]\nname = "é"\nduration = 2.0\n'}),
    Case("scenario-axis-unicode", SIM, 2, ["scenario.step[0].axis = 'rôll'"],
         S('duration = 2.0\n[[scenario.step]]\naxis = "rôll"\ntime = 1.0\nvalue = 1.0\n')),
    # ---- verify, log (items 3, 8)
    Case("verify-a-file", ["verify", "f.txt"], 2, ["f.txt: not a directory"], {"f.txt": "x"}),
    Case("log-xz-damaged", ["log", "x.ulg.xz"], 2, ["x.ulg.xz", "damaged .xz"],
         {"x.ulg.xz": _damaged(lzma.compress(b"ULog\x01\x12\x35" + bytes(range(256)) * 400))}),
    Case("log-xz-nothing-decompresses", ["log", "x.ulg.xz"], 2, ["x.ulg.xz", "cut .xz"],
         {"x.ulg.xz": lzma.compress(b"ULog" * 1000)[:20]}),
    Case("log-unicode-name", ["log", "vol_ñ.ulg"], 2, ["vol_ñ.ulg: no such file"]),
]


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case: Case, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                   capsys: pytest.CaptureFixture[str]) -> None:
    run_case(case, tmp_path, monkeypatch, capsys)


def test_corpus_size() -> None:
    """At least 40 cases across the classes, and the README states how many."""
    assert len(CASES) >= 40
    readme = (Path(__file__).parents[1] / "README.md").read_text(encoding="utf-8")
    assert f"{len(CASES)} more for" in readme


# ----------------------------------------------------------------------------- tune -o


def _quick_evaluate(design, spec):  # noqa: ANN001 - the search's mechanics, not its numbers
    k1 = design.controller.k1

    def st(v: float) -> dict:
        return {"p50": v, "p95": v, "max": v, "worst_flight": 0}

    mc = {s: {m: {a: st(f(k)) for a, k in zip(AXES, k1, strict=True)}
              for m, f in (("ise", lambda k: 1.0 / k), ("iadu_applied", lambda k: k),
                           ("iadu", lambda k: k), ("max_error_deg", lambda k: 1.0))}
          for s in spec.scenarios}
    return {"rejected": None, "checks": [], "mc": mc, "cycles_by_seed": [[None] * 3],
            "cycles": [None] * 3, "seconds": 0.0}


def test_tune_replaces_its_own_file_and_writes_the_marker(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch,
                                                          capsys) -> None:
    """A file tune wrote (its first line MARKER) is replaced by the next run; init's and tune's
    refusal of a missing folder read the same."""
    monkeypatch.setattr(tune, "evaluate", _quick_evaluate)
    monkeypatch.chdir(tmp_path)
    for _ in range(2):
        assert main([*TUNE, "--hover-seeds", "1", "-o", "t.toml"]) == 0
        assert (tmp_path / "t.toml").read_text().startswith(MARKER + " on ")
    assert main([*TUNE, "-o", "t/t.toml"]) == 0  # inside its own --out folder too
    capsys.readouterr()
    assert main(["init", "no/such/d.toml"]) == 2
    init_err = capsys.readouterr().err
    assert main([*TUNE, "-o", "no/such/d.toml"]) == 2
    assert capsys.readouterr().err == init_err
    assert not (tmp_path / "no").exists()


# ----------------------------------------------------------------------------- --scheduler


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def peer(request) -> Iterator[int]:  # noqa: ANN001
    """A TCP server on loopback that is not a Dask scheduler: it answers every connection with
    garbage (``garbage``: 8 bytes announcing 2^64 - 1 bytes, then text) or says nothing
    (``silent``); yields its port."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen()
    srv.settimeout(0.2)
    stop = threading.Event()
    held: list[socket.socket] = []

    def serve() -> None:
        while not stop.is_set():
            try:
                conn, _ = srv.accept()
            except OSError:
                continue
            if request.param == "garbage":
                conn.sendall(b"\xff" * 8 + b"HTTP/1.0 200 OK\r\n\r\nhello")
            held.append(conn)

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    yield srv.getsockname()[1]
    stop.set()
    th.join()
    for c in held:
        c.close()
    srv.close()


@pytest.mark.parametrize("peer", ["garbage", "silent"], indirect=True)
@pytest.mark.parametrize("command", ["tune", "simulate"])
def test_scheduler_that_is_not_dask_is_exit_2_fast(peer: int, command: str, tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   capsys) -> None:
    """Another service on the address (garbage or silence): exit 2 within the probe's bound,
    never exit 3 nor Dask's allocation of the announced 2^64 bytes; simulate writes nothing."""
    monkeypatch.setattr(montecarlo, "PROBE_TIMEOUT", 1.0)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text(scenario_text("duration = 1.0\n"))
    argv = ([*TUNE] if command == "tune" else [*SIM, "--montecarlo", "2"])
    t0 = time.perf_counter()
    assert main(argv + ["--scheduler", f"tcp://127.0.0.1:{peer}"]) == 2
    assert time.perf_counter() - t0 < 10
    err = capsys.readouterr().err
    assert f"--scheduler tcp://127.0.0.1:{peer}" in err and "Traceback" not in err
    assert "not a Dask scheduler" in err or "no Dask greeting within 1 s" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


@pytest.mark.parametrize("command", ["tune", "simulate"])
def test_scheduler_on_a_closed_port_is_exit_2_at_once(command: str, tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch,
                                                      capsys) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text(scenario_text("duration = 1.0\n"))
    argv = ([*TUNE] if command == "tune" else [*SIM, "--montecarlo", "2"])
    port = _closed_port()
    t0 = time.perf_counter()
    assert main(argv + ["--scheduler", f"127.0.0.1:{port}"]) == 2
    assert time.perf_counter() - t0 < 10
    err = capsys.readouterr().err
    assert f"127.0.0.1:{port}" in err and "cannot connect" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def test_scheduler_address_forms() -> None:
    ok = {"tcp://10.0.0.5:8786": "tcp://10.0.0.5:8786", "10.0.0.5:8786": "tcp://10.0.0.5:8786",
          "tls://sched.lab:8786": "tls://sched.lab:8786", "[::1]:8786": "tcp://[::1]:8786"}
    for text, norm in ok.items():
        assert montecarlo.scheduler_address(text) == norm
    for bad in ("not a url", "http://127.0.0.1:8786", "tcp://127.0.0.1", "127.0.0.1:0",
                "tcp://:8786", "ucx://h:1", "tcp://h:8786/path"):
        with pytest.raises(montecarlo.SchedulerError, match="HOST:PORT"):
            montecarlo.scheduler_address(bad)


@contextlib.contextmanager
def _sigint_as_in_a_terminal() -> Iterator[None]:
    """Python's own SIGINT handler in this process meanwhile, as a terminal's foreground job
    has it, and so in a child started meanwhile (exec resets a caught signal to its default
    but keeps an ignored one).  A test run started as a background job of a non-interactive
    shell (``pytest ... &``) ignores SIGINT, and a child started from it inherits that: the
    Ctrl-C under test was then dropped by the kernel, and the tune ran its 20 candidates to
    the end (or, under load, past the 120 s wait)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def test_ctrl_c_of_tune_on_two_workers_is_quiet(tmp_path: Path) -> None:
    """Ctrl-C (SIGINT to the process group, as a terminal sends it) after the first candidates
    of `tune --workers 2`: exit 130, the best so far written, no traceback of the LocalCluster's
    workers, no leaked-semaphore warning.  The tune starts with SIGINT at its default whatever
    this run's own disposition (:func:`_sigint_as_in_a_terminal`)."""
    pytest.importorskip("distributed")
    sc = tmp_path / "short.toml"
    sc.write_text('[scenario]\nname = "short"\nduration = 1.0\n')
    out = tmp_path / "t"
    with _sigint_as_in_a_terminal():
        p = subprocess.Popen(
            [sys.executable, "-m", "designer.cli", "tune", "--workers", "2", "--budget", "20",
             "--batch", "2", "--flights", "2", "--hover-seeds", "1", "--plant", "rigid",
             "--scenario", str(sc), "--out", str(out)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    watchdog = threading.Timer(300, lambda: os.killpg(p.pid, signal.SIGKILL))
    watchdog.start()
    try:
        lines = []
        for line in p.stderr:  # a line per tenth of the budget: after the first batch
            lines.append(line)
            if line.startswith("designer: tune: 2/20 candidates"):
                os.killpg(p.pid, signal.SIGINT)
                break
        _, rest = p.communicate(timeout=120)
    finally:
        watchdog.cancel()
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    err = "".join(lines) + rest
    assert p.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert "leaked" not in err and "resource_tracker" not in err, err
    assert "(interrupted: the best so far)" in err
    assert (out / "tuned.toml").read_text().startswith(MARKER)
    assert "interrupted" in (out / "tune.md").read_text()


def _sigint_until(pred) -> None:  # noqa: ANN001 - a callable returning bool
    """SIGINT to this process, then Python code run until ``pred()`` (the handler runs)."""
    os.kill(os.getpid(), signal.SIGINT)
    t0 = time.perf_counter()
    while not pred() and time.perf_counter() - t0 < 5:
        pass


def test_ctrl_c_during_a_gc_callback_still_stops_the_search() -> None:
    """The race the Ctrl-C test met under load: a KeyboardInterrupt raised while the main
    thread runs a garbage-collector callback (distributed's GCDiagnosis) is printed and dropped
    by Python.  tune.ctrl_c keeps the request as an event: with a Dask client the first Ctrl-C
    only sets it, a second raises; in this process the first raises too and, dropped, still
    leaves the event set.  Python's own handler is back afterwards; an ignored SIGINT is left
    ignored."""
    with _sigint_as_in_a_terminal():
        _ctrl_c_cases()
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with tune.ctrl_c(raise_first=False):
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, old)


def _ctrl_c_cases() -> None:
    """tune.ctrl_c under Python's own SIGINT handler: with and without ``raise_first``."""
    with tune.ctrl_c(raise_first=False) as stop:
        _sigint_until(stop.is_set)  # no KeyboardInterrupt
        with pytest.raises(KeyboardInterrupt):
            _sigint_until(lambda: False)
    assert stop.is_set() and signal.getsignal(signal.SIGINT) is signal.default_int_handler
    dropped: list[bool] = []

    def callback(phase: str, info: dict) -> None:  # noqa: ARG001 - gc's signature
        if phase == "start" and not dropped:
            dropped.append(True)
            _sigint_until(lambda: False)  # the handler's KeyboardInterrupt ends this callback

    unraisable: list[type] = []
    hook, sys.unraisablehook = sys.unraisablehook, lambda u: unraisable.append(u.exc_type)
    with tune.ctrl_c(raise_first=True) as stop:
        gc.callbacks.append(callback)
        try:
            gc.collect()  # Python drops the KeyboardInterrupt ("Exception ignored in ...")
        finally:
            gc.callbacks.remove(callback)
            sys.unraisablehook = hook
        assert dropped and unraisable == [KeyboardInterrupt] and stop.is_set()


# ----------------------------------------------------------------------------- designer log


def _cut_offsets(n: int) -> list[int]:
    return sorted({int(n * f) for f in (0.002, 0.01, 0.03, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6,
                                        0.7, 0.8, 0.9, 0.97, 0.999)})


@shared
@pytest.mark.parametrize("name", ["sample_log_small.ulg", "sample_px4_events.ulg",
                                  "sih_stock.ulg.xz", "sih_ctsm_sihdesign.ulg.xz",
                                  "sih_ctsm_px4match.ulg.xz"])
def test_a_log_cut_anywhere_is_read_up_to_the_cut(name: str, tmp_path: Path) -> None:
    """Copies of every shared log cut at 15 byte offsets: each is read up to its cut and
    measured (its phases found whatever the airborne piece left), or — cut before its first
    data message — refused with LogError naming the file; never another exception."""
    src = ULOG / name
    data = lzma.decompress(src.read_bytes()) if name.endswith(".xz") else src.read_bytes()
    read = 0
    for k in _cut_offsets(len(data)):
        cut = tmp_path / f"cut_{k}.ulg"
        cut.write_bytes(data[:k])
        try:
            log = read_ulog(cut)
        except LogError as exc:
            assert str(cut) in str(exc)
            continue
        m = compute_metrics(log)
        assert log.corrupt == bool(log.damage)
        assert m.airborne_s >= 0 and isinstance(m.phases.airborne, list)
        read += 1
        cut.unlink()
    assert read >= 10, read  # most cuts lie after the first data message


@shared
def test_cut_and_damaged_xz(tmp_path: Path, capsys) -> None:
    """A .ulg.xz whose stream is cut is read up to the cut (said so); one with a damaged byte
    is exit 2 naming it, nothing printed on stdout."""
    blob = lzma.compress(EVENTS.read_bytes()[:600_000], preset=0)
    cut = tmp_path / "cut.ulg.xz"
    cut.write_bytes(blob[: len(blob) // 2])
    assert main(["log", str(cut)]) == 0
    cap = capsys.readouterr()
    assert f"{cut}: cut or damaged (the .xz stream is cut after" in cap.err
    assert "airborne [s]" in cap.out
    bad = tmp_path / "bad.ulg.xz"
    bad.write_bytes(blob[:5000] + bytes([blob[5000] ^ 0xFF]) + blob[5001:])
    assert main(["log", str(bad)]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and f"{bad}: damaged .xz file" in cap.err and "Traceback" not in cap.err


def test_short_airborne_moment_does_not_crash() -> None:
    """An airborne piece shorter than the 1 s smoothing window (a log cut just after lift-off):
    its phases are computed, not a shape error."""
    x = np.arange(4.0)
    assert smooth(x, 10).shape == x.shape and np.all(np.diff(smooth(x, 10)) > 0)
    t = np.linspace(0.0, 0.35, 8)
    topics = {
        "vehicle_status": {"t": np.array([0.0]), "arming_state": np.array([2]),
                           "nav_state": np.array([17])},
        "vehicle_land_detected": {"t": np.array([0.0, 0.1]), "landed": np.array([1, 0])},
        "vehicle_local_position": {"t": t, "z": -t, "vx": 0 * t, "vy": 0 * t, "vz": -1 + 0 * t,
                                   "heading": 0 * t},
    }
    log = FlightLog(Path("x.ulg"), "x", topics, [], duration=0.35)
    ph = flight_phases(log)
    assert ph.airborne == [(0.1, 0.35)] and ph.hover == []
    assert compute_metrics(log).airborne_s == pytest.approx(0.25)


@shared
def test_slow_logging_is_warned_on_stderr_and_in_the_table(capsys,
                                                           monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    """sample_px4_events.ulg, SDLOG_PROFILE 131: the torque setpoint at 50 Hz and the motors
    at 10 Hz against a 250 Hz gyro; a full-rate SIH log (147) has no warning."""
    monkeypatch.setenv("COLUMNS", "200")
    assert main(["log", str(EVENTS)]) == 0
    cap = capsys.readouterr()
    for text in ("actuator_motors logged at 10 Hz, below the 250 Hz loop",
                 "vehicle_torque_setpoint logged at 50 Hz", "SDLOG_PROFILE 131",
                 "SDLOG_PROFILE with its high-rate bit (16), e.g. 147"):
        assert text in cap.err, text
    assert "SLOW: vehicle_attitude, vehicle_torque_setpoint," in cap.out
    full = compute_metrics(read_ulog(STOCK))
    assert full.slow_logging == [] and full.rates["actuator_motors"] == pytest.approx(250, 0.01)


@shared
def test_decimated_full_rate_log_reads_low_and_is_warned() -> None:
    """The SIH stock flight (full rate) with its torque setpoint kept every 5th sample (50 Hz)
    and its motors every 25th (10 Hz), as the default profile logs them: torque TV/s reads ~2.5x
    and motor TV/s ~13x low — what the warning is for."""
    log = read_ulog(STOCK)
    topics = dict(log.topics)
    for name, k in (("vehicle_torque_setpoint", 5), ("actuator_motors", 25)):
        topics[name] = {f: v[::k] for f, v in log.topics[name].items()}
    full, slow = compute_metrics(log), compute_metrics(dataclasses.replace(log, topics=topics))
    assert full.torque_tv[0] / slow.torque_tv[0] > 2.0
    assert full.motor_tv / slow.motor_tv > 8.0
    assert [w.split()[0] for w in slow.slow_logging] == ["vehicle_torque_setpoint",
                                                        "actuator_motors"]
    assert "SLOW: vehicle_torque_setpoint, actuator_motors" in report_text([slow], width=200)
    assert "SLOW" not in report_text([full], width=200)


# ----------------------------------------------------------------------------- divergence


def test_a_diverged_flight_says_when_and_at_what_rate(tmp_path: Path) -> None:
    """A disturbance the torque limit cannot hold: the flight, and the Monte-Carlo, name the
    rate (no check run: the refusal path of `simulate` is what is under test)."""
    sc = tmp_path / "dv.toml"
    sc.write_text(scenario_text("duration = 1.5\n[[scenario.disturbance]]\nstart = 0.5\n"
                                "torque = [50.0, 0.0, 0.0]\n"))
    with pytest.raises(Unstable, match=r"s/ctsmbaadc: the flight diverged at t = 0\.\d+ s "
                                       r"\(roll rate \d+(\.\d+)? rad/s > 35\)"):
        run_simulation(D, [str(sc)], ["ctsmbaadc"], tmp_path / "o", plant="euler", plots=False)
    with pytest.raises(Unstable, match=r"largest \|body rate\| \d+"):
        run_montecarlo(D, 2, 0, spec=MonteCarloSpec(scenario=str(sc), controllers=("ctsmbaadc",),
                                                    duration=1.5))


# ----------------------------------------------------------------------------- help, tables


def _help(capsys, *cmd: str) -> str:
    assert main([*cmd, "--help"]) == 0
    return " ".join(capsys.readouterr().out.split())


def test_help_lists_every_scenario_and_check_and_says_what_verify_compiles(capsys) -> None:
    from designer.analysis import CHECKS

    assert SCENARIOS == tuple(BUILTIN)
    assert CHECK_ROWS == tuple((c.__doc__ or "").split(":")[0] for c in CHECKS)
    text = _help(capsys, "simulate")
    assert all(s in text for s in BUILTIN), text
    text = _help(capsys, "check")
    assert all(r in text for r in CHECK_ROWS), text
    text = _help(capsys, "verify")
    assert "PX4 module's copy" in text and "manifest" in text


def test_tables_fit_the_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("COLUMNS", raising=False)
    with open(os.devnull, "w") as not_a_terminal:
        assert terminal_width(not_a_terminal) == 80
    monkeypatch.setenv("COLUMNS", "57")
    assert terminal_width(sys.stdout) == 57
    monkeypatch.setenv("COLUMNS", "12")
    assert terminal_width(sys.stdout) == 40
    rows = [{"check": "Deployed closed loop", "verdict": "WARN", "value": "settles to 1 deg in "
             "0.512 s; hover limit cycle: roll 10.3 Hz 0.021 N m (0.0074 deg) " * 3,
             "rule": "no limit cycle above 1 Hz", "fix": "a linear zone above the gyro noise"}]
    for width in (40, 57, 80):
        table = check_table(rows, width, verbose=True)
        assert max(len(line) for line in table.splitlines()) <= width


@shared
def test_log_table_fits_80_columns() -> None:
    ms = [compute_metrics(read_ulog(p)) for p in (EVENTS, SMALL)]
    for width in (80, 60):
        lines = format_table(ms, width=width).splitlines()
        assert max(len(line) for line in lines) <= width, width
        assert max(len(line) for line in report_text(ms, width=width).splitlines()) <= width
