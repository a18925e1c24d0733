"""Scale-out on Dask: a two-worker LocalCluster (worker processes, scheduler on loopback) gives
the same Monte-Carlo numbers as one process, bit for bit, and so does `designer tune`'s real
evaluation (checks + Monte-Carlo of the generated C)."""

from __future__ import annotations

import math

import pytest

from designer.design import default_design
from designer.sim.montecarlo import MonteCarloSpec, dask_client, run_montecarlo
from designer.sim.run import plant_config
from designer.tune import TuneSpec, run_tune

pytest.importorskip("distributed")
# one worker: the module's LocalCluster (two Dask worker processes, each importing the
# package) is started once, not once on each xdist worker
pytestmark = pytest.mark.xdist_group("dask")


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as c:
        yield c


def test_local_cluster_is_two_processes_on_loopback(client) -> None:
    info = client.scheduler_info()
    assert info["address"].startswith("tcp://127.0.0.1:")
    workers = info["workers"]
    assert len(workers) == 2
    assert all(w.startswith("tcp://127.0.0.1:") for w in workers)
    pids = set(client.run(lambda: __import__("os").getpid()).values())
    assert len(pids) == 2 and __import__("os").getpid() not in pids


def test_montecarlo_on_two_workers_equals_in_process(client, tmp_path) -> None:
    d = default_design()
    # two chunks per controller (CHUNK = 250), the realistic plant's noise on, 1 s flights
    spec = MonteCarloSpec(scenario="load", controllers=("ctsmbaadc", "px4"), duration=1.0,
                          base=plant_config("rigid"))
    here = run_montecarlo(d, 300, seed=3, spec=spec)
    there = run_montecarlo(d, 300, seed=3, spec=spec, client=client, out_dir=tmp_path)
    assert there == here
    assert (tmp_path / "montecarlo.md").is_file()
    # and the numbers are those of the flights, not of a constant: another seed differs
    other = run_montecarlo(d, 300, seed=4, spec=spec, client=client)
    c = "ctsmbaadc"
    assert other["controllers"][c]["ise"]["roll"] != here["controllers"][c]["ise"]["roll"]


def test_worker_count_does_not_change_the_result(client) -> None:
    d = default_design()
    spec = MonteCarloSpec(scenario="hover", controllers=("ctsmbaadc",), duration=0.5)
    one = run_montecarlo(d, 260, seed=1, spec=spec, workers=1)
    threads = run_montecarlo(d, 260, seed=1, spec=spec, workers=2)
    cluster = run_montecarlo(d, 260, seed=1, spec=spec, client=client)
    assert one == threads == cluster


def test_tune_in_process_equals_two_dask_workers(client, checks_once) -> None:
    """Checks + Monte-Carlo of the generated C, tiny (the start and 2 candidates, 3 flights x
    1 s, the limit-cycle hovers 8 s at 3 noise seeds), in process and on the 2-worker
    LocalCluster: the same candidates, the same numbers (in process, the start design's check
    rows are those computed once for the session; the workers run every check)."""
    d = default_design()
    spec = TuneSpec(plant="rigid", budget=2, batch=2, flights=3, duration=1.0, seed=2)
    here = run_tune(d, spec)
    there = run_tune(d, spec, client=client)
    assert [c.params for c in here.candidates] == [c.params for c in there.candidates]
    for a, b in zip([here.start] + here.candidates, [there.start] + there.candidates,
                    strict=True):
        assert a.evaluation["rejected"] == b.evaluation["rejected"]
        assert a.evaluation["mc"] == b.evaluation["mc"] and a.score == b.score
        assert a.evaluation.get("cycles_by_seed") == b.evaluation.get("cycles_by_seed")
    ev = here.start.evaluation
    assert ev["rejected"] is None and set(ev["mc"]) == {"hover", "load"}
    assert len(ev["checks"]) >= 11 and len(ev["cycles"]) == 3
    assert len(ev["cycles_by_seed"]) == spec.hover_seeds == 3  # noise seeds 2, 3, 4
    assert math.isclose(here.start.score["J"], 1.2)


def test_simulate_montecarlo_on_a_scheduler_address(client, tmp_path, monkeypatch,
                                                    checks_once) -> None:
    """`designer simulate --montecarlo N --scheduler ADDRESS` (an existing cluster, here the
    LocalCluster's scheduler on loopback): the same montecarlo.json as without it."""
    import json

    from designer.cli import main

    addr = client.scheduler.address
    base = ["simulate", "--scenario", "hover", "--controllers", "ctsmbaadc", "--no-plots",
            "-q", "--montecarlo", "6", "--seed", "2"]
    assert main(base + ["--out", str(tmp_path / "here")]) == 0
    assert main(base + ["--out", str(tmp_path / "there"), "--scheduler", addr]) == 0
    here, there = (json.loads((tmp_path / d / "montecarlo.json").read_text())
                   for d in ("here", "there"))
    assert here == there and here["n"] == 6
    import designer.sim.montecarlo as mc

    monkeypatch.setattr(mc, "CONNECT_TIMEOUT", "1s")
    assert main(base + ["--out", str(tmp_path / "none"), "--scheduler",
                        "tcp://127.0.0.1:9"]) == 2
