"""Compiled C core through ctypes: equivalence with the law, failsafes, parameters, writer."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from designer.build import EGYRO, ENONFINITE, ENOPARAMS, OK, CController, compile_shared
from designer.codegen.c_core import render_c
from designer.codegen.output import MANIFEST, OutputError, write_tree
from designer.design import default_design
from designer.law import OUTPUTS, PARAMS, STATE, build_graphs, params_vector
from designer.verify import CATEGORIES, main_verify, random_cases, verify

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")

N_CASES = 10_000
PRECISIONS = ("f32", "f64")


@pytest.fixture(scope="module")
def gen_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("gen")
    write_tree(render_c(default_design()), root / "out")
    return root / "out"


@pytest.fixture(scope="module")
def libs(gen_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    b = tmp_path_factory.mktemp("lib")
    return {p: compile_shared(gen_dir / "c" / f"ctsm_{p}.c", b / f"libctsm_{p}.so")
            for p in PRECISIONS}


def _ctrl(libs: dict[str, Path], p: str) -> CController:
    c = CController(libs[p], p)  # type: ignore[arg-type]
    assert c.init() == OK
    return c


def _q(roll: float, pitch: float, yaw: float) -> np.ndarray:
    from designer.attitude import quaternion_from_euler

    return quaternion_from_euler(np.array([roll, pitch, yaw]))


# ----------------------------------------------------------------------------- equivalence


def test_one_step_equivalence(gen_dir: Path) -> None:
    report = verify(default_design(), gen_dir, n=N_CASES, seed=0)
    print("\n" + report.table())
    assert not report.problems
    refs = {(c.precision, c.reference) for c in report.comparisons}
    assert {("f32", "casadi"), ("f64", "casadi")} <= refs
    for c in report.comparisons:
        assert c.bad_status == 0
        assert c.ok, f"{c.precision} vs {c.reference}: ratio {c.max_ratio}"
        if c.precision == "f64" and c.reference == "casadi":
            assert c.max_err <= 1e-12  # same operations, same libm
        if c.precision == "f32":
            torque = [b for b in c.blocks if b.block == "torque"][0]
            assert torque.max_abs < 5e-3  # N m, stated f32 bound on the applied torque
    assert report.ok


def test_cases_cover_categories() -> None:
    cases = random_cases(default_design(), 900, seed=5)
    assert set(cases.category) == set(CATEGORIES)
    assert (~cases.initialized).any() and cases.landed.any()
    yaw = np.arctan2(2 * (cases.q[:, 0] * cases.q[:, 3] + cases.q[:, 1] * cases.q[:, 2]),
                     1 - 2 * (cases.q[:, 2] ** 2 + cases.q[:, 3] ** 2))
    m = cases.category == "yaw_wrap"
    assert (np.abs(yaw[m]) > np.pi - 0.11).all() and (np.abs(yaw[m]) < np.pi).all()
    assert (np.abs(cases.omega[cases.category == "large_rates"]) >= 5).all()


MUTATIONS = {
    "exponent": lambda t: t.replace("0.5385", "0.54"),
    # sign(v): (v > 0) - (v < 0) in f64, by selects in f32 (v > 0 ? 1 : ...)
    "sign": lambda t: t.replace(" > 0.0) - (", " < 0.0) - (").replace(
        "(v > 0.0f) ? 1.0f", "(v < 0.0f) ? 1.0f"),
    "clamp": lambda t: _after_step(t, "fmin", "fmax"),
    # the step graph stores x_next through the context (c->x)
    "state_store": lambda t: t.replace("c->x[9] = ", "c->x[9] = (ctsm_f32_real)0.5 + ")
    if "ctsm_f32_real" in t else t.replace("c->x[9] = ", "c->x[9] = 0.5 + "),
}


def _after_step(text: str, old: str, new: str) -> str:
    head, sep, tail = text.partition("GRAPH_STEP_STORAGE void")  # the step graph's definition
    assert sep, "the step graph's definition not found"
    return head + sep + tail.replace(old, new, 1)


@pytest.mark.parametrize("mutation", sorted(MUTATIONS))
def test_verify_detects_a_wrong_c(gen_dir: Path, tmp_path: Path, mutation: str) -> None:
    """A small change to the generated C must fail verification in both precisions."""
    bad = tmp_path / "bad"
    shutil.copytree(gen_dir, bad)
    for p in PRECISIONS:
        f = bad / "c" / f"ctsm_{p}.c"
        text = f.read_text()
        changed = MUTATIONS[mutation](text)
        assert changed != text
        f.write_text(changed)
    report = verify(default_design(), bad, n=900)
    assert not report.ok
    assert all(not c.ok for c in report.comparisons), report.table()


def test_main_verify_text(gen_dir: Path) -> None:
    ok, text = main_verify(default_design(), gen_dir, n=300)
    assert ok and "verify: PASSED" in text and "f32" in text and "f64" in text


def test_verify_reports_stale_design(gen_dir: Path) -> None:
    from designer.design import Controller, Design

    other = Design(controller=Controller(k1=(41.0, 30.0, 30.0)))
    ok, text = main_verify(other, gen_dir, n=50)
    assert not ok and "regenerate" in text


def test_step_matches_graph_over_a_trajectory(libs: dict[str, Path]) -> None:
    """Many consecutive steps (state carried in C) against the graph, f64."""
    import casadi as ca

    d = default_design()
    g = build_graphs(d)
    derived = g.derive(ca.DM(params_vector(d)))
    c = _ctrl(libs, "f64")
    q, qsp = _q(0.1, -0.05, 3.1), _q(-0.2, 0.1, -3.1)
    x = None
    for k in range(400):
        omega = np.array([0.3 * math.sin(0.01 * k), 0.2, -0.1])
        out = c.step(q, omega, qsp, d.dt)
        assert c.last_status == OK
        if x is None:
            x = g.init(q, omega)
        z = np.zeros(3)
        x, y = g.step(x, q, omega, qsp, d.dt, z, z, z, z, 0.0, derived)
        np.testing.assert_allclose(c.x, np.array(x).ravel(), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(c.output_vector(), np.array(y).ravel(), rtol=1e-12,
                                   atol=1e-12)
    assert abs(out["e"][2]) < math.pi


# ----------------------------------------------------------------------------- behaviour


@pytest.mark.parametrize("p", PRECISIONS)
@pytest.mark.parametrize("where", ["q", "omega", "q_sp", "dt"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_nonfinite_input_failsafe(libs: dict[str, Path], p: str, where: str, bad: float) -> None:
    c = _ctrl(libs, p)
    q, om, qsp, dt = _q(0.1, 0.2, 0.3), np.array([0.5, -0.2, 0.1]), _q(0.0, 0.0, 0.5), 0.0025
    for _ in range(5):
        out = c.step(q, om, qsp, dt)
        assert c.last_status == OK
    assert np.abs(out["torque"]).max() > 0 and c.initialized
    args = {"q": q.copy(), "omega": om.copy(), "q_sp": qsp.copy(), "dt": dt}
    if where == "dt":
        args["dt"] = bad
    else:
        args[where][1] = bad
    out = c.step(args["q"], args["omega"], args["q_sp"], args["dt"])
    assert c.last_status == ENONFINITE
    assert c.status_name(ENONFINITE) == f"CTSM_{p.upper()}_ENONFINITE"
    assert all((v == 0).all() for v in out.values())
    assert not c.initialized and (c.x == 0).all()
    # the next finite sample re-initialises from its measurement
    c.step(q, om, qsp, dt)
    assert c.last_status == OK and c.initialized


@pytest.mark.parametrize("p", PRECISIONS)
def test_nonfinite_result_failsafe(libs: dict[str, Path], p: str) -> None:
    c = _ctrl(libs, p)
    c.step(_q(0, 0, 0), [0, 0, 0], _q(0, 0, 0), 0.0025)
    big = 1e30 if p == "f32" else 1e300
    # a finite but implausible rate is refused before it reaches the law
    out = c.step(_q(0.1, 0.2, 0.3), [big, big, big], _q(0, 0, 0), 0.0025)
    assert c.last_status == EGYRO
    assert all((v == 0).all() for v in out.values()) and not c.initialized
    # a finite state whose products overflow (written by hand: P_step never keeps one)
    c.step(_q(0, 0, 0), [0, 0, 0], _q(0, 0, 0), 0.0025)
    top = float(np.finfo(np.float32 if p == "f32" else np.float64).max)
    x = c.x
    x[3:9] = top  # gamma1 + h (gamma2 - ...) overflows
    c.x = x
    out = c.step(_q(0.1, 0.2, 0.3), [0.1, 0.1, 0.1], _q(0, 0, 0), 0.0025)
    assert c.last_status == ENONFINITE
    assert all((v == 0).all() for v in out.values()) and not c.initialized


@pytest.mark.parametrize("p", PRECISIONS)
def test_first_call_and_landed_initialise(libs: dict[str, Path], p: str) -> None:
    g = build_graphs(default_design())
    c = _ctrl(libs, p)
    q, om = _q(0.2, -0.1, 2.0), np.array([0.4, 0.1, -0.3])
    x_init = np.array(g.init(q, om)).ravel()
    tol = 1e-5 if p == "f32" else 1e-12
    out = c.step(q, om, _q(0.0, 0.0, 0.0), 0.0025, landed=True)
    assert c.last_status == OK
    np.testing.assert_allclose(c.x, x_init, atol=tol)  # held at the initial state
    z = STATE.offset("gamma1")
    assert (c.x[z:STATE.offset("ref")] == 0).all()
    np.testing.assert_allclose(out["eta"], x_init[STATE.offset("ref"):][:3], atol=tol)
    # first call after reset with setpoint = attitude: zero error, exact
    c.reset()
    out = c.step(q, om, q, 0.0025)
    assert c.last_status == OK and c.initialized
    assert (out["e"] == 0).all() and (out["d_hat"] == 0).all()


@pytest.mark.parametrize("p", PRECISIONS)
def test_params_validation_codes(libs: dict[str, Path], p: str) -> None:
    c = _ctrl(libs, p)
    good = params_vector(default_design())
    assert c.validate(good) == OK
    np.testing.assert_allclose(c.params_default(), good, rtol=1e-7 if p == "f32" else 0)
    for name, size, _ in PARAMS.blocks:
        for bad in (-1.0, 0.0, float("nan"), float("inf")):
            v = list(good)
            v[PARAMS.offset(name) + size - 1] = bad
            code = c.validate(v)
            assert code == c.eparam(name), (name, bad, code)
            assert c.status_name(code) == f"CTSM_{p.upper()}_EPARAM_{name.upper()}"
    v = list(good)
    v[PARAMS.offset("dt_max")] = v[PARAMS.offset("dt_min")] / 2
    assert c.validate(v) == c.eparam("dt_max")


@pytest.mark.parametrize("p", PRECISIONS)
def test_set_params_keeps_old_on_error_and_init_error_disables(
    libs: dict[str, Path], p: str
) -> None:
    c = _ctrl(libs, p)
    c.step(_q(0.1, 0, 0), [0, 0, 0], _q(0, 0, 0), 0.0025)
    derived, x = c.derived, c.x
    bad = params_vector(default_design())
    bad[PARAMS.offset("k1")] = -40.0
    assert c.set_params(bad) == c.eparam("k1")
    assert (c.derived == derived).all() and (c.x == x).all() and c.configured
    good = params_vector(default_design())
    good[PARAMS.offset("k2")] = 20.0
    assert c.set_params(good) == OK
    assert c.derived[3] == 20.0 and (c.x == x).all()  # derived changed, state kept
    assert c.init(bad) == c.eparam("k1") and not c.configured
    out = c.step(_q(0.1, 0, 0), [0, 0, 0], _q(0, 0, 0), 0.0025)
    assert c.last_status == ENOPARAMS and all((v == 0).all() for v in out.values())


def test_two_contexts_are_independent(libs: dict[str, Path]) -> None:
    a, b = _ctrl(libs, "f32"), _ctrl(libs, "f32")
    qa, qb = _q(0.3, 0, 0), _q(-0.3, 0, 0)
    ya = [a.step(qa, [0, 0, 0], _q(0, 0, 0), 0.0025)["torque"].copy() for _ in range(3)]
    for _ in range(3):
        b.step(qb, [0, 0, 0], _q(0, 0, 0), 0.0025)
    a2 = _ctrl(libs, "f32")
    ya2 = [a2.step(qa, [0, 0, 0], _q(0, 0, 0), 0.0025)["torque"].copy() for _ in range(3)]
    np.testing.assert_array_equal(np.array(ya), np.array(ya2))
    assert len(OUTPUTS.blocks) == len(a.step(qa, [0, 0, 0], qa, 0.0025))


def test_failsafe_survives_fast_math(gen_dir: Path, tmp_path: Path) -> None:
    """-ffast-math folds isfinite() to 1; the bit-level fallback keeps the failsafe.

    Run in a fresh interpreter: loading a -ffast-math library turns on flush-to-zero for the
    whole process, which would change the floating point of every later test."""
    lib = compile_shared(gen_dir / "c" / "ctsm_f32.c", tmp_path / "libfast.so",
                         extra=["-ffast-math"])
    script = f"""
