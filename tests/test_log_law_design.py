"""``designer log`` with a design file made for a law (``designer init --law px4_cascade``) and
``--controller`` naming a law (``px4_cascade``) or the simulator's controller (``px4``).

The flight logs are ../shared/data/ulog's (skipped, with the reason, when absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

from designer.cli import main
from designer.flightlog.replay import simulated_controller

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


def test_controller_takes_the_laws_name_or_the_simulators() -> None:
    assert simulated_controller("px4_cascade", "sih") == "px4"
    assert simulated_controller("px4", "sih") == "px4"
    assert simulated_controller("bssmc", "rigid") == "bssmc"
    assert simulated_controller("ctsmbaadc", "sih") == "ctsmbaadc"
    with pytest.raises(ValueError, match="'sih' plant preset") as exc:
        simulated_controller("nope", "sih")
    assert "px4_cascade" in str(exc.value) and "rigid" not in str(exc.value)


def _mission(design: Path, capsys, controller: str) -> tuple[int, str, str]:  # noqa: ANN001
    """`designer log STOCK --mission --design design --controller controller`: (rc, out,
    err)."""
    capsys.readouterr()
    rc = main(["log", str(STOCK), "--mission", "--design", str(design),
               "--controller", controller])
    got = capsys.readouterr()
    return rc, got.out, got.err


@needs_logs
def test_log_mission_refuses_an_unknown_controller_naming_the_plant(tmp_path: Path,
                                                                   capsys) -> None:
    rc, _, err = _mission(_init(tmp_path / "px4.toml", "px4_cascade"), capsys, "nope")
    assert rc == 2 and "--controller nope" in err and "'sih' plant preset" in err
    assert "'rigid' plant" not in err


@needs_logs
def test_log_mission_flies_px4_cascade_by_the_laws_name(tmp_path: Path, capsys) -> None:
    """``--controller px4_cascade`` flies the simulator's ``px4``: the same table."""
    design = _init(tmp_path / "px4.toml", "px4_cascade")
    rc, by_law, _ = _mission(design, capsys, "px4_cascade")
    assert rc == 0 and "(px4, sih plant preset" in by_law and "| hover |" in by_law
    rc, by_sim, _ = _mission(design, capsys, "px4")
    assert rc == 0 and by_sim == by_law


@needs_logs
def test_log_mission_flies_a_rival_at_the_rules_bandwidth(tmp_path: Path, capsys,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """``--controller tc`` with a design that leaves tc's omega to the equal-effort rule flies
    the rule's (was: refused, "its bandwidth omega is given from outside the law"); stderr says
    which.  The rule's tuning is stood in for here (its own tests run it); what is tested is
    that its omega reaches the flight."""
    import numpy as np

    from designer.flightlog import replay

    asked = []

    def rule(design, name, setup):  # noqa: ANN001, ANN202
        asked.append((name, setup.label))
        return np.array([1.5, 1.2, 1.1]) if name == "tc" else None

    monkeypatch.setattr(replay, "tuned_omega", rule)
    rc, out, err = _mission(_init(tmp_path / "d.toml", None), capsys, "tc")
    assert rc == 0 and "(tc, sih plant preset" in out and "| hover |" in out
    assert asked == [("tc", "judged")]
    assert "tc flies the equal-effort rule's omega = 1.5 / 1.2 / 1.1 rad/s" in err
