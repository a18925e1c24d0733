"""The law seam's own bookkeeping: the one rule of which rows a rule outside the law computes
(``Law.rule_rows``), and the file a user law was loaded from (``loading.source_of``,
``loading.registered``), which the simulator uses instead of scanning ``sys.modules``."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from designer import laws
from designer.laws import loading
from designer.laws.loading import init_toml, load
from designer.sim import cstep

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "pd_law.py"


@pytest.fixture(autouse=True)
def _own_registry(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(laws, "USER_LAWS", {})


def _design(tmp: Path, section: str = "", law: str = "tc") -> Path:
    (tmp / "design.toml").write_text(init_toml(tmp / "design.toml", law) + section)
    return tmp / "design.toml"


def test_rule_rows_a_rival_s_omega_unless_the_design_sets_it(tmp_path: Path) -> None:
    d, law = load(_design(tmp_path))
    assert law is laws.LAWS["tc"] and law.rule_rows(d) == ("omega",)
    d, law = load(_design(tmp_path, "omega = [5.0, 5.0, 5.0]\n"))
    assert law.rule_rows(d) == ()
    # PX4's cascade and the example PD law have no omega row: nothing for a rule to give
    assert laws.LAWS["px4_cascade"].rule_rows(d) == ()
    assert loading.resolve(str(EXAMPLE)).rule_rows(d) == ()


def test_the_file_a_user_law_came_from_is_recorded(tmp_path: Path) -> None:
    shutil.copy(EXAMPLE, tmp_path / "pd_law.py")
    d, law = load(_design(tmp_path, law=str(tmp_path / "pd_law.py")))
    assert d.law == "pd_law.py"
    assert loading.source_of(law) == (tmp_path / "pd_law.py").resolve()
    assert loading.source_of(laws.LAWS["tc"]) is None
    assert loading.registered(d) is None  # loaded, not registered yet
    flown = cstep.design_law(d)  # loads the file again and registers that law
    assert flown.name == "pd" and loading.registered(d) is flown
    assert loading.source_of(flown) == loading.source_of(law)
    assert cstep.design_law(d) is flown  # the registered one reused, not imported again
    # another file of the same law: not the registered one
    other = tmp_path / "b"
    other.mkdir()
    shutil.copy(EXAMPLE, other / "pd_law.py")
    d2, law2 = load(_design(other, law=str(other / "pd_law.py")))
    assert loading.registered(d2) is None and law2 is not law