import numpy as np
from designer.build import ENONFINITE, OK, CController
from designer.attitude import quaternion_from_euler as q
c = CController({str(lib)!r}, "f32")
assert c.init() == OK
c.step(q(np.array([0.1, 0, 0])), [0, 0, 0], q(np.zeros(3)), 0.0025)
out = c.step(q(np.array([0.1, 0, 0])), [float("nan"), 0, 0], q(np.zeros(3)), 0.0025)
assert c.last_status == ENONFINITE, c.last_status
assert all((v == 0).all() for v in out.values())
"""
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=120, check=False)
    assert res.returncode == 0, res.stderr


# ----------------------------------------------------------------------------- writer


def test_writer_atomic_and_idempotent(tmp_path: Path) -> None:
    files = render_c(default_design())
    out = tmp_path / "gen"
    r = write_tree(files, out)
    assert r.changed and (out / MANIFEST).is_file()
    snapshot = {p: (out / p).read_bytes() for p in files}
    mtimes = {p: (out / p).stat().st_mtime_ns for p in files}
    r2 = write_tree(render_c(default_design()), out)
    assert not r2.changed
    assert {p: (out / p).read_bytes() for p in files} == snapshot
    assert {p: (out / p).stat().st_mtime_ns for p in files} == mtimes
    assert sorted(os.listdir(tmp_path)) == ["gen"]  # no temporary directories left


def test_writer_refuses_foreign_and_edited_files(tmp_path: Path) -> None:
    files = render_c(default_design())
    out = tmp_path / "gen"
    write_tree(files, out)
    (out / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="notes.txt"):
        write_tree(files, out)
    with pytest.raises(OutputError, match="--force does not change this"):  # never touched
        write_tree({**files, "c/extra.h": "/* generated */\n"}, out, force=True)
    assert (out / "notes.txt").read_text() == "mine" and not (out / "c/extra.h").exists()
    (out / "notes.txt").unlink()
    write_tree({**files, "c/extra.h": "/* generated */\n"}, out)
    assert (out / "c/extra.h").is_file()
    # stale generated files are removed on regeneration
    r = write_tree(files, out)
    assert r.removed == ["c/extra.h"] and not (out / "c/extra.h").exists()
    # a hand-edited generated file is refused
    p = out / "c" / "ctsm_f32.c"
    p.write_text(p.read_text() + "/* edit */\n")
    with pytest.raises(OutputError, match="edited"):
        write_tree(files, out)
    assert p.read_text().endswith("/* edit */\n")  # untouched
    assert write_tree(files, out, force=True).changed  # --force replaces an edited file
    assert p.read_text() == files["c/ctsm_f32.c"]


def test_writer_refuses_unmanaged_directory_and_files(tmp_path: Path) -> None:
    files = render_c(default_design())
    d = tmp_path / "src"
    d.mkdir()
    (d / "main.c").write_text("int main(void) { return 0; }\n")
    with pytest.raises(OutputError, match="main.c"):
        write_tree(files, d)
    assert sorted(os.listdir(d)) == ["main.c"]
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(OutputError, match="not a directory"):
        write_tree(files, f, force=True)
    for rel in ("../evil.c", "/abs.c", "a/../../b", MANIFEST):
        with pytest.raises(OutputError):
            write_tree({rel: "x"}, tmp_path / "bad")
    empty = tmp_path / "empty"
    empty.mkdir()
    assert write_tree(files, empty).changed


def test_writer_failure_keeps_old_tree(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    files = render_c(default_design())
    out = tmp_path / "gen"
    write_tree(files, out)
    before = {p: (out / p).read_bytes() for p in files}
    real = os.fsync
    calls = {"n": 0}

    def failing(fd: int) -> None:
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError("disk full")
        real(fd)

    monkeypatch.setattr(os, "fsync", failing)
    with pytest.raises(OutputError, match="disk full"):
        write_tree({**files, "c/ctsm_f32.c": "changed\n"}, out)
    assert {p: (out / p).read_bytes() for p in files} == before
    assert sorted(os.listdir(tmp_path)) == ["gen"]


def test_explicit_variant_with_other_prefix(tmp_path: Path) -> None:
    """Another design (explicit reaching update, prefix att) generates, compiles, verifies."""
    from designer.design import Controller, Design, Module

    d = Design(controller=Controller(reaching_update="explicit"), module=Module(c_prefix="att"))
    write_tree(render_c(d), tmp_path / "g")
    report = verify(d, tmp_path / "g", n=1800, seed=2)
    assert report.ok, report.table()
