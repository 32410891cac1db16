import json

import pytest

from studies.drift import main, misses_until, target_ratios


def test_misses_until_counts_to_the_first_scoring_at_the_level():
    run = {"outcomes": [0, 0, 1, 0, 1, 1], "k_eval": [0, 2, 4, 6], "esr": [0.1, 0.5, 0.95, 0.99]}
    assert misses_until(run, 0.9) == (3, True)
    assert misses_until(run, 0.05) == (0, True)
    assert misses_until(run, 0.999) == (3, False)


def test_target_ratios_compare_each_adaptation_with_the_baselines_of_its_scenario():
    def row(scenario, variant, to_90, after):
        return {
            "scenario": scenario,
            "variant": variant,
            "misses_to_90": to_90,
            "misses_after": after,
        }

    summary = {
        "rows": [
            row("step-delay", "none", 10, 40),
            row("step-delay", "restart", 60, 80),
            row("step-delay", "transfer", 15, 20),
            row("bucket", "transfer", 5, 5),  # no baselines: no ratio
        ]
    }
    (t,) = target_ratios(summary)
    assert (t["scenario"], t["variant"]) == ("step-delay", "transfer")
    assert t["to_90_vs_restart"] == 0.25 and t["after_vs_none"] == 0.5
    assert t["floor_vs_none"] is None  # no unchanged cell to read the target against
    # With a stationary continuation: its misses over the same throws against none's.
    summary["rows"].append(row("stationary", "none", 0, 10))
    (t,) = target_ratios(summary)
    assert t["floor_vs_none"] == 0.25


def test_the_study_runs_end_to_end_on_a_tiny_budget(tmp_path):
    argv = ["--scenarios", "bucket", "stationary", "--variants", "none", "restart", "transfer"]
    argv += ["transfer-known"]
    argv += ["--before", "12", "--after", "6", "--refit-every", "6", "--eval-every", "3"]
    argv += ["--eval-contexts", "3", "--false-alarm-throws", "100", "--workers", "1"]
    argv += ["--out", str(tmp_path)]
    assert main(argv) == 0
    folder = tmp_path / "drift"
    table = (folder / "table.md").read_text()
    assert "| bucket | transfer | 1 |" in table and "| stationary | none | 1 |" in table
    assert "| stationary | restart" not in table
    assert "(the floor) |" in table and "| bucket | transfer |" in table.split("(the floor)")[1]
    assert "| bucket | transfer-known | 1 |" in table
    assert "| bucket | transfer | " in table.split("target <= 0.25")[1]
    data = json.loads((folder / "runs.json").read_text())
    assert len(list(folder.glob("run-*.json"))) == 5
    assert len(data["runs"]) == 5 and all(r["change_at"] == 13 for r in data["runs"])
    assert all(len(r["outcomes"]) == 6 and r["k_eval"] == [0, 3, 6] for r in data["runs"])
    summary = json.loads((folder / "summary.json").read_text())
    # The phase's 12 throws are all before the warmup: the 6 stationary ones are tested.
    assert summary["false_alarms"]["stationary_throws"] == 6
    assert (folder / "drift-esr.png").stat().st_size > 0
    # Summarising again from the stored runs gives the same table.
    assert main([*argv, "--from-runs", str(folder)]) == 0
    assert (folder / "table.md").read_text() == table


def test_the_loops_test_and_compared_tests_may_be_banks(tmp_path):
    from studies.drift import parse_detector

    assert parse_detector("0.25:9") == (0.25, 9.0)
    assert parse_detector("0.25,0.05:9") == ((0.25, 0.05), 9.0)
    with pytest.raises(SystemExit, match="'0.25;9'"):
        parse_detector("0.25;9")
    argv = ["--scenarios", "step-delay", "--variants", "none", "--before", "12", "--after", "6"]
    argv += ["--refit-every", "6", "--eval-every", "3", "--eval-contexts", "3"]
    argv += ["--false-alarm-throws", "50", "--workers", "1", "--out", str(tmp_path)]
    with pytest.raises(SystemExit, match="'bad'"):
        main([*argv, "--test", "bad"])
    assert main([*argv, "--test", "0.25,0.05:9", "--detectors", "0.25,0.05:9", "0.25:9"]) == 0
    table = (tmp_path / "drift" / "detectors.md").read_text()
    assert "| 0.25, 0.05 | 9 |" in table and "| 0.25 | 9 |" in table
