import csv
import os
import signal
import sqlite3
import subprocess
import sys

import numpy as np
import pytest

from bothrow import Controller, paper_space
from bothrow.errors import InvalidInput, StoreError
from bothrow.space import ActionSpace, ContextSpace, Space
from bothrow.store import SCHEMA_VERSION, Store, ThrowRecord, csv_columns
from bothrow.types import Outcome


def _rec(run, seq, outcome=1, s=0.1, a=(0.08, 0.07, 0.06), **kw):
    return ThrowRecord(run, seq, 100.0 + seq, 100.5 + seq, (s,), a, outcome, **kw)


def _fill(store, run, n, seed=0):
    rng = np.random.default_rng(seed)
    space = store.space
    recs = []
    for i in range(1, n + 1):
        s = space.context.sample(rng)
        a = space.action.sample(rng)
        out = int(rng.integers(-1, 2))
        recs.append(
            ThrowRecord(
                run,
                i,
                float(i),
                i + 0.25,
                tuple(s),
                tuple(a),
                out,
                "direct" if out == 1 else "short",
                {"landing_x": float(rng.random()), "n": i},
                "mlp",
                "epsilon-greedy",
                p_success=float(rng.random()) if i > 3 else None,
                decision_s=1e-4 * i,
                refit_s=0.5 if i > 3 else None,
                model_n=max(i - 3, 0),
            )
        )
    for r in recs:
        store.record(r)
    return recs


@pytest.fixture
def db(tmp_path):
    return tmp_path / "throws.db"


def test_roundtrip_and_wal(db):
    with Store(db, space=paper_space()) as st:
        run = st.start_run({"cell": "sim:projectile", "seed": 3})
        recs = _fill(st, run, 12)
        assert st.throws(run) == recs
        assert st.next_seq(run) == 13
        assert st.integrity_check() == "ok"
        info = st.run()
        assert (info.id, info.throws, info.last_seq) == (run, 12, 12)
        assert info.successes + info.failures + info.unknown == 12
        assert info.config == {"cell": "sim:projectile", "seed": 3}
        assert st.run(run).space == paper_space()
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert con.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone() == (
        str(SCHEMA_VERSION),
    )
    con.close()
    with Store(db) as st:  # reopening without a space adopts the stored one
        assert st.space == paper_space()
        assert len(st.throws(run)) == 12


def test_sequence_must_continue_without_gaps_or_repeats(db):
    with Store(db, space=paper_space()) as st:
        run = st.start_run({})
        st.record(_rec(run, 1))
        with pytest.raises(StoreError, match="sequence at 2"):
            st.record(_rec(run, 3))
        with pytest.raises(StoreError, match="sequence at 2"):
            st.record(_rec(run, 1))
        with pytest.raises(StoreError):
            st.record(_rec(run + 7, 1))  # no such run
        assert st.n_throws(run) == 1
        st.record(_rec(run, 2, outcome=-1))
        assert [r.result for r in st.throws(run)] == [Outcome.SUCCESS, Outcome.UNKNOWN]


def test_invalid_values_are_refused(db):
    with Store(db, space=paper_space()) as st:
        run = st.start_run({})
        with pytest.raises(InvalidInput, match="t=0.5"):
            st.record(_rec(run, 1, a=(0.5, 0.07, 0.06)))
        with pytest.raises(InvalidInput, match="outcome 2"):
            st.record(_rec(run, 1, outcome=2))
        with pytest.raises(InvalidInput, match="JSON"):
            st.record(_rec(run, 1, details={"x": object()}))
        with pytest.raises(InvalidInput, match="JSON"):
            st.start_run({"bad": object()})
        st.record(_rec(run, 1, details={"x": np.float32(1.5), "v": np.arange(2)}))
        assert st.throws(run)[0].details == {"x": 1.5, "v": [0, 1]}


def test_foreign_text_file_is_refused_unchanged(tmp_path):
    path = tmp_path / "notes.db"
    path.write_bytes(b"these are my notes, not a database\n" * 20)
    before = path.read_bytes()
    with pytest.raises(StoreError, match="not a bothrow throw log"):
        Store(path)
    assert path.read_bytes() == before


