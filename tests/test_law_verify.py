"""`designer verify` of a law's tree checks every copy of the core: each copy's own design hash
(as designer/verify.py does for the paper's core), and a copy byte-identical to one already
flown shares its results instead of being flown again."""

from __future__ import annotations

from pathlib import Path

import pytest

from designer.cli import main
from designer.codegen import generate_law_files
from designer.codegen.output import write_tree
from designer.design import default_design
from designer.law_verify import verify_law
from designer.laws import get

LAW = "px4_cascade"  # no bandwidth from the equal-effort rule: nothing to tune first


def _tree(tmp: Path) -> tuple[Path, str]:
    write_tree(generate_law_files(get(LAW), default_design()), tmp / "g")
    copy = next(p for p in (tmp / "g" / "px4").rglob(f"{LAW}_f32.c"))
    return tmp / "g", copy.relative_to(tmp / "g").as_posix()


def test_the_module_s_byte_identical_copy_shares_the_results(tmp_path: Path) -> None:
    gen, copy = _tree(tmp_path)
    report = verify_law(default_design(), get(LAW), gen, n=300)
    assert report.ok, report.table()
    mine = [c for c in report.comparisons if c.source == copy]
    first = [c for c in report.comparisons if c.source == f"c/{LAW}_f32.c"]
    assert mine and all(c.same_as == f"c/{LAW}_f32.c" for c in mine)
    assert [c.max_err for c in mine] == [c.max_err for c in first]
    assert any(n.startswith(f"{copy}: byte-identical to c/{LAW}_f32.c") for n in report.notes)


def test_a_copy_with_another_design_hash_is_named(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    gen, copy = _tree(tmp_path)
    d = default_design()
    src = gen / copy
    text = src.read_text()
    assert f"design hash {d.digest()}" in text
    src.write_text(text.replace(f"design hash {d.digest()}", "design hash 0123456789ab", 1))
    report = verify_law(d, get(LAW), gen, n=300)
    assert not report.ok
    assert (f"{copy}: generated from design hash 0123456789ab, not this design's "
            f"{d.digest()}; regenerate") in report.problems
    # the other copies carry the design's hash: only the tampered one is named
    assert sum("generated from design hash" in p for p in report.problems) == 1
    # and, its bytes now differing, it is flown on its own (not shared)
    assert all(not c.same_as for c in report.comparisons if c.source == copy)
    # designer verify says so too, and fails (the edit is also the manifest's)
    capsys.readouterr()
    assert main(["verify", str(gen), "--cases", "300"]) == 1
    out = capsys.readouterr().out
    assert f"{copy}: generated from design hash 0123456789ab" in out
