import json

import numpy as np
import pytest

from studies.physics import main, make_world, scoring_points


def test_scoring_points_are_dense_then_sparse():
    assert scoring_points(25, 5, 10) == [0, 1, 2, 3, 4, 5, 10, 20]
    assert scoring_points(30, 30, 10) == list(range(31))


def test_worlds_are_seeded_and_differ():
    a, b, c = make_world("prior", 1), make_world("prior", 1), make_world("prior", 2)
    assert a.config == b.config and a.config != c.config
    assert make_world("mismatch", 1).config.move.profile == "minimum-jerk"


def test_the_study_runs_end_to_end_on_a_tiny_budget(tmp_path):
    argv = ["--worlds", "prior", "rim", "--presets", "gp-phys-sides", "gp", "--seeds", "1"]
    argv += ["--throws", "3", "--dense", "2", "--eval-every", "1", "--eval-contexts", "4"]
    argv += ["--rim-repeats", "2", "--workers", "1", "--out", str(tmp_path)]
    assert main(argv) == 0
    folder = tmp_path / "physics"
    table = (folder / "table.md").read_text()
    assert "| prior | gp-phys-sides | 1 |" in table and "| rim | gp | 1 |" in table
    summary = json.loads((folder / "summary.json").read_text())
    for s in summary.values():
        assert s["n_train"] == [0, 1, 2, 3]
        assert 0.0 <= s["ceiling"] <= 1.0 and np.all(np.asarray(s["mean"]) <= 1.0)
    assert (folder / "physics.png").stat().st_size > 0
    assert len(list((folder / "runs").glob("*.json"))) == 4
    # A physics run records the doubted account's odds after each throw; gp has none.
    phys = json.loads((folder / "runs" / "prior-gp-phys-sides-0.json").read_text())
    plain = json.loads((folder / "runs" / "prior-gp-0.json").read_text())
    assert len(phys["log_doubt_odds"]) == 3 and plain["log_doubt_odds"] == []


def test_doubt_trace_replays_the_study_runs_training(tmp_path, capsys):
    from studies.doubt_trace import main as trace_main
    from studies.physics import run_world

    run = run_world("prior", "gp-phys:particles=64", 0, 4, 1, 4, 3, 2, (0.105, 0.135))
    assert trace_main(["--presets", "gp-phys:particles=64", "--seeds", "0", "--throws", "4"]) == 0
    row = [line for line in capsys.readouterr().out.splitlines() if "| prior |" in line][0]
    # The same throws as the scored run: the same successes, and its last odds.
    assert f"| {sum(o == 1 for o in run['outcomes'])}/4 |" in row
    final = float(row.split("|")[6])
    assert final == pytest.approx(run["log_doubt_odds"][-1], abs=0.006)
    with pytest.raises(SystemExit, match="not physics-informed"):
        trace_main(["--presets", "gp", "--throws", "1"])


def test_greedy_spread_refits_the_replayed_runs_throws(capsys):
    from studies.greedy_spread import main as spread_main

    argv = ["--preset", "gp-phys:particles=64", "--seed", "0", "--at", "2", "--fits", "2"]
    argv += ["--predict-particles", "4", "--reference", "256", "--eval-contexts", "4"]
    assert spread_main(argv) == 0
    out = capsys.readouterr().out
    assert out.startswith("truth: bucket_near ")
    own = float(out.split("the run's model ESR ")[1].split(";")[0])
    again = float(out.split("refitted once more ")[1].split()[0])
    fits = out.split("4 prediction particles: ESR mean ")[1]
    assert 0.0 <= own <= 1.0 and 0.0 <= again <= 1.0 and "2 fits)" in fits
    assert "reference (256 particles): bucket_near " in out
    with pytest.raises(SystemExit):
        spread_main(["--world", "rim"])