def test_foreign_sqlite_database_is_refused_unchanged(tmp_path):
    path = tmp_path / "other.db"
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE customers (id INTEGER, name TEXT)")
    con.execute("INSERT INTO customers VALUES (1, 'ada')")
    con.commit()
    con.close()
    before = path.read_bytes()
    with pytest.raises(StoreError, match="customers"):
        Store(path, space=paper_space())
    assert path.read_bytes() == before


def test_newer_schema_is_refused(db):
    Store(db, space=paper_space()).close()
    con = sqlite3.connect(db)
    con.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    con.commit()
    con.close()
    with pytest.raises(StoreError, match="schema version 99"):
        Store(db)


def test_corrupt_database_is_refused(db):
    with Store(db, space=paper_space()) as st:
        run = st.start_run({})
        _fill(st, run, 300)
    con = sqlite3.connect(db)
    con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    con.close()
    data = bytearray(db.read_bytes())
    page = 4096
    assert len(data) > 4 * page
    for i in range(2 * page, len(data) - page, 7):  # scribble over the b-tree pages
        data[i] = 0xA5
    db.write_bytes(bytes(data))
    for check in ("auto", "quick", "full"):
        with pytest.raises(StoreError, match=r"the throw log '.*throws.db' is corrupt \("):
            Store(db, check=check)


def _corrupt_pages(db, pages):
    """Scribble over the given pages (0-based) of a checkpointed log's file."""
    con = sqlite3.connect(db)
    con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    con.close()
    data = bytearray(db.read_bytes())
    page = 4096
    for p in pages:
        for i in range(p * page + 8, (p + 1) * page, 7):
            data[i] = 0xA5
    db.write_bytes(bytes(data))
    return len(data) // page


def _log_of(db, n):
    with Store(db, space=paper_space()) as st:
        run = st.start_run({})
        st.record_many([_rec(run, i, outcome=i % 2, details={"n": i}) for i in range(1, n + 1)])
    return run


