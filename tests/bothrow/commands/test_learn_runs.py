import csv
import json
import signal
import subprocess
import sys

import pytest

from bothrow.cli import main
from bothrow.store import Store


def _learn(db, *extra):
    return main(
        [
            "learn",
            "--cell",
            "sim:projectile",
            "--preset",
            "paper",
            "--store",
            str(db),
            "--refit-every",
            "5",
            "--table-size",
            "5",
            "--quiet",
            *extra,
        ]
    )


def test_learn_then_resume_continues_the_run(tmp_path, capsys):
    db = tmp_path / "t.db"
    assert _learn(db, "--throws", "12", "--seed", "3", "--print-throws") == 0
    out = capsys.readouterr().out.splitlines()
    assert out == [line for line in out if line.startswith("throw 1 ")] and len(out) == 12
    assert _learn(db, "--resume", "--throws", "20") == 0
    err = capsys.readouterr().err
    assert "resumed run 1 at seq 13: re-trained on 12 known throws (12 stored" in err
    with Store(db) as st:
        recs = st.throws(1)
        info = st.run(1)
    assert [r.seq for r in recs] == list(range(1, 21))
    assert recs[12].model_n == 12  # the first resumed decision used the stored throws
    assert info.config["preset"] == "paper" and info.config["seed"] == 3
    assert info.config["throws"] == 12  # the stored config is the run's, not the resume's
    # A finished run has nothing left to do.
    assert _learn(db, "--resume", "--throws", "20") == 0
    assert "nothing to do" in capsys.readouterr().err


def test_learn_errors_are_clear(tmp_path, capsys):
    foreign = tmp_path / "foreign.db"
    foreign.write_text("not a database\n" * 10)
    assert _learn(foreign, "--throws", "3") == 1
    assert "not a bothrow throw log" in capsys.readouterr().err
    assert foreign.read_text() == "not a database\n" * 10
    Store(tmp_path / "empty.db").close()
    assert _learn(tmp_path / "empty.db", "--resume") == 1
    assert "nothing to resume" in capsys.readouterr().err
    assert main(["learn", "--cell", "sim:nowhere", "--store", str(tmp_path / "x.db")]) == 1
    assert "nowhere" in capsys.readouterr().err
    assert _learn(tmp_path / "x.db", "--throws", "-2") == 1
    assert "--throws -2" in capsys.readouterr().err


