import json

from studies.compare_runs import main


def _write(folder, runs, summary):
    (folder / "runs").mkdir(parents=True)
    (folder / "runs" / "a.json").write_text(json.dumps(runs))
    (folder / "summary.json").write_text(json.dumps(summary))
    (folder / "config.json").write_text(json.dumps({"out": str(folder), "seeds": 2}))


def test_equal_results_with_other_timings_and_folders_compare_equal(tmp_path, capsys):
    nan = float("nan")
    _write(tmp_path / "b", {"esr": [0.5, nan], "seconds": 3.0}, {"x": {"fit_ms": 1}})
    _write(tmp_path / "c", {"esr": [0.5, nan], "seconds": 9.0}, {"x": {"fit_ms": 7}})
    assert main([str(tmp_path / "b"), str(tmp_path / "c")]) == 0
    assert "3 of 3 files equal" in capsys.readouterr().out


def test_a_result_one_ulp_away_is_a_difference(tmp_path, capsys):
    _write(tmp_path / "b", {"esr": [0.5, 0.75]}, {})
    _write(tmp_path / "c", {"esr": [0.5, 0.7500000000000001]}, {})
    assert main([str(tmp_path / "b"), str(tmp_path / "c")]) == 1
    out = capsys.readouterr().out
    assert "DIFFERENT" in out and "runs/a.json" in out
