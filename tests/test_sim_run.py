"""End to end: run_simulation writes tables and figures, write_report reads them."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from designer.design import default_design
from designer.sim.report import write_report
from designer.sim.run import run_simulation

D = default_design()


def test_run_simulation_and_report(tmp_path):
    sc = tmp_path / "short.toml"
    sc.write_text('[scenario]\nname = "short"\nduration = 1.5\n'
                  'initial_attitude = [10.0, 0.0, 0.0]\n'
                  '[scenario.load]\nmass = 0.117\nposition = [0.0, 0.225, 0.0]\n')
    out = tmp_path / "out"
    res = run_simulation(D, [str(sc)], ["ctsmbaadc", "px4"], out, seed=2, formats=("png",))
    assert (out / "table2_short.md").exists() and (out / "metrics.csv").exists()
    assert (out / "figures" / "short_disturbance.png").exists()
    rows = list(csv.DictReader((out / "table2_short.csv").open()))
    assert [r["controller"] for r in rows] == ["ctsmbaadc", "px4"]
    assert float(rows[0]["ise_roll"]) == res.metrics["short"]["ctsmbaadc"]["ise"][0]
    md = write_report(D, out, [{"name": "lemma1", "status": "pass", "value": 0.5385}])
    text = md.read_text()
    assert "lemma1" in text and "short_states" in text and "CTSMBAADC" in text
    page = (out / "report.html").read_text()
    assert "<table>" in page and "<img" in page


def test_report_without_results(tmp_path):
    md = write_report(D, tmp_path, None)
    assert "No simulation results" in md.read_text()


def test_run_simulation_backends_agree(tmp_path):
    # the compiled flights (default) against the numpy ones: every metric of the tables, and
    # the recorded trajectories the figures are drawn from
    sc = tmp_path / "steps.toml"
    sc.write_text('[scenario]\nname = "steps"\nduration = 2.0\n'
                  'initial_attitude = [10.0, -5.0, 8.0]\n'
                  '[scenario.load]\nmass = 0.117\nposition = [0.0, 0.225, 0.0]\n')
    names = ["ctsmbaadc", "px4", "bssmc", "tc", "anftsmc"]
    a = run_simulation(D, [str(sc)], names, tmp_path / "a", seed=3, plots=False,
                       precision="f64")  # the generated C in double: the oracle's precision
    b = run_simulation(D, [str(sc)], names, tmp_path / "b", seed=3, plots=False,
                       backend="numpy")
    for c in names:
        ma, mb = a.metrics["steps"][c], b.metrics["steps"][c]
        assert ma.keys() == mb.keys()
        for k in ma:
            assert ma[k] == pytest.approx(mb[k], rel=1e-9, abs=1e-9), (c, k)
        ta, tb = a.runs["steps"][c].traj, b.runs["steps"][c].traj
        for f in ("eta", "eta_dot", "torque", "applied", "d_ext"):
            np.testing.assert_allclose(getattr(ta, f), getattr(tb, f), rtol=0, atol=1e-9)
        assert (ta.d_hat is None) == (tb.d_hat is None)
    with pytest.raises(ValueError, match="backend"):
        run_simulation(D, [str(sc)], names, tmp_path / "c", backend="gpu")
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("plant", ["rigid", "euler", "ideal-rigid", "sih"])
def test_the_reports_name_the_plant_preset_flown(tmp_path, plant):
    """table2_*.md, tuning.md and report.md name the preset chosen (``--plant sih``: "sih plant
    preset"), not the model type (PlantConfig.kind: "rigid" for rigid, ideal-rigid and sih)."""
    sc = tmp_path / "short.toml"
    sc.write_text('[scenario]\nname = "short"\nduration = 0.5\n'
                  'initial_attitude = [5.0, 0.0, 0.0]\n')
    out = tmp_path / "out"
    res = run_simulation(D, [str(sc)], ["ctsmbaadc", "bssmc"], out, plant=plant, plots=False)
    label = f"{plant} plant preset"
    assert f"short ({label}, seed 0)" in (out / "table2_short.md").read_text()
    assert f"the plant ({label}) and the whole metric window" in (out / "tuning.md").read_text()
    assert res.plant_label == label
    assert f"Plant: {label}, seed 0." in write_report(D, out, None).read_text()
    # the rivals' tuning record names the preset tuned on too, not PlantConfig.kind
    assert res.tuning["short"].plant == label
    assert json.loads((out / "results.json").read_text())["tuning"]["short"]["plant"] == label
    over = run_simulation(D, [str(sc)], ["ctsmbaadc"], tmp_path / "over", plant=plant,
                          plant_overrides={"att_delay": 2}, plots=False)
    assert over.plant_label == f"{label} with att_delay overridden"
