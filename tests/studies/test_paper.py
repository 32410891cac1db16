import json

import numpy as np

from studies import paper


def test_paper_study_end_to_end_tiny(tmp_path, capsys):
    code = paper.main(
        [
            "--seeds",
            "2",
            "--datasets",
            "2",
            "--batch",
            "20",
            "--epsilons",
            "0.0",
            "0.2",
            "--folds",
            "2",
            "--workers",
            "1",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    out = tmp_path / "paper-projectile"
    for name in [
        "command.txt",
        "config.json",
        "runs.json",
        "summary.json",
        "fig2_esr.png",
        "fig2_esr_true.png",
        "table1.md",
        "table1.json",
    ]:
        assert (out / name).exists(), name
    runs = json.loads((out / "runs.json").read_text())
    assert len(runs) == 4
    assert all(r["n_train"] == [20, 40] for r in runs)
    ceilings = dict(json.loads((out / "ceilings.json").read_text())["projectile"])
    assert all(r["ceiling"] == ceilings[r["seed"]] for r in runs)
    summary = json.loads((out / "summary.json").read_text())
    for s in summary.values():
        assert 0.0 < s["esr_true"]["ceiling"] <= 1.0
        assert s["esr_true"]["of_ceiling"] == s["esr_true"]["final_mean"] / s["esr_true"]["ceiling"]
    table = json.loads((out / "table1.json").read_text())
    assert [row["neurons"] for row in table][-1] == "70, 80"
    assert all(0.0 <= row["mean"] <= 1.0 for row in table)
    assert "Table I" in capsys.readouterr().out


def test_ceiling_only_scores_the_contexts_of_the_greedy_throws(tmp_path, capsys):
    argv = ["--ceiling-only", "--seeds", "1", "--datasets", "2", "--batch", "3", "--workers", "1",
            "--out", str(tmp_path)]  # fmt: skip
    assert paper.main(argv) == 0
    assert "| projectile | 0 |" in capsys.readouterr().out
    assert not (tmp_path / "paper-projectile" / "runs.json").exists()
    cell = paper.make_cell("projectile", seed=0)
    batches = paper.context_batches(cell, 0, 2, 3)
    # The stream a run draws from: initial, then (scored, training) per dataset.
    stream = cell.space.context.sample(np.random.default_rng([0, 1]), 15)[:, 0]
    assert np.array_equal(np.concatenate(batches), stream)
    scored = np.concatenate(batches[1::2])
    expected = float(np.mean(paper.ceiling(cell, scored, 0, paper.TRUE_ESR_REPEATS)))
    saved = json.loads((tmp_path / "paper-projectile" / "ceilings.json").read_text())
    assert saved == {"projectile": [[0, expected]]}


def test_roc_auc_hand_values():
    y = np.array([0, 0, 1, 1])
    assert paper.roc_auc(y, np.array([0.1, 0.4, 0.35, 0.8])) == 0.75
    assert paper.roc_auc(y, np.array([0.1, 0.2, 0.3, 0.4])) == 1.0
    assert paper.roc_auc(y, np.array([0.5, 0.5, 0.5, 0.5])) == 0.5


def test_first_reach():
    n = np.array([50, 100, 150])
    assert paper.first_reach(n, np.array([0.5, 0.91, 0.95]), 0.9) == 100
    assert np.isnan(paper.first_reach(n, np.array([0.5, 0.6, 0.7]), 0.9))
