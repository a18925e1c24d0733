"""The compile cache of `designer verify` (issue 20 item 7): each distinct core compiled once
per content and reused, any changed byte a miss, a damaged or foreign entry rebuilt, an
unwritable cache only a loss of time; and verify's fast paths (the C driven on arrays, casadi
through its buffers) give what the plain ones give."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import designer.build as build
from designer.build import CController, cached_shared, shared_key, translation_unit
from designer.design import default_design
from designer.law import OUTPUTS, build_graphs, params_vector
from designer.verify import evaluate, random_cases, run_c, verify

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")

N = 60  # cases per comparison: the cache is under test here, not the accuracy
PX4_CORE = "px4/ctsm_att_control/ctsm_f32.c"


@pytest.fixture
def compiles(monkeypatch: pytest.MonkeyPatch) -> list[Path]:
    """Every compiler run of the cache, by source file (compile_shared is what runs gcc)."""
    seen: list[Path] = []
    real = build.compile_shared

    def counting(c_file, out, *args, **kwargs):  # noqa: ANN001, ANN202
        seen.append(Path(c_file))
        return real(c_file, out, *args, **kwargs)

    monkeypatch.setattr(build, "compile_shared", counting)
    return seen


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    root = tmp_path / "cache"
    monkeypatch.setenv("DESIGNER_CACHE", str(root))
    return root / "verify"


def _core(generated: Path, tmp_path: Path) -> Path:
    """A private copy of the f32 core and its header."""
    d = tmp_path / "src"
    d.mkdir()
    for name in ("ctsm_f32.c", "ctsm_f32.h"):
        shutil.copy(generated / "c" / name, d / name)
    return d / "ctsm_f32.c"


def test_second_verify_compiles_nothing_and_the_px4_copy_is_shown_identical(
        generated: Path, cache: Path, compiles: list[Path]) -> None:
    first = verify(default_design(), generated, n=N)
    assert first.ok, first.table()
    assert len(compiles) == 2  # f32 and f64: the PX4 copy has the f32 core's bytes
    assert "compiled cores: 0 from the cache, 2 built" in first.table()
    compiles.clear()
    second = verify(default_design(), generated, n=N)
    assert compiles == [], compiles
    text = second.table()
    assert second.ok and "compiled cores: 2 from the cache, 0 built" in text, text
    assert f"{PX4_CORE}: byte-identical to c/ctsm_f32.c" in text
    for ref in ("casadi", "numpy"):
        assert f"{PX4_CORE} (f32) vs {ref}: PASS" in text, text
    px4 = [c for c in second.comparisons if c.source == PX4_CORE]
    assert len(px4) == 2 and all(c.same_as == "c/ctsm_f32.c" for c in px4)
    assert [(c.reference, c.blocks) for c in px4] == \
        [(c.reference, c.blocks) for c in second.comparisons if c.source == "c/ctsm_f32.c"]
    assert [c.blocks for c in first.comparisons] == [c.blocks for c in second.comparisons]


def test_every_byte_of_the_core_and_its_header_is_in_the_key(generated: Path) -> None:
    files = translation_unit(generated / "c" / "ctsm_f32.c")
    assert set(files) == {"ctsm_f32.c", "ctsm_f32.h"}
    base = shared_key(files, "ctsm_f32.c")
    rng = np.random.default_rng(0)
    for name, data in files.items():
        for k in {0, len(data) - 1, *rng.integers(0, len(data), 200).tolist()}:
            changed = bytearray(data)
            changed[k] ^= 0x01
            assert shared_key({**files, name: bytes(changed)}, "ctsm_f32.c") != base, (name, k)
    assert shared_key(files, "ctsm_f32.c", opt="-O1") != base
    assert shared_key(files, "ctsm_f32.c", extra=("-ffast-math",)) != base


def test_changed_byte_is_a_miss_and_the_original_still_a_hit(
        generated: Path, tmp_path: Path, compiles: list[Path]) -> None:
    src, folder = _core(generated, tmp_path), tmp_path / "cache"
    a = cached_shared(src, folder)
    assert not a.hit and a.stored and len(compiles) == 1
    assert cached_shared(src, folder).hit and len(compiles) == 1
    text = src.read_text()
    src.write_text(text.replace("/*", "/* ", 1))  # one byte more, in a comment
    b = cached_shared(src, folder)
    assert not b.hit and b.key != a.key and len(compiles) == 2
    header = src.with_suffix(".h")
    src.write_text(text)
    header.write_text(header.read_text() + "\n")  # a byte of the header
    c = cached_shared(src, folder)
    assert not c.hit and c.key not in (a.key, b.key) and len(compiles) == 3
    header.write_text(header.read_text()[:-1])
    again = cached_shared(src, folder)
    assert again.hit and again.path == a.path and len(compiles) == 3


def test_compiled_from_a_private_copy_and_errors_name_the_source(
        generated: Path, tmp_path: Path) -> None:
    src = _core(generated, tmp_path)
    src.with_suffix(".h").unlink()  # a missing header: not read from anywhere else
    with pytest.raises(build.BuildError) as exc:
        cached_shared(src, tmp_path / "cache")
    assert str(src.parent) in str(exc.value) and "ctsm_f32.h" in str(exc.value)


@pytest.mark.parametrize("damage", ["truncated", "garbage", "entry", "foreign", "no-library"])
def test_damaged_or_foreign_entry_is_rebuilt(
        generated: Path, tmp_path: Path, compiles: list[Path], damage: str) -> None:
    src, folder = _core(generated, tmp_path), tmp_path / "cache"
    a = cached_shared(src, folder)
    entry = folder / f"{a.key}.json"
    if damage == "truncated":
        a.path.write_bytes(a.path.read_bytes()[:1000])
    elif damage == "garbage":
        data = bytearray(a.path.read_bytes())
        data[len(data) // 2] ^= 0xFF
        a.path.write_bytes(bytes(data))
    elif damage == "entry":
        entry.write_text("{not json")
    elif damage == "foreign":
        doc = json.loads(entry.read_text())
        entry.write_text(json.dumps({**doc, "key": "0" * 64}))
    else:
        a.path.unlink()
    b = cached_shared(src, folder)
    assert not b.hit and b.stored and len(compiles) == 2
    assert b.path != a.path  # a new name: a process holding the old one is not affected
    ctrl = CController(b.path, "f32")
    assert ctrl.init() == build.OK
    assert cached_shared(src, folder).hit and len(compiles) == 2
    if damage in ("truncated", "garbage"):
        assert not a.path.exists()  # the damaged library is removed


def test_unwritable_cache_still_verifies(
        generated: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        compiles: list[Path]) -> None:
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the cache folder should be")  # root cannot write in it
    monkeypatch.setenv("DESIGNER_CACHE", str(blocker))
    report = verify(default_design(), generated, n=N)
    text = report.table()
    assert report.ok, text
    assert "cannot be written: built in a temporary folder" in text and len(compiles) == 2
    assert blocker.read_text().startswith("a file")
    lib = cached_shared(generated / "c" / "ctsm_f64.c", blocker / "verify",
                        fallback=tmp_path / "fb")
    assert not lib.stored and lib.path.is_relative_to(tmp_path / "fb")


def test_run_c_is_the_step_by_step_loop(generated: Path, tmp_path: Path) -> None:
    """verify's array-driven run of P_step gives bit for bit what stepping a CController one
    case at a time gives."""
    design = default_design()
    cases = random_cases(design, 300, seed=3).rounded("f32")
    lib = cached_shared(generated / "c" / "ctsm_f32.c", tmp_path / "cache").path
    params = params_vector(design)
    status, xn, y = run_c(CController(lib, "f32"), params, cases)
    ctrl = CController(lib, "f32")
    assert ctrl.init(params) == build.OK
    for k in range(cases.n):
        ctrl.x = cases.x[k]
        ctrl.initialized = bool(cases.initialized[k])
        ctrl.step(cases.q[k], cases.omega[k], cases.q_sp[k], float(cases.dt[k]),
                  bool(cases.landed[k]))
        assert status[k] == ctrl.last_status
        assert np.array_equal(xn[k], ctrl.x), k
        assert np.array_equal(y[k], ctrl.output_vector()), k
    assert y.shape == (cases.n, OUTPUTS.size)


def test_evaluate_is_casadis_own_evaluation() -> None:
    design = default_design()
    g = build_graphs(design)
    cases = random_cases(design, 200, seed=4, graphs=g)
    (x_init,) = evaluate(g.init, [cases.q, cases.omega])
    assert np.array_equal(x_init, np.array(g.init.map(cases.n)(cases.q.T, cases.omega.T)).T)
    derived = np.array(g.derive(ca.DM(params_vector(design)))).ravel()
    n, z3 = cases.n, np.zeros((3, cases.n))
    xn, y = g.step.map(n)(cases.x.T, cases.q.T, cases.omega.T, cases.q_sp.T, cases.dt[None, :],
                          z3, z3, z3, z3, np.zeros((1, n)), np.repeat(derived[:, None], n, 1))
    a, b = evaluate(g.step, [cases.x, cases.q, cases.omega, cases.q_sp, cases.dt, z3.T, z3.T,
                             z3.T, z3.T, np.zeros(n), np.broadcast_to(derived, (n, len(derived)))])
    assert np.array_equal(a, np.array(xn).T) and np.array_equal(b, np.array(y).T)
