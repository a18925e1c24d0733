"""`designer verify` sees everything (issue 12 item 4): the manifest's hash of every file, and
every copy of the C core compiled and compared, the PX4 module's copy (the one that flies)
included."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest

from designer.cli import main
from designer.codegen import generate_files
from designer.codegen.output import MANIFEST, manifest_text, read_manifest, write_tree
from designer.design import default_design, design_to_toml, load_design

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")

N = "20"  # cases per comparison: the point here is which files are seen, not accuracy
PX4_CORE = "px4/ctsm_att_control/ctsm_f32.c"


def copy(generated: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "out"
    shutil.copytree(generated, dst, symlinks=True)
    return dst


def verify(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    code = main(["verify", *args, "-n", N])
    cap = capsys.readouterr()
    return code, cap.out + cap.err


def test_pristine_tree_passes_and_every_core_is_compared(
        generated: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, text = verify(capsys, str(generated))
    assert code == 0, text
    for core in ("c/ctsm_f32.c", "c/ctsm_f64.c", PX4_CORE):
        assert f"{core} (f" in text and "vs casadi" in text, text
    assert text.count(": PASS: every entry within its allowance") == 6, text
    assert "EXCEEDS" not in text and "verify: PASSED" in text


def _one_byte_edit(path: Path) -> None:
    data = bytearray(path.read_bytes())
    k = len(data) // 2
    data[k] = ord("X") if data[k] != ord("X") else ord("Y")
    path.write_bytes(bytes(data))


def _generated_files() -> list[str]:
    """Every file `designer generate` writes for the built-in design (and the manifest)."""
    return sorted([*generate_files(default_design()), MANIFEST])


@pytest.mark.parametrize("rel", _generated_files())
def test_one_byte_edit_of_any_file_fails_naming_it(
        rel: str, generated: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = copy(generated, tmp_path)
    _one_byte_edit(out / rel)
    code, text = verify(capsys, str(out))
    assert code == 1, text
    assert rel in text and "verify: FAILED" in text and "Traceback" not in text


def test_one_ulp_constant_change_fails_naming_the_file(
        generated: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = copy(generated, tmp_path)
    core = out / "c" / "ctsm_f64.c"
    text = core.read_text()
    pi = repr(math.pi)  # 3.141592653589793, the shortest repr: its neighbour is 1 ulp away
    assert pi in text
    core.write_text(text.replace(pi, repr(math.nextafter(math.pi, 4.0)), 1))
    code, text = verify(capsys, str(out))
    assert code == 1 and "c/ctsm_f64.c: sha256" in text, text


def test_sign_flip_in_the_px4_copy_fails_even_with_a_consistent_manifest(
        generated: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The copy that flies is compiled and compared, not only hashed."""
    out = copy(generated, tmp_path)
    core = out / PX4_CORE
    text = core.read_text()
    # the f32 core's sign(v): by selects (v > 0 ? 1 : ...), or (v > 0) - (v < 0)
    flipped = text.replace(" > 0.0f) - (", " < 0.0f) - (").replace("(v > 0.0f) ? 1.0f",
                                                                 "(v < 0.0f) ? 1.0f")
    assert flipped != text
    core.write_text(flipped)
    files = {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*")
             if p.is_file() and p.name != MANIFEST}
    (out / MANIFEST).write_text(manifest_text(files))  # hashes agree with the edit
    code, text = verify(capsys, str(out))
    assert code == 1, text
    lines = [ln for ln in text.splitlines() if " vs " in ln and (": PASS: " in ln
                                                                 or ": FAIL: " in ln)]
    assert len(lines) == 6
    assert all((": FAIL: " in ln) == ln.startswith(PX4_CORE) for ln in lines), text
    assert any(ln.startswith(PX4_CORE) for ln in lines)


def test_custom_prefix_needs_design_and_passes_with_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = design_to_toml(default_design()).replace('c_prefix = "ctsm"', 'c_prefix = "att"')
    (tmp_path / "att.toml").write_text(src)
    design = load_design(tmp_path / "att.toml")
    out = tmp_path / "g"
    write_tree(generate_files(design), out)
    code, text = verify(capsys, str(out))
    assert code == 2 and '"att"' in text and "--design FILE" in text, text
    code, text = verify(capsys, str(out), "--design", str(tmp_path / "att.toml"))
    assert code == 0, text
    assert "px4/ctsm_att_control/att_f32.c (f32)" in text


def test_other_design_same_prefix_names_both_fixes(
        generated: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "o.toml").write_text(
        design_to_toml(default_design()).replace("L = 1.2", "L = 1.3"))
    code, text = verify(capsys, str(generated), "--design", str(tmp_path / "o.toml"))
    assert code == 2 and "--design FILE" in text and "regenerate" in text


def test_foreign_file_is_a_note_and_missing_manifest_fails(
        generated: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = copy(generated, tmp_path)
    (out / "notes.txt").write_text("mine")
    code, text = verify(capsys, str(out))
    assert code == 0 and "note: notes.txt: not generated" in text, text
    (out / MANIFEST).unlink()
    code, text = verify(capsys, str(out))
    assert code == 1 and MANIFEST in text and "verify: FAILED" in text
    assert read_manifest(out) is None
