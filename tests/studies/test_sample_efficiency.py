from __future__ import annotations

import json

import numpy as np
import pytest

from studies import sample_efficiency as se


def test_study_runs_end_to_end_on_a_tiny_budget(tmp_path):
    figures = tmp_path / "figs"
    argv = ["--presets", "paper", "gp-ucb", "--seeds", "2", "--throws", "10", "--eval-every",
            "5", "--eval-contexts", "12", "--batch", "5", "--workers", "1",
            "--out", str(tmp_path), "--figures", str(figures)]  # fmt: skip
    assert se.main(argv) == 0
    folder = tmp_path / "sample-efficiency-projectile"
    runs = json.loads((folder / "runs.json").read_text())
    assert len(runs) == 2 * 2 * 2
    assert len(list((folder / "runs").glob("*.json"))) == 8
    for r in runs:
        assert all(0.0 <= e <= 1.0 for e in r["esr"])
        assert set(r["outcomes"]) <= {0, 1}
    seq = [r for r in runs if r["protocol"] == "sequential"]
    assert all(r["n_train"] == [5, 10] and len(r["outcomes"]) == 10 for r in seq)
    paper = [r for r in runs if r["protocol"] == "paper"]
    # 5 random, then (5 greedy + 5 exploratory) until 10 trained, then 5 greedy.
    assert all(r["n_train"] == [5, 10] and len(r["outcomes"]) == 20 for r in paper)
    summary = json.loads((folder / "summary.json").read_text())
    assert set(summary) == {"sequential/paper", "sequential/gp-ucb", "paper/paper", "paper/gp-ucb"}
    table = (folder / "table.md").read_text()
    assert table.count("\n") == 2 + 4
    for name in ("esr.png", "misses.png", "table.txt", "command.txt"):
        assert (figures / f"projectile-{name}").stat().st_size > 0
    # Summarising the saved runs again gives the same table.
    again = tmp_path / "again"
    se.main(["--presets", "paper", "gp-ucb", "--from-runs", str(folder / "runs.json"),
             "--out", str(again)])  # fmt: skip
    assert (again / "sample-efficiency-projectile" / "table.md").read_text() == table


def test_runs_are_reproducible_and_share_contexts_across_methods():
    a = se.run_sequential("gp-ucb", "projectile", 3, 10, 5, 8, 1)
    b = se.run_sequential("gp-ucb", "projectile", 3, 10, 5, 8, 1)
    assert a["esr"] == b["esr"] and a["outcomes"] == b["outcomes"]
    cell = se.make_cell("projectile", 3)
    assert np.array_equal(se.eval_contexts(cell, 3, 8), se.eval_contexts(cell, 3, 8))


def test_summary_figures_follow_the_curves():
    runs = [
        {"esr": [0.5, 0.92, 0.995], "n_train": [10, 20, 30], "outcomes": [0, 1, 1, 0],
         "seconds": 1.0, "failed_refits": 0},
        {"esr": [0.7, 0.88, 0.985], "n_train": [10, 20, 30], "outcomes": [1, 1, 1, 1],
         "seconds": 3.0, "failed_refits": 0},
    ]  # fmt: skip
    s = se.summarise(runs)
    assert s["to_90"] == 20 and s["to_99"] == 30
    assert s["mean"].tolist() == pytest.approx([0.6, 0.9, 0.99])
    assert s["misses_mean"].tolist() == [0.5, 0.5, 0.5, 1.0]
    assert s["seconds_mean"] == 2.0 and s["seeds"] == 2
    assert np.isnan(s["esr_50"]) and np.isnan(s["misses_100"])


def test_preset_specs_pass_options_and_paper_presets_pick_the_paper_rows():
    from studies.common import parse_preset

    assert parse_preset("gp-ucb") == ("gp-ucb", {})
    assert parse_preset("gp-ucb:kappa=2,kernel=rbf,warm_maxiter=50") == (
        "gp-ucb",
        {"kappa": 2, "kernel": "rbf", "warm_maxiter": 50},
    )
    assert parse_preset("paper:epsilon=0.2") == ("paper", {"epsilon": 0.2})
    with pytest.raises(SystemExit, match="'kappa' in 'gp-ucb:kappa'"):
        parse_preset("gp-ucb:kappa")
    cfg = se.SampleEfficiencyConfig(presets=("paper", "gp-ucb:kappa=2"), paper_presets=("paper",))
    rows = {(t["protocol"], t["preset"]) for t in se.tasks_for(cfg)}
    more = se.SampleEfficiencyConfig(
        presets=("paper",), protocols=("paper",), seeds=3, first_seed=10
    )
    assert [t["seed"] for t in se.tasks_for(more)] == [10, 11, 12]
    assert rows == {("sequential", "paper"), ("sequential", "gp-ucb:kappa=2"), ("paper", "paper")}
    from bothrow import Controller

    name, options = parse_preset("gp-ucb:kappa=0.5,kernel=rbf")
    ctrl = Controller.preset(name, seed=0, **options)
    assert ctrl.acquisition.kappa == 0.5 and ctrl.model.kernel == "rbf"
    from bothrow.errors import InvalidInput

    with pytest.raises(InvalidInput, match="unknown option.*kappa_typo"):
        se.run_sequential("gp-ucb:kappa_typo=1", "projectile", 1, 2, 1, 2, 1)


def test_unknown_protocol_is_refused(tmp_path):
    with pytest.raises(SystemExit, match="protocol"):
        se.main(["--protocols", "daily", "--out", str(tmp_path)])


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_runs(tmp_path):
    distributed = pytest.importorskip("distributed")
    from studies.common import run_all

    tasks = [dict(protocol="sequential", preset="gp-ucb", cell_name="projectile", seed=s,
                  throws=10, every=5, n_eval=6, repeats=1) for s in (0, 1)]  # fmt: skip
    local = run_all(se.run_task, tasks, workers=1, progress=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True) as cluster:
        remote = run_all(se.run_task, tasks, scheduler=cluster.scheduler_address, progress=False)
    for x, y in zip(local, remote, strict=True):
        assert x["esr"] == y["esr"] and x["outcomes"] == y["outcomes"]
