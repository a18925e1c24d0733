"""Progress bars: on stderr when it is a terminal (a pseudo-terminal here), never on stdout,
nothing when stderr is not a terminal (the command in-process, file descriptors captured) or
with -q; the bar keeps ticking through a long step."""

from __future__ import annotations

import fcntl
import io
import os
import struct
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

import pytest

from designer import progress
from designer.analysis import CHECKS
from designer.cli import main

DESIGNER = [sys.executable, "-m", "designer.cli"]


def run_on_tty(*args: str, cwd: Path | None = None) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) with stderr on a 100x24 pseudo-terminal, stdout a pipe."""
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    chunks: list[bytes] = []

    def drain() -> None:
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: the last writer closed the terminal
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    env = {k: v for k, v in os.environ.items() if k != "NO_COLOR"}
    try:
        p = subprocess.run([*DESIGNER, *args], stdout=subprocess.PIPE, stderr=slave,
                           stdin=subprocess.DEVNULL, timeout=600, cwd=cwd, env=env)
    finally:
        os.close(slave)
    reader.join(10)
    os.close(master)
    return p.returncode, p.stdout.decode(), b"".join(chunks).decode(errors="replace")


def test_check_bar_on_a_terminal_only(capfd: pytest.CaptureFixture[str], checks_once) -> None:
    rc, out, err = run_on_tty("check")
    assert rc == 0, err
    assert f"checks: {len(CHECKS) - 1}/{len(CHECKS)}" in err and "px4 names" in err
    assert "deployed" in err  # the running check is named
    capfd.readouterr()
    # stderr not a terminal (file descriptors 1 and 2 captured: whatever writes there is seen)
    assert main(["check"]) == 0
    piped = capfd.readouterr()
    assert piped.err == ""  # silent when stderr is not a terminal
    assert out == piped.out  # stdout is the same table: the bar never goes there
    assert "\r" not in out


def test_generate_and_verify_bars(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    rc, out, err = run_on_tty("generate", "--no-cache", "-o", str(tmp_path / "g"))
    assert rc == 0, err
    assert "checks:" in err and "checks:" not in out and "\r" not in out
    rc, out, err = run_on_tty("verify", str(tmp_path / "g"), "-n", "300")
    assert rc == 0, err
    assert "verify: 1/4" in err and "c/ctsm_f64.c" in err and "px4/" in err
    assert "verify: PASSED" in out and "\r" not in out
    capfd.readouterr()
    assert main(["verify", str(tmp_path / "g"), "-n", "300"]) == 0
    assert capfd.readouterr().err == ""  # stderr not a terminal: no bar


def test_simulate_and_report_bars_and_quiet(tmp_path: Path) -> None:
    # the bars are under test, not the numbers: the former (ideal-plant) tuning rule (twice as
    # fast) and the stabilisation's first second
    sc = tmp_path / "short.toml"
    sc.write_text('[scenario]\nname = "short"\nduration = 1.0\n'
                  'initial_attitude = [20.0, -20.0, 15.0]\n')
    sim = ["simulate", "--scenario", str(sc), "--controllers", "ctsmbaadc,tc",
           "--plant", "euler", "--rival-tuning", "ideal", "--no-plots",
           "--out", str(tmp_path / "s"), "--no-cache"]  # the checks run: their bar
    rc, out, err = run_on_tty(*sim)
    assert rc == 0, err
    assert "checks:" in err  # the checks simulate runs first
    assert "tuning the rivals" in err  # TC is tuned first
    assert "short: 1/2" in err and "tc" in err  # one bar over the scenario's flights
    assert "\r" not in out and "| CTSMBAADC |" in out
    rc, out_q, err_q = run_on_tty(*sim, "-q")
    assert rc == 0, err_q
    assert err_q.strip() == f"designer: wrote {tmp_path / 's'}"  # -q: no bar at all
    assert out_q == out
    rc, out, err = run_on_tty("report", "--out", str(tmp_path / "s"), "--no-cache")
    assert rc == 0, err
    assert "checks:" in err and out.split() == [str(tmp_path / "s" / "report.md"),
                                                str(tmp_path / "s" / "report.html")]


class FakeTerminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_bar_ticks_through_a_long_step(monkeypatch: pytest.MonkeyPatch) -> None:
    """A check that runs for minutes (the closed loop at 100 kHz) still shows time passing."""
    term = FakeTerminal()
    monkeypatch.setattr(sys, "stderr", term)
    monkeypatch.setattr(progress, "TICK", 0.05)
    assert progress.wanted() and not progress.wanted(quiet=True)
    with progress.Steps(2, "checks", progress.wanted()) as bar:
        bar.start("discrete")
        time.sleep(0.6)
        drawn = term.getvalue().count("discrete")
        bar.start("deployed")
    assert drawn >= 5, term.getvalue()  # redrawn by the ticker, not only by start()
    assert "checks: 1/2" in term.getvalue()


def test_no_bar_when_not_wanted(monkeypatch: pytest.MonkeyPatch) -> None:
    term = io.StringIO()  # not a terminal
    monkeypatch.setattr(sys, "stderr", term)
    assert not progress.wanted()
    with progress.Steps(2, "checks", progress.wanted()) as bar:
        bar.start("a")
        bar.start("b")
    assert term.getvalue() == ""
