"""``bothrow runs`` computes its figures in SQL: they equal the same figures computed in Python."""

import json
import math

import numpy as np
import pytest

from bothrow import paper_space
from bothrow.cli import main
from bothrow.commands.runs import SPLIT, run_figures
from bothrow.store import Store, ThrowRecord


def _python_figures(recs, last):
    """The figures of ``bothrow runs`` computed from every throw in Python (the reference)."""
    known = [r.outcome for r in recs if r.outcome != -1]
    recent = known[-last:]
    decisions = [r.decision_s for r in recs if r.decision_s is not None]

    def mean_ms(attr):
        values = [getattr(r, attr) for r in recs if getattr(r, attr) is not None]
        return 1e3 * sum(values) / len(values) if values else None

    def rate(rs):
        timed = [r for r in rs if r.cycle_s is not None]
        total = sum(r.cycle_s for r in timed)
        return 60.0 * sum(r.outcome == 1 for r in timed) / total if timed else None

    backlog = [r.backlog for r in recs if r.backlog is not None]
    waited = [r.loop_refit_s for r in recs if r.loop_refit_s is not None]
    cycles = [r.cycle_s for r in recs if r.cycle_s is not None]
    refits = [r.refit_s for r in recs if r.refit_s is not None]
    return {
        f"success_rate_last_{last}": sum(recent) / len(recent) if recent else math.nan,
        "decision_ms_p50": 1e3 * float(np.percentile(decisions, 50)) if decisions else None,
        "decision_ms_p99": 1e3 * float(np.percentile(decisions, 99)) if decisions else None,
        "refit_s_max": max(refits) if refits else None,
        **{f"{name}_ms_mean": mean_ms(attr) for name, attr in SPLIT},
        "backlog_mean": sum(backlog) / len(backlog) if backlog else None,
        "backlog_max": max(backlog) if backlog else None,
        "refit_waits": sum(v > 0 for v in waited) if waited else None,
        "cycle_ms_mean": 1e3 * sum(cycles) / len(cycles) if cycles else None,
        "sorted_per_min": rate(recs),
        f"sorted_per_min_last_{last}": rate(recs[-last:]),
    }


def _records(run, n, rng, cycles):
    recs = []
    for seq in range(1, n + 1):
        old = seq <= n // 5  # logged before the time split
        recs.append(
            ThrowRecord(
                run,
                seq,
                float(seq),
                seq + 0.5,
                (float(rng.uniform(-0.1, 0.2)),),
                (0.08, 0.07, 0.06),
                int(rng.choice([-1, 0, 1, 1, 1])),
                decision_s=float(rng.lognormal(-8, 1)) if seq % 7 else None,
                refit_s=float(rng.uniform(0.1, 2.0)),
                robot_s=None if old else float(rng.uniform(0.5, 0.8)),
                commit_s=None if old else float(rng.uniform(1e-3, 5e-3)),
                loop_refit_s=None if old else float(rng.choice([0.0, 0.0, 0.3])),
                loop_table_s=None if old else 0.0,
                backlog=None if old else int(rng.integers(0, 12)),
                cycle_s=float(rng.uniform(0.7, 1.3)) if cycles and seq % 4 else None,
            )
        )
    return recs


@pytest.mark.parametrize("cycles", [True, False], ids=["cycle-times", "no-cycle-times"])
@pytest.mark.parametrize("last", [1, 30, 1000])
def test_run_figures_in_sql_equal_the_python_figures(tmp_path, cycles, last):
    rng = np.random.default_rng(7)
    with Store(tmp_path / "r.db", space=paper_space()) as st:
        run = st.start_run({"cell": "sim:projectile", "preset": "gp"})
        st.record_many(_records(run, 400, rng, cycles))
        (info,) = st.runs()
        sql = run_figures(st, info, last)
        expected = _python_figures(st.throws(run), last)
    for key, want in expected.items():
        got = sql[key]
        if want is None:
            assert got is None, key
        elif isinstance(want, float) and math.isnan(want):
            assert math.isnan(got), key
        else:
            assert got == pytest.approx(want, rel=1e-12), key
    assert (sql["cycle_ms_mean"] is None) is not cycles
    assert sql["throws"] == 400 and sql["changes"] == 0


def test_runs_check_flag_and_a_bad_last(tmp_path, capsys):
    db = tmp_path / "r.db"
    with Store(db, space=paper_space()) as st:
        run = st.start_run({"cell": "x"})
        st.record_many(_records(run, 50, np.random.default_rng(1), True))
    assert main(["runs", "--store", str(db), "--check", "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert row["throws"] == 50
    assert main(["runs", "--store", str(db), "--last", "0"]) == 1
    assert "--last 0 must be a positive number" in capsys.readouterr().err


def _assert_same(got, want, rel=1e-12):
    for key, value in want.items():
        if value is None or isinstance(value, str | dict):
            assert got[key] == value, key
        elif isinstance(value, float) and math.isnan(value):
            assert math.isnan(got[key]), key
        else:
            assert got[key] == pytest.approx(value, rel=rel), key


def test_every_run_in_one_pass_equals_each_run_alone_and_survives_a_migration(tmp_path):
    import sqlite3

    from bothrow.errors import StoreError

    db = tmp_path / "r.db"
    rng = np.random.default_rng(3)
    with Store(db, space=paper_space()) as st:
        for n, cycles in ((120, True), (0, True), (80, False)):
            run = st.start_run({})
            st.record_many(_records(run, n, rng, cycles))
        st.set_commit_seconds(1, 7, 0.25)  # the commit time written after the row: kept too
        st.record(ThrowRecord(1, 121, 1.0, 1.5, (0.1,), (0.08, 0.07, 0.06), 1), (120, 0.5))
        together = st.runs_with_figures(last=25)
        assert [info.id for info, _ in together] == [1, 2, 3]
        for info, f in together:
            assert f == pytest.approx(st.figures(info.id, last=25), nan_ok=True)
            want = _python_figures(st.throws(info.id), 25)
            _assert_same(f, {k: v for k, v in want.items() if not k.endswith("_25")})
            recent = want["success_rate_last_25"]
            assert f["success_rate_last"] == pytest.approx(recent, nan_ok=True)
            assert f["sorted_per_min_last"] == pytest.approx(want["sorted_per_min_last_25"])
        with pytest.raises(StoreError, match="run 9 is not in"):
            st.figures(9)
    # The same log as schema 4 wrote it: no run totals, no decision-time index.
    con = sqlite3.connect(db)
    con.executescript(
        "DROP TRIGGER throws_totals_insert; DROP TRIGGER throws_totals_commit; "
        "DROP TABLE run_totals; DROP INDEX throws_decision; "
        "UPDATE meta SET value = '4' WHERE key = 'schema_version';"
    )
    con.close()
    with Store(db, read_only=True) as st:  # computed from the throws, nothing written
        for (_, f), (_, old) in zip(st.runs_with_figures(last=25), together, strict=True):
            _assert_same(f, old)
    with Store(db) as st:  # a writer migrates: totals recomputed, the index built
        for (_, f), (_, old) in zip(st.runs_with_figures(last=25), together, strict=True):
            _assert_same(f, old)
    con = sqlite3.connect(db)
    names = {r[0] for r in con.execute("SELECT name FROM sqlite_schema")}
    assert {"run_totals", "throws_totals_insert", "throws_decision"} <= names
    con.close()
