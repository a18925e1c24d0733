"""run_simulation tunes (and records in tuning.md / results.json) only the rivals it flies
whose bandwidth omega the equal-effort rule gives: not a rival left out of the run, nor one
whose omega the design's section of the law sets."""

from __future__ import annotations

import json
from dataclasses import replace

from designer.design import default_design
from designer.sim import metrics as M
from designer.sim.controllers import RIVALS
from designer.sim.run import run_simulation

D = default_design()
SCENARIO = ('[scenario]\nname = "short"\nduration = 0.5\n'
            'initial_attitude = [5.0, 0.0, 0.0]\n')  # test_sim_run's: its tuning cache is shared


def test_a_rival_whose_omega_the_design_sets_is_not_tuned(tmp_path):
    sc = tmp_path / "short.toml"
    sc.write_text(SCENARIO)
    d = replace(D, law_values=(("tc.omega", (2.0, 2.5, 1.5)),))
    res = run_simulation(d, [str(sc)], ["ctsmbaadc", "tc"], tmp_path / "out", plots=False)
    assert res.tuning == {}
    assert "No tuned rival in this run." in (tmp_path / "out" / "tuning.md").read_text()
    assert json.loads((tmp_path / "out" / "results.json").read_text())["tuning"] is None


def test_only_the_rivals_flown_are_in_the_tuning_record(tmp_path):
    sc = tmp_path / "short.toml"
    sc.write_text(SCENARIO)
    d = replace(D, law_values=(("tc.omega", (2.0, 2.5, 1.5)),))
    res = run_simulation(d, [str(sc)], ["ctsmbaadc", "bssmc", "tc"], tmp_path / "out",
                         plots=False)
    g = res.tuning["short"]
    assert set(g.omega) == set(g.achieved_ise) == set(g.achieved_settling) == {"bssmc"}
    text = (tmp_path / "out" / "tuning.md").read_text()
    assert f"| {M.label('bssmc')} |" in text
    for c in RIVALS:
        if c != "bssmc":
            assert f"| {M.label(c)} |" not in text, c
    doc = json.loads((tmp_path / "out" / "results.json").read_text())
    assert set(doc["tuning"]["short"]["omega"]) == {"bssmc"}
