import json
import subprocess
import sys

import pytest

from studies.staleness import learn_run, main


def test_the_study_runs_the_learn_command_itself(tmp_path):
    """The study's loop throws what ``bothrow learn`` throws for the same arguments (sync)."""
    argv = ["--cell", "sim:projectile", "--throws", "6", "--seed", "3", "--refit", "sync"]
    argv += ["--preset", "paper"]
    cmd = [sys.executable, "-c", "from bothrow.cli import main; main()", "learn"]
    cmd += [*argv, "--store", str(tmp_path / "cli.db"), "--quiet"]
    subprocess.run(cmd, check=True, capture_output=True)
    learn_run([*argv, "--store", str(tmp_path / "study.db")])
    from bothrow.store import Store

    with Store(str(tmp_path / "cli.db")) as a, Store(str(tmp_path / "study.db")) as b:
        ra, rb = a.throws(1), b.throws(1)
        assert a.run(1).config == b.run(1).config
    assert [(r.context, r.action, r.outcome) for r in ra] == [
        (r.context, r.action, r.outcome) for r in rb
    ]


def test_unknown_variant_is_refused(tmp_path):
    with pytest.raises(SystemExit, match="unknown variant 'fast'"):
        main(["--variants", "fast", "--out", str(tmp_path)])


def test_the_study_runs_end_to_end_on_a_tiny_budget(tmp_path):
    argv = ["--variants", "sync", "sync-every-8", "--seeds", "1", "--throws", "9", "--last", "4"]
    argv += ["--eval-contexts", "3", "--out", str(tmp_path)]
    assert main(argv) == 0
    folder = tmp_path / "staleness"
    runs = json.loads((folder / "runs.json").read_text())
    assert [r["variant"] for r in runs] == ["sync", "sync-every-8"]
    sync, every = runs
    assert sync["refits"] == 9 and sync["model_n"] == list(range(9))
    assert every["refits"] == 1 and every["model_n"] == [0] * 8 + [8]
    assert all(0.0 <= r["esr_end"] <= 1.0 and r["waits"] == 0 for r in runs)
    # Without catch-up (synchronous refits) the next decision's policy is the final model's.
    assert all(r["esr_next"] == r["esr_end"] for r in runs)
    table = (folder / "table.md").read_text()
    assert (folder / "staleness.png").stat().st_size > 0
    assert "| sync | 1 |" in table and "| sync-every-8 | 1 |" in table
    # The synchronous variants are bit-reproducible, and summarising again gives the same table.
    again = tmp_path / "again"
    assert main([*argv[:-1], str(again)]) == 0
    rerun = json.loads((again / "staleness" / "runs.json").read_text())
    keep = ("outcomes", "model_n", "esr_end", "success_last")
    assert [{k: r[k] for k in keep} for r in rerun] == [{k: r[k] for k in keep} for r in runs]
    assert main([*argv, "--from-runs", str(folder)]) == 0
    assert (folder / "table.md").read_text() == table
