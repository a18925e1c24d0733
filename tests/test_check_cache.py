"""The check cache (designer.analysis.runner, on designer.cache): a hit gives the rows
run_checks gives; any change of the design, the generator version or the checks' source is a
miss; a damaged entry is recomputed; --no-cache (use_cache=False) always runs the checks;
`designer generate` reads the cache."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from conftest import with_section

import designer.analysis
import designer.analysis.runner as runner
import designer.cache as cache
from designer.analysis.result import CheckResult, Verdict
from designer.cli import main
from designer.design import default_design


@pytest.fixture
def counted(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> list:
    """run_checks replaced by a fast stand-in that counts its calls; the cache in tmp_path."""
    monkeypatch.setenv("DESIGNER_CACHE", str(tmp_path / "cache"))
    calls: list = []

    def fake(design):
        calls.append(design.digest())
        return [CheckResult("Fake", Verdict.WARN, f"k1 {design.controller.k1[0]:g}", "rule",
                            "fix")]

    monkeypatch.setattr(designer.analysis, "run_checks", fake)
    return calls


def test_real_rows_round_trip(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("DESIGNER_CACHE", str(tmp_path))
    d = default_design()
    rows, hit = runner.cached_checks(d)
    assert not hit
    again, hit = runner.cached_checks(d)
    assert hit and again == rows == designer.analysis.run_checks(d)
    assert len(again) == len(designer.analysis.CHECKS)


def test_hit_miss_and_bypass(counted: list) -> None:
    d = default_design()
    assert runner.cached_checks(d)[1] is False and len(counted) == 1
    rows, hit = runner.cached_checks(d)
    assert hit and len(counted) == 1 and rows[0].value == "k1 40"
    other = with_section(d, "controller", k1=(41.0, 30.0, 30.0))
    rows, hit = runner.cached_checks(other)
    assert not hit and rows[0].value == "k1 41" and len(counted) == 2
    assert runner.cached_checks(d, use_cache=False)[1] is False and len(counted) == 3
    # a different source file name (same content) of a design is the same design
    assert runner.cached_checks(dataclasses.replace(d, source="elsewhere.toml"))[1] is True


def test_generator_version_and_source_change_are_misses(counted: list,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    d = default_design()
    runner.cached_checks(d)
    key = runner.check_key(d)
    import designer.codegen.render as render

    monkeypatch.setattr(render, "GENERATOR_VERSION", render.GENERATOR_VERSION + ".1")
    assert runner.check_key(d) != key
    assert runner.cached_checks(d)[1] is False and len(counted) == 2
    monkeypatch.undo()
    monkeypatch.setattr(cache, "source_hash", lambda: "0" * 64)
    assert runner.check_key(d) != key


def test_source_hash_sees_a_changed_check(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pkg = tmp_path / "pkg"
    (pkg / "analysis").mkdir(parents=True)
    f = pkg / "analysis" / "discrete.py"
    f.write_text("THRESHOLD = 0.1\n")
    monkeypatch.setattr(cache, "_package_roots", lambda: [pkg])
    cache.source_hash.cache_clear()
    try:
        before = cache.source_hash()
        f.write_text("THRESHOLD = 0.2\n")
        cache.source_hash.cache_clear()
        assert cache.source_hash() != before
    finally:
        cache.source_hash.cache_clear()


def test_damaged_entry_is_recomputed(counted: list) -> None:
    d = default_design()
    runner.cached_checks(d)
    path = runner.checks_dir() / f"{runner.check_key(d)}.json"
    for text in ("", "{not json", json.dumps({"checks": [{"check": "x"}]}),
                 json.dumps({"checks": [{"check": "x", "verdict": "MAYBE", "value": "",
                                         "rule": "", "fix": ""}]})):
        path.write_text(text)
        rows, hit = runner.cached_checks(d)
        assert not hit and rows[0].check == "Fake"
    assert runner.cached_checks(d)[1] is True


def test_generate_reads_the_cache_and_no_cache_bypasses_it(counted: list, tmp_path: Path,
                                                           capsys) -> None:
    assert main(["generate", "-o", str(tmp_path / "a")]) == 0
    assert len(counted) == 1
    assert main(["generate", "-o", str(tmp_path / "b")]) == 0
    assert len(counted) == 1  # the cached rows
    assert main(["generate", "--no-cache", "-o", str(tmp_path / "c")]) == 0
    assert len(counted) == 2
    capsys.readouterr()


def test_cached_fail_still_refuses(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                   capsys) -> None:
    monkeypatch.setenv("DESIGNER_CACHE", str(tmp_path / "cache"))
    calls = []

    def failing(design):
        calls.append(1)
        return [CheckResult("Hurwitz (manifold)", Verdict.FAIL, "bad", "rule", "fix")]

    monkeypatch.setattr(designer.analysis, "run_checks", failing)
    for out in ("a", "b"):
        assert main(["generate", "-o", str(tmp_path / out)]) == 1
        assert "check failed: Hurwitz (manifold)" in capsys.readouterr().err
        assert not (tmp_path / out).exists()
    assert len(calls) == 1


def test_check_always_runs_and_keeps_its_rows_for_generate(counted: list, tmp_path: Path,
                                                          capsys) -> None:
    """`designer check` runs the checks whatever the cache holds, and a `generate` after it
    reads the rows it kept instead of running them again."""
    assert main(["check"]) == 0
    assert main(["check"]) == 0
    assert len(counted) == 2  # never read from the cache
    assert main(["generate", "-o", str(tmp_path / "a")]) == 0
    assert len(counted) == 2  # the rows check kept
    capsys.readouterr()


def test_simulate_and_report_read_the_cache_and_no_cache_bypasses_it(counted: list,
                                                                     tmp_path: Path,
                                                                     capsys) -> None:
    sc = tmp_path / "short.toml"
    sc.write_text('[scenario]\nname = "short"\nduration = 0.2\n'
                  'initial_attitude = [5.0, 0.0, 0.0]\n')
    sim = ["simulate", "--scenario", str(sc), "--controllers", "ctsmbaadc", "--plant",
           "ideal-rigid", "--no-plots", "-q", "--out", str(tmp_path / "s")]
    assert main(sim) == 0 and len(counted) == 1
    assert main(sim) == 0 and len(counted) == 1  # the cached rows
    assert main([*sim, "--no-cache"]) == 0 and len(counted) == 2
    assert main(["report", "--out", str(tmp_path / "s")]) == 0 and len(counted) == 2
    assert main(["report", "--out", str(tmp_path / "s"), "--no-cache"]) == 0
    assert len(counted) == 3
    capsys.readouterr()