def test_the_quick_check_finds_a_damaged_tail_and_the_full_check_an_old_page(db, monkeypatch):
    import bothrow.store as store_module

    monkeypatch.setattr(store_module, "QUICK_CHECK_TAIL", 100)
    _log_of(db, 3000)
    clean = db.read_bytes()
    with Store(db, check="quick") as st:
        assert st.checked == "quick"
    pages = _corrupt_pages(db, [])
    _corrupt_pages(db, [pages - 1])  # the newest rows: where a lost write lands
    with pytest.raises(StoreError, match=r"is corrupt \(quick check\): .*malformed"):
        Store(db, check="quick")
    db.write_bytes(clean)
    _corrupt_pages(db, [pages // 2])  # an old page: beyond a bounded check, not a full one
    with Store(db, check="quick") as st:
        assert st.checked == "quick"
    with pytest.raises(StoreError, match=r"is corrupt \(full check\): On tree page \d+ cell"):
        Store(db, check="full")
    with pytest.raises(InvalidInput, match="check='some'"):
        Store(db, check="some")


_CRASHED_WRITER = """
import os, sys
from bothrow.space import paper_space
from bothrow.store import Store, ThrowRecord
st = Store(sys.argv[1], space=paper_space())
run = st.start_run({})
st.record(ThrowRecord(run, 1, 0.0, 0.5, (0.1,), (0.08, 0.07, 0.06), 1))
os._exit(0)  # killed: the write-ahead log stays behind
"""


def test_auto_checks_fully_a_small_log_or_one_whose_writer_did_not_close(db, monkeypatch):
    import bothrow.store as store_module

    subprocess.run([sys.executable, "-c", _CRASHED_WRITER, str(db)], check=True)
    assert os.path.getsize(f"{db}-wal") > 0
    with Store(db) as st:
        assert st.checked == "full"  # small
    monkeypatch.setattr(store_module, "FULL_CHECK_BYTES", 0)  # every log is "large" now
    with Store(db) as st:
        assert st.checked == "quick"  # the previous writer (above) closed cleanly
    assert not os.path.exists(f"{db}-wal")
    subprocess.run([sys.executable, "-c", _CRASHED_WRITER, str(db)], check=True)
    with Store(db) as st:
        assert st.checked == "full"  # left by a crash
        assert st.n_throws(2) == 1
    # A live learner's log: its write-ahead log is in use, not left behind.
    p = subprocess.Popen(
        [sys.executable, "-c", _HOLDER, str(db), "1"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert p.stdout.readline() == "leased\n"
        with Store(db) as st:
            st.record(_rec(1, 2))
        assert os.path.getsize(f"{db}-wal") > 0
        with Store(db) as st:
            assert st.checked == "quick"
    finally:
        p.kill()
        p.wait()
        p.stdin.close()
        p.stdout.close()


def _other_space():
    return Space(
        ContextSpace(("s",), (-0.2,), (0.2,), ("m",)),
        ActionSpace(("t", "y", "z"), (0.06, 0.04, 0.04), (0.11, 0.12, 0.09), ("s", "m", "m")),
    )


def test_store_of_another_space_is_refused(db):
    with Store(db, space=paper_space()) as st:
        run = st.start_run({})
        _fill(st, run, 5)
    with pytest.raises(StoreError, match=r"another space.*0\.12"):
        Store(db, space=_other_space())
    with Store(db) as st:
        with pytest.raises(StoreError, match="space differs"):
            st.start_run({}, space=_other_space())
        ctrl = Controller.preset("paper", seed=0, space=_other_space())
        with pytest.raises(StoreError, match="another space"):
            st.warm_start(ctrl, run)
        assert ctrl.n_observations == 0
        assert len(st.runs()) == 1 and st.n_throws(run) == 5


def test_warm_start_trains_on_known_outcomes(db):
    with Store(db, space=paper_space()) as st:
        run = st.start_run({})
        recs = _fill(st, run, 40, seed=1)
        ctrl = Controller.preset("paper", seed=0, refit_every=1)
        assert st.warm_start(ctrl, run) == 40
    known = [r for r in recs if r.outcome != -1]
    assert ctrl.n_observations == len(known)
    assert ctrl.n_unknown == 40 - len(known)
    assert ctrl.model.is_fitted and ctrl.refit_count == 1
    X, y = ctrl.training_data()
    np.testing.assert_array_equal(y.numpy(), [r.outcome for r in known])


def test_csv_roundtrip(db, tmp_path):
    with Store(db, space=paper_space()) as st:
        run = st.start_run({})
        recs = _fill(st, run, 15)
        n = st.export_csv(run, tmp_path / "run.csv")
        assert n == 15
        run2 = st.import_csv(tmp_path / "run.csv")
        back = st.throws(run2)
        assert st.run(run2).config["imported_from"] == str(tmp_path / "run.csv")
    assert [(r.seq, r.context, r.action, r.outcome, r.details) for r in back] == [
        (r.seq, r.context, r.action, r.outcome, r.details) for r in recs
    ]
    assert [r.p_success for r in back] == [r.p_success for r in recs]


def _write(path, header, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("action.t", "0.5", "t=0.5"),
        ("action.y", "abc", "action.y='abc' is not a number"),
        ("context.s", "nan", "not finite"),
        ("outcome", "MAYBE", "outcome='MAYBE'"),
        ("details", "{oops", "not JSON"),
        ("seq", "2", "does not follow"),
        ("model_n", "-3", "model_n"),
    ],
    ids=["out-of-bounds", "not-a-number", "nan", "bad-outcome", "bad-json", "seq-repeat", "n"],
)
def test_malformed_csv_row_names_its_line_and_changes_nothing(db, tmp_path, column, value, message):
    with Store(db, space=paper_space()) as st:
        run = st.start_run({})
        _fill(st, run, 4)
        st.export_csv(run, tmp_path / "good.csv")
        with open(tmp_path / "good.csv", newline="") as fh:
            rows = list(csv.reader(fh))
        header, body = rows[0], rows[1:]
        body[2][header.index(column)] = value  # line 4 of the file
        _write(tmp_path / "bad.csv", header, body)
        with pytest.raises(InvalidInput, match=rf"bad\.csv:4: .*{message}"):
            st.import_csv(tmp_path / "bad.csv")
        assert [r.id for r in st.runs()] == [run]
        assert st.n_throws(run) == 4


def test_malformed_csv_structure(db, tmp_path):
    with Store(db, space=paper_space()) as st:
        run = st.start_run({})
        header = csv_columns(paper_space())
        _write(tmp_path / "h.csv", header[:-2], [])
        with pytest.raises(InvalidInput, match="h.csv:1: header"):
            st.import_csv(tmp_path / "h.csv")
        _write(tmp_path / "f.csv", header, [["1", "0", "0"]])
        with pytest.raises(InvalidInput, match="f.csv:2: 3 fields"):
            st.import_csv(tmp_path / "f.csv")
        (tmp_path / "e.csv").write_text("")
        with pytest.raises(InvalidInput, match="e.csv:1: empty"):
            st.import_csv(tmp_path / "e.csv")
        assert [r.id for r in st.runs()] == [run]


def test_new_store_needs_a_space(db):
    with Store(db) as st:
        with pytest.raises(StoreError, match="needs a space"):
            st.start_run({})
    with pytest.raises(StoreError, match="folder"):
        Store(db.parent)


_SCHEMA_1_THROWS = """
CREATE TABLE throws (
    run_id INTEGER NOT NULL REFERENCES runs(id), seq INTEGER NOT NULL CHECK (seq >= 1),
    started_at REAL NOT NULL, finished_at REAL NOT NULL, context TEXT NOT NULL,
    action TEXT NOT NULL, outcome INTEGER NOT NULL CHECK (outcome IN (-1, 0, 1)),
    reason TEXT NOT NULL DEFAULT '', details TEXT NOT NULL DEFAULT '{}',
    model TEXT NOT NULL DEFAULT '', acquisition TEXT NOT NULL DEFAULT '', p_success REAL,
    p_lower REAL, p_upper REAL, decision_s REAL, refit_s REAL, model_n INTEGER,
    PRIMARY KEY (run_id, seq)
);
"""


#: A log as schema 4 and older wrote it: without the run totals of schema 5.
_NO_TOTALS = (
    "DROP TRIGGER throws_totals_insert; DROP TRIGGER throws_totals_commit; DROP TABLE run_totals;"
)


def _schema_1_log(tmp_path):
    """A log of one throw, rewritten as a log of schema 1 (no time-split columns)."""
    db = tmp_path / "old.db"
    with Store(db, space=paper_space()) as st:
        run = st.start_run({"cell": "old"})
        st.record(_rec(run, 1))
    con = sqlite3.connect(db)
    rows = con.execute("SELECT * FROM throws").fetchall()
    con.executescript("DROP TABLE throws;" + _SCHEMA_1_THROWS)
    con.execute(f"INSERT INTO throws VALUES ({', '.join('?' * 17)})", rows[0][:17])
    con.execute("UPDATE meta SET value = '1' WHERE key = 'schema_version'")
    con.commit()
    con.close()
    return db, run


def test_a_schema_1_log_is_migrated_and_keeps_its_throws(tmp_path):
    db, run = _schema_1_log(tmp_path)
    with Store(db) as st:
        (old,) = st.throws(run)
        assert old.seq == 1 and old.outcome == 1
        assert old.robot_s is None and old.commit_s is None and old.backlog is None
        st.record(_rec(run, 2, robot_s=0.5, detect_s=0.25, backlog=3), previous_commit=(1, 0.01))
        st.set_commit_seconds(run, 2, 0.02)
        a, b = st.throws(run)
        assert a.commit_s == 0.01 and b.commit_s == 0.02
        assert (b.robot_s, b.detect_s, b.backlog) == (0.5, 0.25, 3)
    con = sqlite3.connect(db)
    assert con.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone() == (
        str(SCHEMA_VERSION),
    )
    con.close()


@pytest.mark.parametrize("older", [False, "no-cycle"], ids=["schema-1", "schema-2"])
def test_an_export_written_before_newer_columns_still_imports(tmp_path, older):
    with Store(tmp_path / "a.db", space=paper_space()) as st:
        run = st.start_run({})
        st.record(_rec(run, 1, robot_s=0.5, backlog=2, cycle_s=0.35))
        st.export_csv(run, tmp_path / "new.csv")
        with open(tmp_path / "new.csv", newline="") as fh:
            rows = list(csv.reader(fh))
        assert rows[0] == csv_columns(paper_space())
        old = csv_columns(paper_space(), timings=older)
        with open(tmp_path / "old.csv", "w", newline="") as fh:
            csv.writer(fh).writerows([old, rows[1][: len(old)]])
        new_run = st.import_csv(tmp_path / "new.csv")
        old_run = st.import_csv(tmp_path / "old.csv")
        (new,), (back,) = st.throws(new_run), st.throws(old_run)
        assert (new.backlog, new.robot_s, new.cycle_s) == (2, 0.5, 0.35)
        assert back.outcome == 1 and back.cycle_s is None
        assert back.robot_s == (0.5 if older else None)


def test_warm_start_gives_a_side_using_model_the_miss_sides(db):
    with Store(db, space=paper_space()) as st:
        run = st.start_run({})
        recs = _fill(st, run, 12, seed=3)
        ctrl = Controller.preset("gp-phys-sides", seed=0, refit_every=0)
        st.warm_start(ctrl, run, refit=True)
    known = [r for r in recs if r.outcome != -1]
    expected = [-1.0 if r.outcome == 0 else 0.0 for r in known]  # _fill's misses are "short"
    assert ctrl.miss_sides().tolist() == expected
    assert ctrl.model.cell_posterior._data[2].tolist() == expected


# -- run leases --------------------------------------------------------------------------------

_HOLDER = """
import sys
from bothrow.store import Store
st = Store(sys.argv[1])
st.lease_run(int(sys.argv[2]))
print("leased", flush=True)
sys.stdin.read()  # hold the lease until killed
"""


def test_two_handles_contend_for_a_run_lease(db):
    with Store(db, space=paper_space()) as first, Store(db) as second:
        run, other = first.start_run({}), first.start_run({})
        first.lease_run(run)
        first.lease_run(run)  # the holder may ask again
        with pytest.raises(StoreError, match=rf"run {run} of the throw log .*leased by pid "):
            second.lease_run(run)
        second.lease_run(other)  # leases are per run
        first.close()
        second.lease_run(run)  # released by close


def test_a_run_lease_names_its_holder_and_dies_with_it(db):
    with Store(db, space=paper_space()) as st:
        run = st.start_run({})
    p = subprocess.Popen(
        [sys.executable, "-c", _HOLDER, str(db), str(run)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert p.stdout.readline() == "leased\n", p.stderr.read()
        with Store(db) as st:
            with pytest.raises(
                StoreError, match=rf"leased by pid {p.pid} on {os.uname().nodename}"
            ):
                st.lease_run(run)
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait()
        p.stdin.close()
        p.stdout.close()
        p.stderr.close()
    assert p.returncode == -signal.SIGKILL
    with Store(db) as st:
        st.lease_run(run)  # the kernel released the dead holder's lock


# -- opening and import errors -----------------------------------------------------------------


def test_store_folder_that_cannot_be_created_is_a_store_error(tmp_path):
    (tmp_path / "afile").write_text("a file, not a folder\n")
    with pytest.raises(StoreError, match=r"cannot create the throw log's folder '.*afile/sub'"):
        Store(tmp_path / "afile" / "sub" / "t.db", space=paper_space())


@pytest.mark.skipif(
    hasattr(os, "geteuid") and os.geteuid() == 0,
    reason="root writes files whatever their mode: a chmod-ed store is not read-only to root "
    "(test_read_only_database_error_is_reported_as_read_only covers the message)",
)
def test_chmod_read_only_store_is_reported_as_read_only(db):
    with Store(db, space=paper_space()) as st:
        st.start_run({})
    os.chmod(db, 0o444)
    os.chmod(db.parent, 0o555)
    try:
        with pytest.raises(StoreError, match=rf"{db}' is read-only"):
            Store(db)
    finally:
        os.chmod(db.parent, 0o755)
        os.chmod(db, 0o644)


def test_read_only_database_error_is_reported_as_read_only(db):
    from bothrow.store import _open_error

    with Store(db, space=paper_space()) as st:
        st.start_run({})
    # SQLite's own read-only open: the error a store opened by a user who may not write it meets.
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    with pytest.raises(sqlite3.DatabaseError) as err:
        con.execute("CREATE TABLE probe (x)")
    con.close()
    message = str(_open_error(str(db), err.value))
    assert f"the throw log {str(db)!r} is read-only" in message
    assert "corrupt" not in message


def test_non_utf8_csv_is_refused_naming_the_file(db, tmp_path):
    with Store(db, space=paper_space()) as st:
        run = st.start_run({})
        _fill(st, run, 3)
        st.export_csv(run, tmp_path / "good.csv")
        data = (tmp_path / "good.csv").read_bytes().replace(b"short", b"sh\xffrt", 1)
        (tmp_path / "latin.csv").write_bytes(data)
        with pytest.raises(InvalidInput, match=r"latin\.csv' is not UTF-8 text \(bytes b'\\xff"):
            st.import_csv(tmp_path / "latin.csv")
        assert [r.id for r in st.runs()] == [run]


def test_a_read_only_handle_reads_a_live_log_and_writes_nothing(db):
    with Store(db, space=paper_space()) as writer:
        run = writer.start_run({"cell": "live"})
        recs = _fill(writer, run, 5)
        with Store(db, read_only=True) as reader:
            assert reader.throws(run) == recs
            assert [r.seq for r in reader.iter_throws(run, after=3)] == [4, 5]
            more = _fill_from(writer, run, 6, 2)
            assert [r.seq for r in reader.iter_throws(run, after=5)] == [6, 7]
            assert reader.throws(run)[-2:] == more
            with pytest.raises(sqlite3.OperationalError, match="readonly|read-only"):
                reader.record(_rec(run, 8))
            with pytest.raises(StoreError, match="read-only"):
                reader.lease_run(run)
            assert writer.n_throws(run) == 7


def _fill_from(store, run, first, n):
    recs = [_rec(run, seq) for seq in range(first, first + n)]
    for r in recs:
        store.record(r)
    return recs


def test_a_read_only_handle_refuses_a_missing_or_foreign_file_and_creates_nothing(tmp_path):
    with pytest.raises(StoreError, match="no throw log"):
        Store(tmp_path / "missing.db", read_only=True)
    assert not (tmp_path / "missing.db").exists()
    empty = tmp_path / "empty.db"
    empty.write_bytes(b"")
    with pytest.raises(StoreError, match="empty database"):
        Store(empty, read_only=True)
    assert empty.read_bytes() == b""


def test_a_read_only_handle_reads_a_schema_1_log_without_migrating_it(tmp_path):
    db, run = _schema_1_log(tmp_path)
    with Store(db, read_only=True) as st:
        (old,) = st.throws(run)
        assert old.seq == 1 and old.robot_s is None and old.backlog is None
    con = sqlite3.connect(db)
    assert con.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone() == ("1",)
    con.close()


def test_a_read_only_handle_reads_detections_and_none_from_an_older_log(db):
    with Store(db, space=paper_space()) as st:
        run = st.start_run({"cell": "x"})
        st.record(_rec(run, 1))
        st.record(_rec(run, 2))
        assert st.detections(run) == []
        st.record_detection(run, 2, 1, "window", {"llr": 7.5})
    with Store(db, read_only=True) as st:
        (d,) = st.detections(run)
        assert (d["seq"], d["change_seq"], d["adaptation"], d["evidence"]) == (
            2,
            1,
            "window",
            {"llr": 7.5},
        )
        assert st.detections(run + 1) == []
    # A log of schema 3 has no detections table; read-only, it is not migrated.
    con = sqlite3.connect(db)
    con.execute("DROP TABLE detections")
    con.execute("UPDATE meta SET value = '3' WHERE key = 'schema_version'")
    con.commit()
    con.close()
    with Store(db, read_only=True) as st:
        assert st.detections(run) == [] and len(st.throws(run)) == 2
    con = sqlite3.connect(db)
    tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    con.close()
    assert "detections" not in tables


def _as_schema_2(db):
    """Rewrite a log as one of schema 2 (no cycle-time column, no run totals)."""
    con = sqlite3.connect(db)
    con.executescript(_NO_TOTALS)
    con.execute("ALTER TABLE throws DROP COLUMN cycle_s")
    con.execute("UPDATE meta SET value = '2' WHERE key = 'schema_version'")
    con.commit()
    con.close()


def test_a_schema_2_log_loads_and_shows_no_cycle_times(tmp_path):
    db = tmp_path / "old.db"
    with Store(db, space=paper_space()) as st:
        run = st.start_run({"cell": "old"})
        st.record(_rec(run, 1, robot_s=0.5))
    _as_schema_2(db)
    with Store(db) as st:
        (old,) = st.throws(run)
        assert old.cycle_s is None and old.result.cycle_time is None and old.robot_s == 0.5
        info = st.run(run)
        assert info.cycle_s is None and info.sorted_per_minute is None
        st.record(_rec(run, 2, cycle_s=0.4))
        st.record(_rec(run, 3, outcome=0, cycle_s=0.6))
        assert [r.cycle_s for r in st.throws(run)] == [None, 0.4, 0.6]
        info = st.run(run)
        # Over the two timed throws only: one success in 1.0 s of cycle time.
        assert info.cycle_known == 2 and info.sorted_per_minute == pytest.approx(60.0)


def test_detections_are_logged_with_their_evidence_and_validated(tmp_path):
    with Store(tmp_path / "d.db", space=paper_space()) as st:
        run = st.start_run({})
        for seq in (1, 2, 3):
            st.record(_rec(run, seq))
        st.record_detection(run, 3, 2, "transfer", {"statistic": 9.5, "misses": 2})
        (d,) = st.detections(run)
        assert (d["seq"], d["change_seq"], d["adaptation"]) == (3, 2, "transfer")
        assert d["evidence"] == {"misses": 2, "statistic": 9.5}
        with pytest.raises(StoreError, match="no throw 4"):
            st.record_detection(run, 4, 2, "none", {})
        with pytest.raises(StoreError, match="cannot record a detection"):
            st.record_detection(run, 3, 1, "none", {})
        with pytest.raises(InvalidInput, match="change_seq=5"):
            st.record_detection(run, 3, 5, "none", {})
        with pytest.raises(InvalidInput, match="not JSON"):
            st.record_detection(run, 2, 1, "none", {"x": object()})
        assert len(st.detections(run)) == 1


def test_a_schema_2_log_gets_the_detections_table(tmp_path):
    db = tmp_path / "v2.db"
    with Store(db, space=paper_space()) as st:
        run = st.start_run({"cell": "old"})
        st.record(_rec(run, 1))
    con = sqlite3.connect(db)
    con.execute("DROP TABLE detections")
    con.execute("UPDATE meta SET value = '2' WHERE key = 'schema_version'")
    con.commit()
    con.close()
    with Store(db) as st:
        assert st.detections(run) == []
        assert st.throws(run)[0].outcome == 1
        st.record_detection(run, 1, 1, "none", {})
    con = sqlite3.connect(db)
    assert con.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone() == (
        str(SCHEMA_VERSION),
    )
    con.close()


@pytest.mark.parametrize("bad", [0.0, -0.1, float("nan"), float("inf")])
def test_a_bad_cycle_time_is_refused_and_nothing_is_stored(db, bad):
    with Store(db, space=paper_space()) as st:
        run = st.start_run({})
        with pytest.raises(InvalidInput, match="cycle_s"):
            st.record(_rec(run, 1, cycle_s=bad))
        assert st.n_throws(run) == 0


def _sorted_per_min(recs):
    """Successes per minute of cycle time over the throws with one (None without any)."""
    timed = [r for r in recs if r.cycle_s is not None]
    total = sum(r.cycle_s for r in timed)
    return 60.0 * sum(r.outcome == 1 for r in timed) / total if timed else None


def test_figures_computed_in_the_database_match_the_throws(tmp_path):
    rng = np.random.default_rng(4)
    with Store(tmp_path / "f.db", space=paper_space()) as st:
        run = st.start_run({})
        recs = []
        for seq in range(1, 201):
            timed = seq > 20  # the first throws logged no time split (an older log)
            recs.append(
                _rec(
                    run,
                    seq,
                    outcome=int(rng.integers(-1, 2)),
                    decision_s=float(rng.uniform(0.001, 0.01)),
                    refit_s=float(rng.uniform(0.1, 1.0)),
                    robot_s=0.5 if timed else None,
                    commit_s=float(rng.uniform(0.001, 0.002)) if timed else None,
                    loop_refit_s=float(rng.choice([0.0, 0.2])) if timed else None,
                    backlog=int(rng.integers(0, 9)) if timed else None,
                    # a robot that reports cycle times for some throws only (protocol 1 and 2)
                    cycle_s=float(rng.uniform(0.6, 1.4)) if seq % 3 else None,
                )
            )
        st.record_many(recs)
        f = st.figures(run, last=50)
    known = [r.outcome for r in recs if r.outcome != -1][-50:]
    assert f["success_rate_last"] == pytest.approx(sum(known) / len(known))
    dec = [r.decision_s for r in recs]
    assert f["decision_ms_p50"] == pytest.approx(1e3 * np.percentile(dec, 50), rel=1e-12)
    assert f["decision_ms_p99"] == pytest.approx(1e3 * np.percentile(dec, 99), rel=1e-12)
    cycles = [r.cycle_s for r in recs if r.cycle_s is not None]
    assert f["cycle_ms_mean"] == pytest.approx(1e3 * np.mean(cycles), rel=1e-12)
    assert f["sorted_per_min"] == pytest.approx(_sorted_per_min(recs), rel=1e-12)
    assert f["sorted_per_min_last"] == pytest.approx(_sorted_per_min(recs[-50:]), rel=1e-12)
    assert f["sorted_per_min"] != f["sorted_per_min_last"]
    assert f["decision_ms_mean"] == pytest.approx(1e3 * np.mean(dec))
    assert f["commit_ms_mean"] == pytest.approx(1e3 * np.mean([r.commit_s for r in recs[20:]]))
    assert f["robot_ms_mean"] == pytest.approx(500.0) and f["detect_ms_mean"] is None
    assert f["backlog_mean"] == pytest.approx(np.mean([r.backlog for r in recs[20:]]))
    assert f["backlog_max"] == max(r.backlog for r in recs[20:])
    assert f["refit_waits"] == sum(r.loop_refit_s > 0 for r in recs[20:])
    assert f["refit_s_max"] == pytest.approx(max(r.refit_s for r in recs))


def test_figures_of_an_empty_run(tmp_path):
    with Store(tmp_path / "e.db", space=paper_space()) as st:
        f = st.figures(st.start_run({}))
    assert np.isnan(f["success_rate_last"]) and f["decision_ms_p50"] is None
    assert f["refit_waits"] is None and f["backlog_max"] is None
    assert f["cycle_ms_mean"] is None and f["sorted_per_min"] is None


@pytest.mark.parametrize("n", [1, 2, 3, 10, 101, 1000])
def test_decision_percentiles_match_numpy_at_every_size(tmp_path, n):
    rng = np.random.default_rng(n)
    dec = rng.lognormal(-7.0, 1.0, n)
    dec[rng.random(n) < 0.2] = dec[0]  # ties
    with Store(tmp_path / "p.db", space=paper_space()) as st:
        run = st.start_run({})
        st.record_many([_rec(run, i + 1, decision_s=float(d)) for i, d in enumerate(dec)])
        st.record(_rec(run, n + 1))  # a throw without a decision time is left out
        f = st.figures(run)
    assert f["decision_ms_p50"] == pytest.approx(1e3 * np.percentile(dec, 50), rel=1e-12)
    assert f["decision_ms_p99"] == pytest.approx(1e3 * np.percentile(dec, 99), rel=1e-12)


def test_figures_of_a_log_without_cycle_times(tmp_path):
    db = tmp_path / "n.db"
    with Store(db, space=paper_space()) as st:
        run = st.start_run({})
        _fill(st, run, 30)
        f = st.figures(run, last=10)
        with pytest.raises(InvalidInput, match="last=0"):
            st.figures(run, last=0)
    assert f["cycle_ms_mean"] is None
    assert f["sorted_per_min"] is None and f["sorted_per_min_last"] is None
    _as_schema_2(db)  # a read-only handle reads an old log's missing column as NULL
    with Store(db, read_only=True) as st:
        old = st.figures(run, last=10)
    assert old["sorted_per_min_last"] is None
    assert old["decision_ms_p99"] == pytest.approx(f["decision_ms_p99"])