def test_runs_lists_exports_and_imports(tmp_path, capsys):
    db = tmp_path / "t.db"
    assert _learn(db, "--throws", "8") == 0
    capsys.readouterr()
    assert main(["runs", "--store", str(db)]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].split()[:3] == ["run", "started", "(UTC)"]
    assert table[1].split()[0] == "1" and "sim:projectile" in table[1] and " 8 " in table[1]
    assert main(["runs", "--store", str(db), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert rows[0]["throws"] == 8 and rows[0]["preset"] == "paper"
    assert rows[0]["successes"] + rows[0]["misses"] == 8
    path = tmp_path / "run1.csv"
    assert main(["runs", "--store", str(db), "--export", "1", str(path)]) == 0
    other = tmp_path / "other.db"
    assert main(["runs", "--store", str(other), "--import", str(path)]) == 0
    with Store(other) as st:
        assert st.n_throws(1) == 8
    # A malformed row: a clear error with its line number, nothing changed.
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    rows[3][rows[0].index("action.z")] = "1.5"
    with open(tmp_path / "bad.csv", "w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    capsys.readouterr()
    assert main(["runs", "--store", str(other), "--import", str(tmp_path / "bad.csv")]) == 1
    assert "bad.csv:4: action z=1.5" in capsys.readouterr().err
    with Store(other) as st:
        assert [r.id for r in st.runs()] == [1]
    assert main(["runs", "--store", str(tmp_path / "missing.db")]) == 1


@pytest.mark.slow
def test_demo_runs_end_to_end(tmp_path, capsys):
    out = tmp_path / "demo"
    code = main(
        ["demo", "--out", str(out), "--throws", "20", "--pace", "0", "--checkpoints", "2"]
        + ["--eval-throws", "10", "--preset", "paper"]
    )
    assert code == 0
    summary = json.loads((out / "demo.json").read_text())
    assert summary["throws"] == 20 and len(summary["checkpoints"]) == 3
    assert (out / "learning.png").stat().st_size > 1000
    assert (out / "uncertainty_map.png").stat().st_size > 1000
    with Store(out / "throws.db") as st:
        assert st.n_throws(1) == 20


def test_learn_bounds_staleness_and_runs_shows_the_time_split(tmp_path, capsys):
    db = tmp_path / "t.db"
    assert _learn(db, "--throws", "10", "--max-staleness", "3", "--refit-every", "1") == 0
    err = capsys.readouterr().err
    assert "backlog" in err and "/3, waited" in err and "time per throw (ms): decision" in err
    with Store(db) as st:
        recs = st.throws(1)
        assert st.run(1).config["max_staleness"] == 3
        assert st.run(1).config["staleness_fraction"] is None  # the absolute bound alone
    assert all(r.backlog is not None and r.backlog <= 3 for r in recs)
    assert main(["runs", "--store", str(db), "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert row["backlog_max"] <= 3 and row["commit_ms_mean"] > 0 and row["robot_ms_mean"] >= 0
    assert main(["runs", "--store", str(db)]) == 0
    assert "backlog mean/max" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        _learn(db, "--max-staleness", "-1")
    assert "--max-staleness '-1' must be >= 0" in capsys.readouterr().err
    for bad, why in (("2", "must be in (0, 1]"), ("1/0", "is not a number"), ("x", "is not a")):
        with pytest.raises(SystemExit):
            _learn(db, "--staleness-fraction", bad)
        assert f"--staleness-fraction {bad!r} {why}" in capsys.readouterr().err


def test_a_second_learner_on_a_leased_run_is_refused_before_it_throws(tmp_path, capsys):
    db = tmp_path / "t.db"
    cmd = [sys.executable, "-m", "bothrow.cli", "learn", "--cell", "sim:projectile"]
    cmd += ["--preset", "paper", "--store", str(db), "--refit-every", "5", "--table-size", "5"]
    cmd += ["--print-throws", "--quiet"]  # no --throws: runs until killed
    with open(tmp_path / "holder.err", "w+") as err:
        holder = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True)
        try:
            first = holder.stdout.readline()
            assert first == "throw 1 1 " + first.split()[-1] + "\n", err.seek(0) or err.read()
            capsys.readouterr()
            assert _learn(db, "--resume", "--print-throws") == 1
            out, msg = capsys.readouterr()
            assert out == ""  # the second learner threw nothing
            assert f"run 1 of the throw log {str(db)!r} is leased by pid {holder.pid}" in msg
        finally:
            holder.send_signal(signal.SIGKILL)
            holder.wait()
            holder.stdout.close()
    assert holder.returncode == -signal.SIGKILL
    with Store(db) as st:
        done = st.n_throws(1)
    # The holder died by SIGKILL: its lease died with it, and the run resumes.
    assert _learn(db, "--resume", "--throws", str(done + 2)) == 0
    with Store(db) as st:
        assert [r.seq for r in st.throws(1)] == list(range(1, done + 3))


@pytest.mark.parametrize("size", ["-3", "2", "x"], ids=["negative", "too-small", "not-an-int"])
def test_learn_refuses_a_bad_table_size(tmp_path, capsys, size):
    with pytest.raises(SystemExit) as exit_:
        _learn(tmp_path / "t.db", "--table-size", size)
    assert exit_.value.code == 2
    assert f"--table-size {size!r}" in capsys.readouterr().err
    assert not (tmp_path / "t.db").exists()


def test_runs_import_of_a_non_utf8_file_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "latin.csv").write_bytes("seq,caf\xe9\n".encode("latin-1"))
    assert (
        main(["runs", "--store", str(tmp_path / "t.db"), "--import", str(tmp_path / "latin.csv")])
        == 1
    )
    err = capsys.readouterr().err
    assert err.startswith("bothrow: error: ") and "latin.csv' is not UTF-8 text" in err
    assert "Traceback" not in err


def test_learn_on_a_store_folder_that_cannot_be_created_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "afile").write_text("a file, not a folder\n")
    assert _learn(tmp_path / "afile" / "t.db", "--throws", "1") == 1
    err = capsys.readouterr().err
    assert f"cannot create the throw log's folder {str(tmp_path / 'afile')!r}" in err


@pytest.mark.parametrize("margin", ["nan", "-1", "inf", "x"])
def test_camera_calibrate_refuses_a_bad_margin_before_opening_the_camera(tmp_path, capsys, margin):
    out = tmp_path / "d.json"
    with pytest.raises(SystemExit) as exit_:
        main(["camera", "calibrate", "--source", "99", "--out", str(out), "--margin", margin])
    assert exit_.value.code == 2
    assert f"--margin {margin!r} must be a number in (0, 100]" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize(
    "args",
    [
        ["learn", "--resume", "--store", "{db}"],
        ["runs", "--store", "{db}"],
        ["runs", "--store", "{db}", "--export", "1", "{tmp}/out.csv"],
        ["map", "--store", "{db}", "--out", "{tmp}/maps"],
        ["dashboard", "--store", "{db}", "--bind", "127.0.0.1:0"],
    ],
    ids=["learn-resume", "runs", "runs-export", "map", "dashboard"],
)
def test_a_mistyped_store_is_reported_missing_and_not_created(tmp_path, capsys, args):
    db = tmp_path / "typo.db"
    assert main([a.format(db=db, tmp=tmp_path) for a in args]) == 1
    err = capsys.readouterr().err
    assert f"bothrow: error: no throw log at {str(db)!r}: the file does not exist" in err
    assert list(tmp_path.iterdir()) == []


def test_learn_with_no_throws_to_make_says_so_and_creates_nothing(tmp_path, capsys):
    assert _learn(tmp_path / "t.db", "--throws", "0") == 0
    err = capsys.readouterr().err
    assert "--throws 0 asks for no throws: nothing to do" in err and "None" not in err
    assert list(tmp_path.iterdir()) == []


def test_a_bad_preset_option_leaves_no_throw_log(tmp_path, capsys):
    db = tmp_path / "t.db"
    args = ["learn", "--cell", "sim:projectile", "--store", str(db), "--throws", "2"]
    assert main([*args, "--preset", "gp-phys:bogus=1", "--quiet"]) == 1
    assert "unknown option(s) for preset 'gp-phys': bogus" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
    # Text where a number goes: an error naming the option and its value, no traceback.
    for spec in ("gp:exact_steps=x", "gp-ucb:kappa=x", "paper:hidden=x"):
        assert main([*args, "--preset", spec, "--quiet"]) == 1
        err = capsys.readouterr().err
        key = spec.split(":")[1].split("=")[0]
        assert err.startswith("bothrow: error: preset ") and f"given: {key}='x'" in err
        assert "Traceback" not in err
        assert list(tmp_path.iterdir()) == []


def test_a_failed_import_into_a_new_store_leaves_no_throw_log(tmp_path, capsys):
    (tmp_path / "bad.csv").write_text("seq,nonsense\n1,2\n")
    db = tmp_path / "new.db"
    assert main(["runs", "--store", str(db), "--import", str(tmp_path / "bad.csv")]) == 1
    assert capsys.readouterr().err.startswith("bothrow: error: ")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv"]


def test_runs_shows_cycle_times_and_an_old_log_shows_none(tmp_path, capsys):
    import sqlite3

    db = tmp_path / "t.db"
    assert _learn(db, "--throws", "6") == 0
    with Store(db) as st:
        cycles = [r.cycle_s for r in st.throws(1)]
        wins = sum(r.outcome == 1 for r in st.throws(1))
    assert all(c is not None and 0.2 < c < 1.0 for c in cycles)
    capsys.readouterr()
    assert main(["runs", "--store", str(db), "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert row["cycle_ms_mean"] == pytest.approx(1e3 * sum(cycles) / 6)
    assert row["sorted_per_min"] == pytest.approx(60.0 * wins / sum(cycles))
    # The same log as an older bothrow wrote it: no cycle times, not wrong ones.
    con = sqlite3.connect(db)
    con.executescript(
        "DROP TRIGGER throws_totals_insert; DROP TRIGGER throws_totals_commit; "
        "DROP TABLE run_totals;"
    )
    con.execute("ALTER TABLE throws DROP COLUMN cycle_s")
    con.execute("UPDATE meta SET value = '2' WHERE key = 'schema_version'")
    con.commit()
    con.close()
    assert main(["runs", "--store", str(db), "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert row["cycle_ms_mean"] is None and row["sorted_per_min"] is None
    assert main(["runs", "--store", str(db)]) == 0
    out = capsys.readouterr().out.splitlines()
    head, line = out[0], out[1]
    assert "cycle ms" in head and "sorted/min" in head
    at = head.index("cycle ms")  # columns are aligned: the cell starts where its header does
    assert line[at:].split()[0] == "-"


def test_learn_in_the_wide_box_with_an_objective_and_resume(tmp_path, capsys):
    db = tmp_path / "w.db"
    spec = "gp-greedy:objective=throughput"
    assert _learn(db, "--throws", "8", "--space", "wide", "--preset", spec, "--no-table") == 0
    with Store(db) as st:
        info = st.run(1)
        assert info.config["space"] == "wide" and info.config["preset"] == spec
        assert info.space.action.upper == (0.45, 0.6, 0.09)
    assert _learn(db, "--resume", "--throws", "10", "--no-table") == 0
    with Store(db) as st:
        assert st.n_throws(1) == 10 and all(r.cycle_s for r in st.throws(1))
    assert _learn(tmp_path / "x.db", "--space", "huge", "--throws", "1") == 1
    assert "unknown space 'huge'" in capsys.readouterr().err
    assert not (tmp_path / "x.db").exists()


def test_runs_shows_detected_changes_and_resume_replays_the_adaptation(tmp_path, capsys, caplog):
    db = tmp_path / "t.db"
    cell = "sim:projectile:drift=bucket@5,drift_size=0.05"
    assert _learn(db, "--cell", cell, "--throws", "8", "--adapt", "window") == 0
    with Store(db) as st:
        assert st.run(1).config["cell"] == cell and st.run(1).config["adapt"] == "window"
        st.record_detection(1, 8, 6, "window", {"statistic": 9.5})
    capsys.readouterr()
    assert main(["runs", "--store", str(db), "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert row["changes"] == 1 and row["last_change"]["change_seq"] == 6
    assert main(["runs", "--store", str(db)]) == 0
    assert "1 (last 8 from 6, window)" in capsys.readouterr().out
    with caplog.at_level("INFO", logger="bothrow.loop"):
        assert _learn(db, "--resume", "--throws", "10") == 0
    assert "resumed the window adaptation from throw 6" in caplog.text
    with pytest.raises(SystemExit):
        _learn(db, "--adapt", "forget")
