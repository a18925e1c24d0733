"""`designer generate` cannot lose anything (issue 12 item 3).

Refused outputs leave everything as it was; a file the manifest does not list is never
touched, --force or not; a lock refuses a concurrent run into the same directory (two real
processes); a run killed between its two renames is undone by the next run, and leftovers of
killed runs are cleaned (the crash state is created by hand, and by real SIGKILLs).
"""

from __future__ import annotations

import fcntl
import hashlib
import multiprocessing as mp
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from designer.cli import main
from designer.codegen import generate_files
from designer.codegen.output import (
    MANIFEST,
    OutputError,
    lock_path,
    read_manifest,
    write_tree,
)
from designer.design import default_design

SRC = str(Path(__file__).parents[1])


@pytest.fixture(scope="module")
def files() -> dict[str, str]:
    return generate_files(default_design())


def listing(root: Path) -> dict[str, str]:
    """Every path under root (and root's own name) with a content hash."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root).as_posix()
        if p.is_symlink():
            out[rel] = "link:" + os.readlink(p)
        elif p.is_dir():
            out[rel] = "dir"
        else:
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def tree_is(out: Path, files: dict[str, str]) -> bool:
    """out holds exactly ``files`` and their manifest."""
    got = {p.relative_to(out).as_posix(): p.read_text() for p in out.rglob("*") if p.is_file()}
    manifest = got.pop(MANIFEST, None)
    return got == files and manifest is not None and read_manifest(out) is not None


def no_leftovers(parent: Path, name: str) -> bool:
    return not [n for n in os.listdir(parent) if n.startswith(f".{name}.")]


# ----------------------------------------------------------------------------- refusals


@pytest.mark.parametrize("spelling", [".", "", "./", "sub/..", "{cwd}", "{cwd}/."])
def test_o_current_directory_refused_and_untouched(spelling: str, tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    cwd = tmp_path / "work"
    (cwd / "sub").mkdir(parents=True)
    (cwd / "notes.txt").write_text("mine")
    monkeypatch.chdir(cwd)
    before = listing(tmp_path)
    for force in ([], ["--force"]):
        assert main(["generate", "-o", spelling.replace("{cwd}", str(cwd)), *force]) == 2
        err = capsys.readouterr().err
        assert "current directory" in err or "empty" in err, err
        assert "use --force" not in err
    assert listing(tmp_path) == before and Path.cwd() == cwd


def test_root_refused_at_once(capsys: pytest.CaptureFixture[str]) -> None:
    t0 = time.monotonic()
    assert main(["generate", "-o", "/", "--force"]) == 2
    assert time.monotonic() - t0 < 5.0  # no walk of the file system
    err = capsys.readouterr().err
    assert "root directory" in err and "use --force" not in err


def test_force_never_touches_a_file_the_manifest_does_not_list(
        tmp_path: Path, files: dict[str, str]) -> None:
    out = tmp_path / "out"
    write_tree(files, out)
    edited = out / "c" / "ctsm_f32.c"
    edited.write_text(edited.read_text() + "/* my fix */\n")
    foreign = {
        "notes.txt": lambda: (out / "notes.txt").write_text("mine"),
        "px4/ctsm_att_control/extra.cpp": lambda: (out / "px4/ctsm_att_control/extra.cpp")
        .write_text("int x;\n"),
        "c/empty/": lambda: (out / "c" / "empty").mkdir(),
        "link": lambda: (out / "link").symlink_to("/etc/hostname"),
    }
    for name, make in foreign.items():
        make()
        before = listing(tmp_path)
        for force in (False, True):
            with pytest.raises(OutputError, match="--force does not change this") as exc:
                write_tree(files, out, force=force)
            assert name in str(exc.value)
        assert listing(tmp_path) == before  # the foreign entry and the edited file untouched
        target = out / name.rstrip("/")
        target.rmdir() if name.endswith("/") else target.unlink()
    # only hand-edited generated files: refused without --force, replaced with it
    with pytest.raises(OutputError, match="edited by hand"):
        write_tree(files, out)
    assert edited.read_text().endswith("/* my fix */\n")
    assert write_tree(files, out, force=True).changed and tree_is(out, files)


def test_a_listed_path_replaced_by_a_link_is_foreign(tmp_path: Path,
                                                     files: dict[str, str]) -> None:
    out = tmp_path / "out"
    write_tree(files, out)
    (tmp_path / "mine.c").write_text("/* mine */\n")
    (out / "c" / "ctsm_f64.c").unlink()
    (out / "c" / "ctsm_f64.c").symlink_to(tmp_path / "mine.c")
    with pytest.raises(OutputError, match="c/ctsm_f64.c"):
        write_tree(files, out, force=True)
    assert (tmp_path / "mine.c").read_text() == "/* mine */\n"


def test_unmanaged_directory_refused_even_forced(tmp_path: Path, files: dict[str, str],
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """The issue's case: DIR/c/ctsm_f32.c of the user's own, no manifest, --force."""
    out = tmp_path / "out"
    (out / "c").mkdir(parents=True)
    (out / "c" / "ctsm_f32.c").write_text("/* my own controller */\n")
    before = listing(tmp_path)
    assert main(["generate", "-o", str(out), "--force"]) == 2
    err = capsys.readouterr().err
    assert "c/ctsm_f32.c" in err and "did not write" in err and "use --force" not in err
    assert listing(tmp_path) == before


def test_many_foreign_files_refused_quickly(tmp_path: Path, files: dict[str, str]) -> None:
    out = tmp_path / "out"
    for i in range(300):
        d = out / f"d{i % 30}"
        d.mkdir(parents=True, exist_ok=True)
        (d / f"f{i}").write_text("x")
    with pytest.raises(OutputError, match=r"\.\.\. and more") as exc:
        write_tree(files, out)
    assert str(exc.value).count("\n  ") <= 21


def test_a_file_added_during_the_run_is_kept(tmp_path: Path, files: dict[str, str],
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """Between the inspection and the first rename the user adds a file: nothing replaced."""
    out = tmp_path / "out"
    write_tree(files, out)
    new = {**files, "c/ctsm_f32.c": files["c/ctsm_f32.c"] + "/* v2 */\n"}
    real = os.rename

    def rename(src, dst):  # type: ignore[no-untyped-def]
        if Path(src) == out:
            (out / "late.txt").write_text("written while designer ran")
        return real(src, dst)

    monkeypatch.setattr(os, "rename", rename)
    with pytest.raises(OutputError, match="changed while designer was writing"):
        write_tree(new, out)
    monkeypatch.undo()
    assert (out / "late.txt").read_text() == "written while designer ran"
    assert (out / "c/ctsm_f32.c").read_text() == files["c/ctsm_f32.c"]
    assert no_leftovers(tmp_path, "out")


def test_failed_run_removes_the_parents_it_created(tmp_path: Path, files: dict[str, str],
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    real = os.open

    def fail(path, flags, *a, **k):  # type: ignore[no-untyped-def]
        if str(path).endswith(".lock"):
            raise OSError(30, "Read-only file system", str(path))
        return real(path, flags, *a, **k)

    monkeypatch.setattr(os, "open", fail)
    with pytest.raises(OutputError, match="Read-only file system"):
        write_tree(files, tmp_path / "new" / "deep" / "out")
    assert os.listdir(tmp_path) == []


# ----------------------------------------------------------------------------- the lock


def test_held_lock_refuses_with_a_clear_message(tmp_path: Path, files: dict[str, str]) -> None:
    out = tmp_path / "out"
    write_tree(files, out)
    before = listing(tmp_path)
    with open(lock_path(out), "w") as fh:  # another run (here: this test) holds the lock
        fh.write("12345\n")
        fh.flush()
        fcntl.flock(fh, fcntl.LOCK_EX)
        r = subprocess.run([sys.executable, "-m", "designer.cli", "generate", "-o", str(out),
                            "--force"], capture_output=True, text=True, timeout=300, cwd=SRC)
        assert r.returncode == 2, r.stderr
        assert "another `designer generate` (pid 12345)" in r.stderr and "Traceback" not in r.stderr
    os.unlink(lock_path(out))
    assert listing(tmp_path) == before
    assert not write_tree(files, out).changed  # a stale (unlocked) lock file is no obstacle


def _writer(out: str, files: dict[str, str], barrier, results, i: int) -> None:  # noqa: ANN001
    barrier.wait()
    try:
        write_tree(files, out)
        results[i] = "ok"
    except OutputError as exc:
        results[i] = "locked" if "another `designer generate`" in str(exc) else str(exc)


def test_two_processes_into_one_directory(tmp_path: Path) -> None:
    """Both start together on a large tree: one writes, the other is refused by the lock;
    the result is exactly one of the two trees, with nothing left over."""
    ctx = mp.get_context("fork")
    big = {f"d{i % 20}/f{i}.txt": f"{i}\n" * 200 for i in range(1500)}
    trees = [big, {k: v + "b\n" for k, v in big.items()}]
    out = tmp_path / "out"
    seen = []
    for _ in range(3):
        barrier = ctx.Barrier(2)
        results = ctx.Manager().dict()
        procs = [ctx.Process(target=_writer, args=(str(out), trees[i], barrier, results, i))
                 for i in range(2)]
        for p in procs:
            p.start()
        for p in procs:
            p.join(120)
            assert p.exitcode == 0
        outcome = sorted(results.values())
        assert set(outcome) <= {"ok", "locked"}, outcome
        assert "ok" in outcome
        seen += outcome
        assert any(tree_is(out, t) for t in trees)
        assert no_leftovers(tmp_path, "out")
    assert "locked" in seen  # the two runs did overlap


# ----------------------------------------------------------------------------- killed runs


def test_killed_between_the_renames_is_undone(tmp_path: Path, files: dict[str, str],
                                              capsys: pytest.CaptureFixture[str]) -> None:
    """The state a SIGKILL between `out -> .out.old-*` and `.out.tmp-* -> out` leaves."""
    out = tmp_path / "out"
    write_tree(files, out)

    def crash() -> None:
        os.rename(out, tmp_path / ".out.old-k1ll3d00")
        partial = tmp_path / ".out.tmp-part1al0"
        (partial / "c").mkdir(parents=True)
        (partial / "c" / "ctsm_f32.c").write_text("half")

    crash()
    r = write_tree(files, out)
    assert r.restored and r.cleaned == [".out.tmp-part1al0"] and not r.changed
    assert tree_is(out, files) and no_leftovers(tmp_path, "out")
    crash()  # the command line says what it did
    assert main(["generate", "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "put back" in err and ".out.tmp-part1al0" in err
    assert read_manifest(out) is not None and no_leftovers(tmp_path, "out")


def test_superseded_old_tree_removed(tmp_path: Path, files: dict[str, str]) -> None:
    """Killed after the second rename, before the old tree was deleted."""
    out = tmp_path / "out"
    write_tree(files, out)
    old = tmp_path / ".out.old-0ldtr3e0"
    (old / "c").mkdir(parents=True)
    (old / "c" / "ctsm_f32.c").write_text("old")
    r = write_tree(files, out)
    assert not r.restored and r.cleaned == [old.name] and not old.exists()
    assert tree_is(out, files)


def test_restored_tree_is_still_protected(tmp_path: Path, files: dict[str, str]) -> None:
    """A put-back tree is inspected like any other: a foreign file in it is refused."""
    out = tmp_path / "out"
    write_tree(files, out)
    (out / "notes.txt").write_text("mine")
    os.rename(out, tmp_path / ".out.old-abcdefgh")
    with pytest.raises(OutputError, match="notes.txt"):
        write_tree(files, out, force=True)
    assert (out / "notes.txt").read_text() == "mine"


_KILL_SCRIPT = """
import sys
from designer.codegen.output import write_tree
out, n = sys.argv[1], 0
print("looping", flush=True)
while True:
    n += 1
    write_tree({f"d{i % 10}/f{i}": f"{n} {i}\\n" * 50 for i in range(100)}, out)
    print(n, flush=True)
"""


def test_sigkill_at_random_times_never_loses_the_tree(tmp_path: Path) -> None:
    """Real SIGKILLs inside the write loop, each at a uniformly random point of a write (of a
    100-file tree in 10 folders, each file fsynced: once the first tree is written, after a
    random fraction of the time that one took), so every phase (the new tree, the renames,
    the old one's removal) is hit in proportion to its length: after the next run the tree
    is whole."""
    out = tmp_path / "out"
    rng = random.Random(12)
    for _ in range(8):
        p = subprocess.Popen([sys.executable, "-c", _KILL_SCRIPT, str(out)], cwd=SRC,
                             stdout=subprocess.PIPE, text=True)
        assert p.stdout is not None and p.stdout.readline() == "looping\n"
        t0 = time.perf_counter()
        assert p.stdout.readline() == "1\n"  # the first tree is written, the second begins
        time.sleep(rng.uniform(0.0, 1.0) * (time.perf_counter() - t0))
        p.send_signal(signal.SIGKILL)
        p.wait(30)
        p.stdout.close()
        r = write_tree({"x.txt": "after\n"}, out, force=True)
        assert tree_is(out, {"x.txt": "after\n"}), r
        assert no_leftovers(tmp_path, "out")