def _run(n_train, esr, seed):
    return {
        "n_train": n_train,
        "esr": esr,
        "outcomes": [1, 0, 1, 1],
        "ceiling": 0.9,
        "seconds": 1.0,
        "decide_seconds": 0.1,
        "fit_seconds": 0.1,
        "failed_refits": 0,
        "seed": seed,
    }


def test_runs_scored_on_different_schedules_are_summarised_at_their_shared_points():
    from studies.physics import summarise

    a = _run([0, 1, 2, 3, 4], [0.1, 0.2, 0.3, 0.4, 0.5], 0)
    b = _run([0, 1, 2, 4], [0.3, 0.4, 0.5, 0.7], 1)
    out = summarise([a, b])
    np.testing.assert_array_equal(out["n_train"], [0, 1, 2, 4])
    np.testing.assert_allclose(out["mean"], [0.2, 0.3, 0.4, 0.6])
    # A column is a score every run has, never an earlier one carried forward.
    c = _run([0, 5, 10], [0.1, 0.5, 0.9], 0)
    d = _run([0, 10], [0.3, 0.7], 1)
    out = summarise([c, d])
    assert out["esr_0"] == pytest.approx(0.2) and out["esr_10"] == pytest.approx(0.8)
    assert np.isnan(out["esr_5"])


def test_the_tables_last_column_says_where_a_row_ends_if_not_at_the_header():
    from studies.physics import summarise, table

    long = summarise([_run([0, 10, 20, 40], [0.1, 0.5, 0.9, 0.95], s) for s in (0, 1)])
    # Runs of 40 throws and of 30: their last shared scoring is at 20.
    mixed = summarise(
        [
            _run([0, 10, 20, 40], [0.1, 0.5, 0.9, 0.95], 0),
            _run([0, 10, 20, 30], [0.2, 0.4, 0.8, 0.9], 1),
        ]
    )
    rows = table({"prior/a": long, "prior/b": mixed}, 40).splitlines()
    assert "| ESR@40 |" in rows[0]
    assert "0.950" in rows[2] and "(at" not in rows[2]
    assert "0.850 [" in rows[3] and "(at 20) |" in rows[3]


def test_paired_differences_are_taken_seed_by_seed_on_the_seeds_both_ran():
    from studies.physics import paired

    def run(preset, seed, esr, misses):
        r = _run([0, 10], esr, seed)
        r.update(world="prior", preset=preset, outcomes=[0] * misses + [1] * (30 - misses))
        return r

    runs = [
        run("a", 0, [0.1, 0.5], 4),
        run("a", 1, [0.3, 0.9], 6),
        run("b", 0, [0.1, 0.7], 3),
        run("b", 1, [0.3, 0.9], 4),
        run("b", 2, [0.9, 0.9], 0),  # a seed only one preset ran is left out
    ]
    text = paired(runs, "a", "b")
    rows = {line.split("|")[3].strip(): line for line in text.splitlines() if "| prior |" in line}
    assert set(rows) == {"misses /30", "ESR@0", "ESR@10"}  # no 100 throws were thrown
    assert "| prior | 2 | misses /30 | 5.0000 | 3.5000 | -1.5000 [" in rows["misses /30"]
    assert "| 0.7000 | 0.8000 | +0.1000 [+0.0000, +0.2000] |" in rows["ESR@10"]
    assert "+0.0000 [+0.0000, +0.0000]" in rows["ESR@0"]


def test_paired_takes_two_presets_that_ran(tmp_path, capsys):
    import json

    from studies.physics import main

    with pytest.raises(SystemExit):
        main(["--paired", "gp-phys", "--out", str(tmp_path)])
    assert "--paired takes two presets" in capsys.readouterr().err
    r = _run([0, 10], [0.1, 0.5], 0)
    r.update(world="prior", preset="a")
    path = tmp_path / "a.json"
    path.write_text(json.dumps(r))
    args = ["--from-runs", str(path), "--out", str(tmp_path), "--paired", "a", "b"]
    with pytest.raises(SystemExit, match="no runs of preset 'b'"):
        main(args)
