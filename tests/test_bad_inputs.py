"""The bad-input corpus (issue 12): every case refused with exit 2 (bad input) or 1 (a check
failed), the file/key/argument named in the message, no traceback, and nothing written.

The CLI runs in-process (``designer.cli.main``) in a temporary working directory whose
listing (paths and content hashes) is compared before and after each case.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from designer.analysis.px4_names import names_from_tree, snapshot
from designer.cli import main
from designer.codegen.c_core import render_c
from designer.codegen.output import write_tree
from designer.design import Design, Module, default_design, design_to_toml, load_design

PX4_TREE = Path("/work/.mirror/UM-iRaL+PX4-Autopilot-2026/repo")


def design_text(*replacements: tuple[str, str]) -> str:
    """The built-in design as TOML with textual replacements (each must apply)."""
    text = design_to_toml(default_design())
    for old, new in replacements:
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


def without_section(name: str) -> str:
    """The built-in design as TOML without one [section]."""
    text = design_text()
    head, sep, rest = text.partition(f"[{name}]\n")
    assert sep
    tail = rest[rest.index("\n# ") + 1:] if "\n# " in rest else ""
    return head + tail


def scenario_text(body: str) -> str:
    return '[scenario]\nname = "s"\n' + body


@dataclass
class Case:
    """One bad input: files to create (name -> text or bytes), argv ({tmp} = the directory),
    the exit code and substrings the message must contain."""

    id: str
    argv: list[str]
    code: int
    expect: list[str]
    files: dict[str, str | bytes] = field(default_factory=dict)
    setup: Callable[[Path, pytest.MonkeyPatch], None] | None = None


def D(*rep: tuple[str, str]) -> dict[str, str]:  # noqa: N802 - a design file named d.toml
    return {"d.toml": design_text(*rep)}


def _generated_with_prefix(tmp: Path, _mp: pytest.MonkeyPatch) -> None:
    write_tree(render_c(Design(module=Module(c_prefix="att"))), tmp / "g")


def _foreign_tree(tmp: Path, _mp: pytest.MonkeyPatch) -> None:
    (tmp / "out" / "c").mkdir(parents=True)
    (tmp / "out" / "c" / "ctsm_f32.c").write_text("/* my own controller */\n")


def _results_of(text: str) -> Callable[[Path, pytest.MonkeyPatch], None]:
    """A simulation folder sim/ whose results.json names the design of ``text``."""

    def setup(tmp: Path, _mp: pytest.MonkeyPatch) -> None:
        (tmp / "x.toml").write_text(text)
        digest = load_design(tmp / "x.toml").digest()
        (tmp / "x.toml").unlink()
        (tmp / "sim").mkdir()
        (tmp / "sim" / "results.json").write_text(json.dumps({"design_digest": digest}))

    return setup


def _fail_os(err: int, suffix: str) -> Callable[[Path, pytest.MonkeyPatch], None]:
    """Make os.open fail with ``err`` for paths ending in ``suffix`` (a read-only mount, a
    permission: the tests run as root, which no mode bit stops)."""

    def setup(_tmp: Path, mp: pytest.MonkeyPatch) -> None:
        real = os.open

        def fake(path, flags, *a, **k):  # type: ignore[no-untyped-def]
            if str(path).endswith(suffix):
                raise OSError(err, os.strerror(err), str(path))
            return real(path, flags, *a, **k)

        mp.setattr(os, "open", fake)

    return setup


def _fail_mkdir(err: int, name: str) -> Callable[[Path, pytest.MonkeyPatch], None]:
    """Make os.mkdir fail with ``err`` for a directory called ``name``."""

    def setup(_tmp: Path, mp: pytest.MonkeyPatch) -> None:
        real = os.mkdir

        def fake(path, *a, **k):  # type: ignore[no-untyped-def]
            if Path(path).name == name:
                raise OSError(err, os.strerror(err), str(path))
            return real(path, *a, **k)

        mp.setattr(os, "mkdir", fake)

    return setup


def _fail_replace(err: int) -> Callable[[Path, pytest.MonkeyPatch], None]:
    """Make os.replace fail with ``err`` (the last step of writing a file)."""

    def setup(_tmp: Path, mp: pytest.MonkeyPatch) -> None:
        def fake(src, dst, *a, **k):  # type: ignore[no-untyped-def]
            raise OSError(err, os.strerror(err), str(dst))

        mp.setattr(os, "replace", fake)

    return setup


J0 = ("inertia = [0.0232, 0.0249, 0.0342]", "inertia = [0.0, 0.0249, 0.0342]")
JNEG = ("inertia = [0.0232, 0.0249, 0.0342]", "inertia = [-0.0232, 0.0249, 0.0342]")
TQ0 = ("torque_max = [1.2, 1.2, 0.25]", "torque_max = [0.0, 1.2, 0.25]")
MASS0 = ("mass = 1.636", "mass = 0.0")
A2 = ("alpha2 = 0.7", "alpha2 = 1.5")
SIM = ["--scenario", "stabilisation", "--controllers", "ctsmbaadc", "--plant", "euler",
       "--no-plots", "-q"]

CASES: list[Case] = [
    # ---- design structure, refused at load (exit 2)
    Case("unknown-section", ["check", "d.toml"], 2, ["d.toml", "[observr]"],
         D(("[observer]", "[observr]"))),
    Case("unknown-key", ["check", "d.toml"], 2, ["observer.Ld"], D(("L = 1.2", "L = 1.2\nLd = 3"))),
    Case("string-number", ["check", "d.toml"], 2, ["observer.L", "must be a number"],
         D(("L = 1.2", 'L = "big"'))),
    Case("bool-number", ["check", "d.toml"], 2, ["observer.L", "must be a number"],
         D(("L = 1.2", "L = true"))),
    Case("date-number", ["check", "d.toml"], 2, ["vehicle.mass = 1979-05-27", "a number"],
         D(("mass = 1.636", "mass = 1979-05-27"))),
    Case("table-number", ["check", "d.toml"], 2, ["vehicle.mass", "must be a number"],
         D(("mass = 1.636", "mass = {kg = 1.6}"))),
    Case("nan", ["check", "d.toml"], 2, ["observer.L = nan", "finite"], D(("L = 1.2", "L = nan"))),
    Case("L-two-axes", ["check", "d.toml"], 2, ["observer.L = [1.2, 1.2]", "array of 3 numbers"],
         D(("L = 1.2", "L = [1.2, 1.2]"))),
    Case("L-axis-nan", ["check", "d.toml"], 2, ["observer.L[2] = nan", "finite"],
         D(("L = 1.2", "L = [1.2, 1.2, nan]"))),
    Case("rate-source-word", ["check", "d.toml"], 2,
         ["controller.rate_source", '"estimate"', '"gyro", "observer"'],
         D(('rate_source = ["gyro", "gyro", "gyro"]',
            'rate_source = ["gyro", "estimate", "gyro"]'))),
    Case("inf", ["check", "d.toml"], 2, ["controller.nu = inf", "finite"],
         D(("nu = 0.001", "nu = inf"))),
    Case("minus-inf", ["check", "d.toml"], 2, ["controller.mu", "finite"],
         D(("mu = 0.1", "mu = -inf"))),
    Case("nan-in-array", ["check", "d.toml"], 2, ["vehicle.inertia[1]", "finite"],
         D(("inertia = [0.0232, 0.0249, 0.0342]", "inertia = [0.0232, nan, 0.0342]"))),
    Case("int-400-digits", ["check", "d.toml"], 2, ["vehicle.mass", "400 digits", "finite"],
         D(("mass = 1.636", "mass = " + "9" * 400))),
    Case("int-5000-digits", ["check", "d.toml"], 2, ["d.toml", "not valid TOML", "4300"],
         D(("mass = 1.636", "mass = " + "9" * 5000))),
    Case("array-short", ["check", "d.toml"], 2, ["controller.k1", "array of 3"],
         D(("k1 = [40.0, 30.0, 30.0]", "k1 = [40.0, 30.0]"))),
    Case("array-long", ["check", "d.toml"], 2, ["controller.k2", "array of 3"],
         D(("k2 = [23.0, 16.5, 16.5]", "k2 = [23.0, 16.5, 16.5, 1.0]"))),
    Case("array-element", ["check", "d.toml"], 2, ["controller.k1[1]", "must be a number"],
         D(("k1 = [40.0, 30.0, 30.0]", 'k1 = [40.0, "x", 30.0]'))),
    Case("nested-array", ["check", "d.toml"], 2, ["observer.rho[0]", "must be a number"],
         D(("rho = [2.0, 4.5, 2.0]", "rho = [[2.0], 4.5, 2.0]"))),
    Case("scalar-for-array", ["check", "d.toml"], 2, ["vehicle.torque_max", "array of 3"],
         D(("torque_max = [1.2, 1.2, 0.25]", "torque_max = 1.2"))),
    Case("missing-key", ["check", "d.toml"], 2, ["missing key observer.L"], D(("L = 1.2", ""))),
    Case("missing-section", ["check", "d.toml"], 2, ["missing section [setpoint]"],
         {"d.toml": without_section("setpoint")}),
    Case("section-not-table", ["check", "d.toml"], 2, ["setpoint = 1", "must be a table"],
         {"d.toml": "setpoint = 1\n" + without_section("setpoint")}),
    Case("bad-choice", ["check", "d.toml"], 2, ["controller.reaching_update", "one of"],
         D(('reaching_update = "implicit"', 'reaching_update = "magic"'))),
    Case("c-prefix-injection", ["check", "d.toml"], 2, ["module.c_prefix", "C identifier"],
         D(('c_prefix = "ctsm"', 'c_prefix = "x; system(1)"'))),
    Case("c-prefix-long", ["check", "d.toml"], 2, ["module.c_prefix", "16"],
         D(('c_prefix = "ctsm"', 'c_prefix = "abcdefghijklmnopq"'))),
    Case("name-traversal", ["check", "d.toml"], 2, ["module.name", "../etc"],
         D(('name = "ctsm_att_control"', 'name = "../etc"'))),
    Case("name-upper", ["check", "d.toml"], 2, ["module.name", "lower-case"],
         D(('name = "ctsm_att_control"', 'name = "Ctsm"'))),
    Case("name-empty", ["check", "d.toml"], 2, ["module.name"],
         D(('name = "ctsm_att_control"', 'name = ""'))),
    Case("param-prefix-long", ["check", "d.toml"], 2, ["module.param_prefix"],
         D(('param_prefix = "CTSM"', 'param_prefix = "TOOLONG"'))),
    Case("rate-zero", ["check", "d.toml"], 2, ["loop.rate_hz = 0.0", "> 0"],
         D(("rate_hz = 400.0", "rate_hz = 0.0"))),
    Case("rate-negative", ["check", "d.toml"], 2, ["loop.rate_hz", "> 0"],
         D(("rate_hz = 400.0", "rate_hz = -400.0"))),
    Case("rate-period-outside", ["check", "d.toml"], 2, ["loop.rate_hz = 10.0", "period"],
         D(("rate_hz = 400.0", "rate_hz = 10.0"))),
    Case("rate-1e9-74GiB", ["check", "d.toml"], 2, ["loop.rate_hz", "100000"],
         D(("rate_hz = 400.0", "rate_hz = 1e9"), ("dt_min = 0.0005", "dt_min = 1e-10"))),
    Case("rate-1-dt_max-1", ["check", "d.toml"], 2, ["loop.rate_hz", "[10, 100000]"],
         D(("rate_hz = 400.0", "rate_hz = 1.0"), ("dt_max = 0.02", "dt_max = 1.0"))),
    Case("rate-1e-300", ["check", "d.toml"], 2, ["loop.rate_hz", "[10, 100000]"],
         D(("rate_hz = 400.0", "rate_hz = 1e-300"), ("dt_max = 0.02", "dt_max = 1.0"))),
    Case("dt_min-above-period", ["check", "d.toml"], 2, ["loop.dt_min", "period"],
         D(("dt_min = 0.0005", "dt_min = 0.01"))),
    Case("stale-zero", ["check", "d.toml"], 2, ["loop.stale_timeout", "> 0"],
         D(("stale_timeout = 0.1", "stale_timeout = 0.0"))),
    Case("not-toml", ["check", "d.toml"], 2, ["d.toml", "not valid TOML"],
         {"d.toml": "[vehicle\nmass = 1"}),
    Case("utf8-bom", ["check", "d.toml"], 2, ["d.toml", "byte-order mark", "without BOM"],
         {"d.toml": b"\xef\xbb\xbf" + design_text().encode()}),
    Case("not-utf8", ["check", "d.toml"], 2, ["d.toml", "not UTF-8"],
         {"d.toml": design_text().encode().replace(b"kg m^2", b"kg m\xb2")}),
    Case("no-file", ["check", "absent.toml"], 2, ["absent.toml", "cannot read"]),
    Case("design-is-dir", ["check", "."], 2, ["cannot read design file"]),
    Case("generate-bad-design", ["generate", "d.toml", "-o", "out"], 2, ["observer.L = nan"],
         D(("L = 1.2", "L = nan"))),
    Case("simulate-bad-design", ["simulate", "d.toml", *SIM], 2, ["unknown key vehicle.color"],
         D(("mass = 1.636", "mass = 1.636\ncolor = 1.0"))),
    Case("verify-bad-design", ["verify", "--design", "d.toml"], 2, ["module.c_prefix"],
         D(('c_prefix = "ctsm"', 'c_prefix = "1x"'))),
    Case("report-bad-design", ["report", "d.toml"], 2, ["controller.k1"],
         D(("k1 = [40.0, 30.0, 30.0]", "k1 = 40.0"))),
    # ---- physics: a check fails (exit 1), the failing key named
    Case("inertia-0-check", ["check", "d.toml"], 1, ["vehicle.inertia[0] = 0", "FAIL"], D(J0)),
    Case("inertia-0-generate", ["generate", "d.toml", "-o", "out"], 1,
         ["vehicle.inertia[0]", "not generating"], D(J0)),
    Case("inertia-0-simulate", ["simulate", "d.toml", *SIM], 1,
         ["cannot simulate", "vehicle.inertia[0]"], D(J0)),
    Case("inertia-0-simulate-ignore", ["simulate", "d.toml", *SIM, "--ignore-checks"], 1,
         ["cannot simulate", "vehicle.inertia[0]"], D(J0)),
    Case("inertia-0-report", ["report", "d.toml"], 1, ["vehicle.inertia[0]", "not reporting"],
         D(J0), _results_of(design_text(J0))),
    Case("inertia-negative-simulate", ["simulate", "d.toml", *SIM], 1,
         ["cannot simulate", "vehicle.inertia[0] = -0.0232"], D(JNEG)),
    Case("torque-max-0-simulate", ["simulate", "d.toml", *SIM], 1, ["vehicle.torque_max[0]"],
         D(TQ0)),
    Case("mass-0-simulate", ["simulate", "d.toml", *SIM], 1, ["vehicle.mass = 0"], D(MASS0)),
    Case("alpha2-1.5-simulate", ["simulate", "d.toml", *SIM], 1,
         ["Lemma 1", "not simulating", "--ignore-checks"], D(A2)),
    Case("torque-100Nm-8N-motors", ["check", "d.toml"], 1, ["torque_max", "FAIL"],
         D(("torque_max = [1.2, 1.2, 0.25]", "torque_max = [100.0, 100.0, 0.25]"))),
    Case("100kg-32N", ["check", "d.toml"], 1, ["vehicle.mass", "FAIL"],
         D(("mass = 1.636", "mass = 100.0"))),
    Case("stale-below-period", ["check", "d.toml"], 1, ["loop.stale_timeout = 0.002", "FAIL"],
         D(("stale_timeout = 0.1", "stale_timeout = 0.002"))),
    Case("dt_min-below-c-range", ["check", "d.toml"], 1, ["loop.dt_min", "FAIL"],
         D(("dt_min = 0.0005", "dt_min = 1e-7"))),
    Case("module-mc_att_control", ["check", "d.toml"], 1, ['module.name = "mc_att_control"'],
         D(('name = "ctsm_att_control"', 'name = "mc_att_control"'))),
    Case("module-logger-generate", ["generate", "d.toml", "-o", "out"], 1,
         ['module.name = "logger"', "not generating"],
         D(('name = "ctsm_att_control"', 'name = "logger"'))),
    Case("class-clash", ["check", "d.toml"], 1, ["class FirstOrderFilter is a PX4 class"],
         D(('name = "ctsm_att_control"', 'name = "first_order_filter"'),)),
    Case("param-clash", ["check", "d.toml"], 1, ["ATT_EN", "module.param_prefix"],
         D(('param_prefix = "CTSM"', 'param_prefix = "ATT"'))),
    # ---- simulate arguments (exit 2)
    Case("seed-negative", ["simulate", "--seed", "-1", "--out", "s"], 2, ["--seed", "'-1'"]),
    Case("seed-text", ["simulate", "--seed", "x", "--out", "s"], 2, ["--seed"]),
    Case("controllers-empty", ["simulate", "--controllers", "", "--out", "s"], 2,
         ["--controllers", "empty"]),
    Case("controllers-empty-item", ["simulate", "--controllers", "ctsmbaadc,,px4"], 2,
         ["--controllers", "empty"]),
    Case("controllers-twice", ["simulate", "--controllers", "px4,px4"], 2,
         ["--controllers", "px4 given twice"]),
    Case("controllers-unknown", ["simulate", "--controllers", "nope", "--out", "s"], 2,
         ["unknown controller 'nope'"]),
    Case("duration-1e7", ["simulate", "--scenario", "s.toml", "--out", "s"], 2,
         ["s.toml", "scenario.duration", "GiB"], {"s.toml": scenario_text("duration = 1e7\n")}),
    Case("duration-0.001", ["simulate", "--scenario", "s.toml", "--out", "s"], 2,
         ["s.toml", "scenario.duration", "at least 10"],
         {"s.toml": scenario_text("duration = 0.001\n")}),
    Case("duration-negative", ["simulate", "--scenario", "s.toml"], 2, ["scenario.duration"],
         {"s.toml": scenario_text("duration = -5.0\n")}),
    Case("pitch-95", ["simulate", "--scenario", "s.toml", "--out", "s"], 2,
         ["scenario.initial_attitude[1] = 95", "(-90, 90)"],
         {"s.toml": scenario_text("duration = 5.0\ninitial_attitude = [0.0, 95.0, 0.0]\n")}),
    Case("pitch-minus-90", ["simulate", "--scenario", "s.toml"], 2,
         ["scenario.initial_attitude[1] = -90"],
         {"s.toml": scenario_text("duration = 5.0\ninitial_attitude = [0.0, -90.0, 0.0]\n")}),
    Case("pitch-step-100", ["simulate", "--scenario", "s.toml"], 2, ["scenario.step[0].value"],
         {"s.toml": scenario_text('duration = 5.0\n[[scenario.step]]\ntime = 1.0\naxis = "pitch"\n'
                                  "value = 100.0\n")}),
    Case("scenario-missing", ["simulate", "--scenario", "nope.toml"], 2, ["nope.toml"]),
    Case("scenario-unknown-name", ["simulate", "--scenario", "nosuch"], 2,
         ["unknown scenario 'nosuch'"]),
    Case("scenario-not-toml", ["simulate", "--scenario", "s.toml"], 2, ["s.toml", "TOML"],
         {"s.toml": "[scenario\n"}),
    Case("scenario-unknown-key", ["simulate", "--scenario", "s.toml"], 2,
         ["unknown key scenario.speed"], {"s.toml": scenario_text("duration = 5.0\nspeed = 1\n")}),
    Case("scenario-nan", ["simulate", "--scenario", "s.toml"], 2, ["scenario.duration"],
         {"s.toml": scenario_text("duration = nan\n")}),
    Case("montecarlo-0", ["simulate", "--montecarlo", "0"], 2, ["--montecarlo"]),
    Case("montecarlo-huge", ["simulate", *SIM, "--montecarlo", "1000000000"], 2,
         ["--montecarlo 1000000000", "1 GiB"]),
    Case("workers-0", ["simulate", "--workers", "0"], 2, ["--workers"]),
    Case("workers-huge", ["simulate", "--workers", "100000"], 2, ["--workers", "256"]),
    Case("out-is-file", ["simulate", *SIM, "--out", "f"], 2, ["f: exists and is not a directory"],
         {"f": "x"}),
    Case("out-under-file", ["simulate", *SIM, "--out", "f/sim"], 2, ["f/sim", "not a directory"],
         {"f": "x"}),
    Case("out-proc", ["simulate", *SIM, "--out", "/proc/designer-x"], 2,
         ["/proc/designer-x", "cannot write"]),
    Case("out-sys", ["simulate", *SIM, "--out", "/sys/designer-x"], 2,
         ["/sys/designer-x", "cannot write"]),
    Case("out-read-only", ["simulate", *SIM, "--out", "sim"], 2, ["sim", "Read-only file system"],
         setup=_fail_mkdir(errno.EROFS, "sim")),
    Case("out-permission", ["simulate", *SIM, "--out", "sim"], 2, ["sim", "Permission denied"],
         setup=_fail_mkdir(errno.EACCES, "sim")),
    # ---- generate outputs (exit 2)
    Case("o-dot", ["generate", "-o", "."], 2, ["current directory"]),
    Case("o-empty", ["generate", "-o", ""], 2, ["empty"]),
    Case("o-root", ["generate", "-o", "/"], 2, ["root directory"]),
    Case("o-cwd-spelled", ["generate", "-o", "{tmp}/./sub/.."], 2, ["current directory"],
         setup=lambda t, _m: (t / "sub").mkdir()),
    Case("o-parent", ["generate", "-o", ".."], 2, ["parent of the current directory"]),
    Case("o-home", ["generate", "-o", "{tmp}/home"], 2, ["home directory"],
         setup=lambda t, m: ((t / "home").mkdir(), m.setenv("HOME", str(t / "home")))),
    Case("o-file", ["generate", "-o", "f"], 2, ["not a directory"], {"f": "x"}),
    Case("o-under-file", ["generate", "-o", "f/out"], 2, ["f/out", "Not a directory"],
         {"f": "x"}),
    Case("o-proc", ["generate", "-o", "/proc/designer-x"], 2, ["/proc/designer-x", "cannot"]),
    Case("o-sys", ["generate", "-o", "/sys/designer-x"], 2, ["/sys/designer-x", "cannot"]),
    Case("o-read-only", ["generate", "-o", "out"], 2, ["out", "Read-only file system"],
         setup=_fail_os(errno.EROFS, ".out.lock")),
    Case("o-permission", ["generate", "-o", "out"], 2, ["out", "Permission denied"],
         setup=_fail_os(errno.EACCES, ".out.lock")),
    Case("o-foreign-no-manifest", ["generate", "-o", "out"], 2,
         ["c/ctsm_f32.c", "did not write", "--force does not change this"], setup=_foreign_tree),
    Case("o-foreign-no-manifest-force", ["generate", "-o", "out", "--force"], 2,
         ["c/ctsm_f32.c", "did not write"], setup=_foreign_tree),
    # ---- init (exit 2)
    Case("init-exists", ["init", "d.toml"], 2, ["d.toml", "exists", "--force"], {"d.toml": "x"}),
    Case("init-dir", ["init", "sub", "--force"], 2, ["sub", "is a directory"],
         setup=lambda t, _m: (t / "sub").mkdir()),
    Case("init-missing-parent", ["init", "no/such/d.toml"], 2, ["no/such", "does not exist"]),
    Case("init-under-file", ["init", "f/d.toml"], 2, ["f/d.toml", "is not a directory"],
         {"f": "x"}),
    Case("init-proc", ["init", "/proc/designer-x.toml"], 2, ["/proc/designer-x.toml", "cannot"]),
    Case("init-sys", ["init", "/sys/designer-x.toml"], 2, ["/sys/designer-x.toml", "cannot"]),
    Case("init-read-only", ["init", "d.toml"], 2, ["d.toml", "Read-only file system"],
         setup=_fail_replace(errno.EROFS)),
    Case("init-empty", ["init", ""], 2, ["empty path"]),
    # ---- verify (exit 2)
    Case("verify-no-dir", ["verify", "nothing"], 2, ["nothing", "designer generate"]),
    Case("verify-no-core", ["verify", "sub"], 2, ["sub", "no generated C core"],
         setup=lambda t, _m: (t / "sub").mkdir()),
    Case("verify-custom-prefix", ["verify", "g"], 2, ['c_prefix "att"', "--design FILE"],
         setup=_generated_with_prefix),
    Case("verify-n-0", ["verify", "-n", "0"], 2, ["--cases", "'0'"]),
    Case("verify-n-huge", ["verify", "-n", "100000000"], 2, ["--cases", "7 kB"]),
    # ---- report (exit 2)
    Case("report-no-results", ["report", "--out", "none"], 2, ["none", "designer simulate"]),
    Case("report-other-design", ["report", "d.toml"], 2,
         ["results.json", "simulated from design hash", "designer simulate d.toml"],
         D(("L = 1.2", "L = 1.3")),
         _results_of(design_text())),
    Case("report-corrupt-results", ["report"], 2, ["results.json", "unreadable"],
         setup=lambda t, _m: ((t / "sim").mkdir(), (t / "sim" / "results.json").write_text("{"))),
]


def _listing(root: Path) -> dict[str, str]:
    out = {}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root).as_posix()
        out[rel] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case: Case, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                   capsys: pytest.CaptureFixture[str]) -> None:
    run_case(case, tmp_path, monkeypatch, capsys)


def run_case(case: Case, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
             capsys: pytest.CaptureFixture[str]) -> None:
    """One case of a corpus, in-process: its exit code, no traceback, its words in the
    message, and nothing written or changed in its folder."""
    for name, content in case.files.items():
        p = tmp_path / name
        p.write_bytes(content) if isinstance(content, bytes) else p.write_text(content)
    monkeypatch.chdir(tmp_path)
    if case.setup is not None:
        case.setup(tmp_path, monkeypatch)
    before = _listing(tmp_path)
    argv = [a.replace("{tmp}", str(tmp_path)) for a in case.argv]
    code = main(argv)
    cap = capsys.readouterr()
    err = cap.err
    assert code == case.code, err
    assert "Traceback" not in err and "internal error" not in err, err
    said = err if code == 2 else cap.out + err  # `check` prints its table on stdout
    for text in case.expect:
        assert text.replace("{tmp}", str(tmp_path)) in said, (text, said)
    assert _listing(tmp_path) == before


def test_corpus_size() -> None:
    """The README states the size of this corpus."""
    readme = (Path(__file__).parents[1] / "README.md").read_text(encoding="utf-8")
    assert len(CASES) >= 60
    assert f"{len(CASES)} bad inputs" in readme


def test_report_other_design_says_so(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    """The refusal names both hashes, so the user sees which design made the results."""
    _results_of(design_text(("L = 1.2", "L = 1.3")))(tmp_path, monkeypatch)
    monkeypatch.chdir(tmp_path)
    assert main(["report"]) == 2
    err = capsys.readouterr().err
    assert default_design().digest() in err and "simulated from design hash" in err


# ----------------------------------------------------------------------------- the guard


def test_unexpected_exception_is_exit_3_with_a_hint(monkeypatch: pytest.MonkeyPatch,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    import designer.analysis

    def boom(_design: Design) -> list:
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(designer.analysis, "run_checks", boom)
    monkeypatch.delenv("DESIGNER_DEBUG", raising=False)
    assert main(["check"]) == 3
    err = capsys.readouterr().err
    assert "internal error: ZeroDivisionError" in err and "bug" in err
    assert "DESIGNER_DEBUG=1" in err and "Traceback" not in err
    monkeypatch.setenv("DESIGNER_DEBUG", "1")
    with pytest.raises(ZeroDivisionError):
        main(["check"])


# ----------------------------------------------------------------------------- PX4 names


@pytest.mark.skipif(not PX4_TREE.is_dir(), reason=f"no PX4 tree at {PX4_TREE}")
def test_px4_names_snapshot_matches_the_tree() -> None:
    """designer/analysis/px4_names_data.py is what the PX4 tree it names defines."""
    stored = snapshot()
    commit = stored.source.split()[-1]
    live = names_from_tree(PX4_TREE, commit)
    assert live.modules == stored.modules and live.classes == stored.classes
    assert live.params == stored.params
    assert {"mc_att_control", "mc_rate_control", "logger"} <= stored.modules
    assert "MulticopterAttitudeControl" in stored.classes and "MC_ROLL_P" in stored.params
