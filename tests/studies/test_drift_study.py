import json

from studies.drift import main, misses_until


def test_misses_until_counts_to_the_first_scoring_at_the_level():
    run = {"outcomes": [0, 0, 1, 0, 1, 1], "k_eval": [0, 2, 4, 6], "esr": [0.1, 0.5, 0.95, 0.99]}
    assert misses_until(run, 0.9) == (3, True)
    assert misses_until(run, 0.05) == (0, True)
    assert misses_until(run, 0.999) == (3, False)


def test_the_study_runs_end_to_end_on_a_tiny_budget(tmp_path):
    argv = ["--scenarios", "bucket", "stationary", "--variants", "none", "restart", "transfer"]
    argv += ["--before", "12", "--after", "6", "--refit-every", "6", "--eval-every", "3"]
    argv += ["--eval-contexts", "3", "--false-alarm-throws", "100", "--workers", "1"]
    argv += ["--out", str(tmp_path)]
    assert main(argv) == 0
    folder = tmp_path / "drift"
    table = (folder / "table.md").read_text()
    assert "| bucket | transfer | 1 |" in table and "| stationary | none | 1 |" in table
    assert "| stationary | restart" not in table
    data = json.loads((folder / "runs.json").read_text())
    assert len(list(folder.glob("run-*.json"))) == 4
    assert len(data["runs"]) == 4 and all(r["change_at"] == 13 for r in data["runs"])
    assert all(len(r["outcomes"]) == 6 and r["k_eval"] == [0, 3, 6] for r in data["runs"])
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["false_alarms"]["stationary_throws"] == 18
    assert (folder / "drift-esr.png").stat().st_size > 0
    # Summarising again from the stored runs gives the same table.
    assert main([*argv, "--from-runs", str(folder)]) == 0
    assert (folder / "table.md").read_text() == table
