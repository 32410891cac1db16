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
    table = json.loads((out / "table1.json").read_text())
    assert [row["neurons"] for row in table][-1] == "70, 80"
    assert all(0.0 <= row["mean"] <= 1.0 for row in table)
    assert "Table I" in capsys.readouterr().out


def test_roc_auc_hand_values():
    y = np.array([0, 0, 1, 1])
    assert paper.roc_auc(y, np.array([0.1, 0.4, 0.35, 0.8])) == 0.75
    assert paper.roc_auc(y, np.array([0.1, 0.2, 0.3, 0.4])) == 1.0
    assert paper.roc_auc(y, np.array([0.5, 0.5, 0.5, 0.5])) == 0.5


def test_first_reach():
    n = np.array([50, 100, 150])
    assert paper.first_reach(n, np.array([0.5, 0.91, 0.95]), 0.9) == 100
    assert np.isnan(paper.first_reach(n, np.array([0.5, 0.6, 0.7]), 0.9))
