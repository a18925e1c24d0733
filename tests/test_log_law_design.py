"""``designer log`` with a design file made for a law (``designer init --law px4_cascade``).

The flight logs are ../shared/data/ulog's (skipped, with the reason, when absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

from designer.cli import main

ULOG = Path(__file__).resolve().parents[2] / "shared" / "data" / "ulog"
STOCK = ULOG / "sih_stock.ulg.xz"
needs_logs = pytest.mark.skipif(not STOCK.exists(), reason=f"{STOCK} absent (../shared not here)")


def _init(path: Path, law: str | None) -> Path:
    assert main(["init", *(["--law", law] if law else []), str(path)]) == 0
    return path


@needs_logs
def test_log_reads_a_law_design_as_check_does(tmp_path: Path, capsys) -> None:
    """The law's section is read, not refused; the torques in N m are the frame's (the same
    default vehicle as a design without a law)."""
    law_design = _init(tmp_path / "px4.toml", "px4_cascade")
    plain = _init(tmp_path / "plain.toml", None)
    capsys.readouterr()
    assert main(["log", str(STOCK), "--design", str(law_design)]) == 0
    with_law = capsys.readouterr()
    assert "unknown section" not in with_law.err and "torque TV [N m/s]" in with_law.out
    assert main(["log", str(STOCK), "--design", str(plain)]) == 0
    assert capsys.readouterr().out == with_law.out
