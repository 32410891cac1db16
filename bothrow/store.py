"""The durable throw log: every throw of every run, in one SQLite file.

The log is an SQLite database in WAL mode with ``synchronous=FULL``: each throw is one
transaction, committed before the next decision, so a process killed at any moment loses at most
the throw that was in flight (never a recorded one) and leaves a consistent file. A throw killed
between the throw and its commit is simply not recorded.

Tables (schema version :data:`SCHEMA_VERSION`):

``meta``
    ``key``/``value`` pairs: ``application`` (``"bothrow"``), ``schema_version``, ``space``
    (the store's context and action spaces as JSON, set by the first run).
``runs``
    ``id``, ``started_at`` (Unix time, s), ``code_version``, ``space`` (JSON), ``config`` (JSON:
    cell, preset, seed, ...).
``throws``
    ``run_id``, ``seq`` (1, 2, ... within a run, no gaps), ``started_at`` and ``finished_at``
    (Unix time, s: the context arrived; the outcome was known), ``context`` and ``action``
    (JSON lists, SI units), ``outcome`` (1 success, 0 failure, -1 unknown), ``reason``,
    ``details`` (JSON), ``model`` and ``acquisition`` (names), ``p_success`` and
    ``p_lower``/``p_upper`` (the model's prediction for the action thrown and its 90% band, NULL
    when unavailable), ``decision_s`` (context to action, s), ``refit_s`` (duration of the refit
    that produced the deciding model, s), ``model_n`` (the number of throws it was fitted on),
    and the throw's time split (schema 2, NULL in throws logged before): ``robot_s`` (the cell's
    throw less detection, s), ``detect_s`` (detection, where the cell reports it), ``commit_s``
    (this row's commit, s: written with the next throw's transaction, or when the loop ends),
    ``loop_refit_s`` and ``loop_table_s`` (the loop's own time on refits, i.e. synchronous fits
    and waits at the staleness bound, and on decision tables, before this decision, s) and
    ``backlog`` (known outcomes the deciding model had not been fitted on); and (schema 3)
    ``cycle_s``, the throw's cycle time from the trigger to the robot ready for the next pick
    as the cell reported it (s; NULL where the cell reports none, and in throws logged before).

``detections`` (schema 4)
    Changes of the cell the loop detected (:mod:`bothrow.drift`): ``run_id``, ``seq`` (the
    throw whose outcome raised the alarm), ``change_seq`` (the estimated first changed throw),
    ``detected_at`` (Unix time, s), ``adaptation`` (what the loop did: ``transfer``, ``window``
    or ``none``) and ``evidence`` (JSON: the test's statistic and threshold, throws, misses and
    the misses the model expected).

``run_totals`` (schema 5)
    Each run's totals, kept by triggers in the transaction of every throw, so a run's figures
    (:meth:`Store.figures`) never read all its throws: counts, ``last_seq``/``last_at``, the
    count ``n_X`` and sum ``sum_X`` of each logged time (``decision``, ``robot``, ``detect``,
    ``commit``, ``loop_refit``, ``loop_table``, ``backlog``, ``cycle``), ``max_backlog``,
    ``max_refit``, ``refit_waits`` and ``cycle_successes``. The index ``throws_decision``
    orders each run's decision times, for its percentiles.

A log of an older schema is migrated when a writer opens it, in one transaction: the missing
columns are added (its throws keep NULL in them, so an old log shows no timings and no cycle
times rather than wrong ones), a log before schema 4 gets the ``detections`` table and one
before schema 5 its ``run_totals``, computed from its throws.

A store holds runs of one :class:`~bothrow.space.Space`: opening it for another space, opening a
file that is not a bothrow log, or importing a malformed CSV raises :class:`StoreError` (or
:class:`~bothrow.errors.InvalidInput` for bad values) and changes nothing.

Example:
    >>> from bothrow.space import paper_space
    >>> with Store(":memory:", space=paper_space()) as store:
    ...     run = store.start_run({"cell": "sim:projectile"})
    ...     store.record(ThrowRecord(run, 1, 0.0, 0.1, (0.1,), (0.08, 0.07, 0.06), 1))
    ...     store.n_throws(run)
    1
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import sqlite3
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bothrow.errors import InvalidInput, StoreError
from bothrow.space import Space
from bothrow.types import Outcome

__all__ = [
    "CHECKS",
    "FULL_CHECK_BYTES",
    "SCHEMA_VERSION",
    "RunInfo",
    "Store",
    "ThrowRecord",
    "csv_columns",
]

log = logging.getLogger(__name__)

#: Version of the database layout; a store written by a newer layout is refused.
SCHEMA_VERSION = 5

_APPLICATION = "bothrow"

#: The integrity checks on opening (see :class:`Store`).
CHECKS = ("auto", "full", "quick")

#: Largest log that ``check="auto"`` checks in full on every open: SQLite's ``quick_check``
#: reads every page (0.4 s of CPU for 29 MB, 2 s for 290 MB, on the project's machine).
FULL_CHECK_BYTES = 16 * 2**20

#: Newest throws whose rows, and their primary-key entries, the quick check reads.
QUICK_CHECK_TAIL = 4096

_SCHEMA = (
    """
CREATE TABLE IF NOT EXISTS meta (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS runs (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    started_at REAL NOT NULL,
    code_version TEXT NOT NULL,
    space TEXT NOT NULL,
    config TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS throws (
    run_id INTEGER NOT NULL REFERENCES runs(id),
    seq INTEGER NOT NULL CHECK (seq >= 1),
    started_at REAL NOT NULL,
    finished_at REAL NOT NULL,
    context TEXT NOT NULL,
    action TEXT NOT NULL,
    outcome INTEGER NOT NULL CHECK (outcome IN (-1, 0, 1)),
    reason TEXT NOT NULL DEFAULT '',
    details TEXT NOT NULL DEFAULT '{}',
    model TEXT NOT NULL DEFAULT '',
    acquisition TEXT NOT NULL DEFAULT '',
    p_success REAL,
    p_lower REAL,
    p_upper REAL,
    decision_s REAL,
    refit_s REAL,
    model_n INTEGER,
    robot_s REAL,
    detect_s REAL,
    commit_s REAL,
    loop_refit_s REAL,
    loop_table_s REAL,
    backlog INTEGER,
    cycle_s REAL,
    PRIMARY KEY (run_id, seq)
);
"""
    + """
CREATE TABLE IF NOT EXISTS detections (
    run_id INTEGER NOT NULL REFERENCES runs(id),
    seq INTEGER NOT NULL,
    change_seq INTEGER NOT NULL,
    detected_at REAL NOT NULL,
    adaptation TEXT NOT NULL,
    evidence TEXT NOT NULL,
    PRIMARY KEY (run_id, seq)
);
"""
)

_DETECTIONS_TABLE = _SCHEMA[_SCHEMA.index("CREATE TABLE IF NOT EXISTS detections") :]

#: Each run's totals (schema 5), kept by triggers in every transaction that writes throws, so
#: the figures of ``bothrow runs`` cost the same at a million throws as at ten: counts, the sum
#: and count of every logged time (``n_X``/``sum_X``), the largest backlog and refit.
_TOTALS: tuple[tuple[str, str], ...] = (
    ("decision", "decision_s"),
    ("robot", "robot_s"),
    ("detect", "detect_s"),
    ("commit", "commit_s"),
    ("loop_refit", "loop_refit_s"),
    ("loop_table", "loop_table_s"),
    ("backlog", "backlog"),
    ("cycle", "cycle_s"),
)


def _max_of(column: str, value: str) -> str:
    return (
        f"{column} = CASE WHEN {value} IS NULL THEN {column} WHEN {column} IS NULL "
        f"OR {value} > {column} THEN {value} ELSE {column} END"
    )


_TOTALS_SCHEMA = (
    "CREATE TABLE IF NOT EXISTS run_totals (run_id INTEGER PRIMARY KEY REFERENCES runs(id), "
    "throws INTEGER NOT NULL DEFAULT 0, successes INTEGER NOT NULL DEFAULT 0, "
    "failures INTEGER NOT NULL DEFAULT 0, unknown INTEGER NOT NULL DEFAULT 0, "
    "last_seq INTEGER NOT NULL DEFAULT 0, last_at REAL, "
    + "".join(
        f"n_{n} INTEGER NOT NULL DEFAULT 0, sum_{n} {'INTEGER' if n == 'backlog' else 'REAL'} "
        "NOT NULL DEFAULT 0, "
        for n, _ in _TOTALS
    )
    + "max_backlog INTEGER, max_refit REAL, refit_waits INTEGER NOT NULL DEFAULT 0, "
    "cycle_successes INTEGER NOT NULL DEFAULT 0);\n"
    "CREATE TRIGGER IF NOT EXISTS throws_totals_insert AFTER INSERT ON throws BEGIN "
    "INSERT OR IGNORE INTO run_totals (run_id) VALUES (NEW.run_id); "
    "UPDATE run_totals SET throws = throws + 1, successes = successes + (NEW.outcome = 1), "
    "failures = failures + (NEW.outcome = 0), unknown = unknown + (NEW.outcome = -1), "
    "last_seq = MAX(last_seq, NEW.seq), "
    + _max_of("last_at", "NEW.finished_at")
    + ", "
    + "".join(
        f"n_{n} = n_{n} + (NEW.{c} IS NOT NULL), sum_{n} = sum_{n} + COALESCE(NEW.{c}, 0), "
        for n, c in _TOTALS
    )
    + _max_of("max_backlog", "NEW.backlog")
    + ", "
    + _max_of("max_refit", "NEW.refit_s")
    + ", refit_waits = refit_waits + COALESCE(NEW.loop_refit_s > 0, 0), "
    "cycle_successes = cycle_successes + (NEW.outcome = 1 AND NEW.cycle_s IS NOT NULL) "
    "WHERE run_id = NEW.run_id; END;\n"
    "CREATE TRIGGER IF NOT EXISTS throws_totals_commit AFTER UPDATE OF commit_s ON throws BEGIN "
    "UPDATE run_totals SET n_commit = n_commit + (NEW.commit_s IS NOT NULL) "
    "- (OLD.commit_s IS NOT NULL), "
    "sum_commit = sum_commit + COALESCE(NEW.commit_s, 0) - COALESCE(OLD.commit_s, 0) "
    "WHERE run_id = NEW.run_id; END;\n"
)

#: Each run's totals recomputed from its throws (a migration to schema 5).
_TOTALS_FILL = (
    "INSERT OR REPLACE INTO run_totals SELECT run_id, COUNT(*), SUM(outcome = 1), "
    "SUM(outcome = 0), SUM(outcome = -1), MAX(seq), MAX(finished_at), "
    + "".join(f"COUNT({c}), COALESCE(SUM({c}), 0), " for _, c in _TOTALS)
    + "MAX(backlog), MAX(refit_s), COALESCE(SUM(loop_refit_s > 0), 0), "
    "SUM(outcome = 1 AND cycle_s IS NOT NULL) FROM throws GROUP BY run_id"
)

#: The decision times of each run in order, so its percentiles are a walk along this index
#: rather than a sort of every throw (an index adds nothing to the data: a log without it,
#: written by an older bothrow, gets it when a writer opens it).
_DECISION_INDEX = (
    "CREATE INDEX IF NOT EXISTS throws_decision ON throws (run_id, decision_s) "
    "WHERE decision_s IS NOT NULL"
)

#: Columns added by schema 2 (the throw's time split), with their SQL types.
_TIMING_COLUMNS = (
    ("robot_s", "REAL"),
    ("detect_s", "REAL"),
    ("commit_s", "REAL"),
    ("loop_refit_s", "REAL"),
    ("loop_table_s", "REAL"),
    ("backlog", "INTEGER"),
)

#: Columns added by schema 3 (the cell's cycle time), with their SQL types.
_CYCLE_COLUMNS = (("cycle_s", "REAL"),)

_THROW_FIELDS = (
    "run_id",
    "seq",
    "started_at",
    "finished_at",
    "context",
    "action",
    "outcome",
    "reason",
    "details",
    "model",
    "acquisition",
    "p_success",
    "p_lower",
    "p_upper",
    "decision_s",
    "refit_s",
    "model_n",
) + tuple(name for name, _ in _TIMING_COLUMNS + _CYCLE_COLUMNS)

#: Fields of a schema-2 row (and of a CSV export written before cycle times).
_V2_FIELDS = _THROW_FIELDS[: -len(_CYCLE_COLUMNS)]
#: Fields of a schema-1 row (and of a CSV export written before the time split).
_V1_FIELDS = _V2_FIELDS[: -len(_TIMING_COLUMNS)]


@dataclass(frozen=True)
class ThrowRecord:
    """One stored throw (see the module docstring for the meaning of each field).

    Args:
        run_id: The run.
        seq: Sequence number within the run, from 1.
        started_at: Unix time the context arrived, s.
        finished_at: Unix time the outcome was known, s.
        context: The context, SI units.
        action: The action thrown, SI units.
        outcome: ``1`` success, ``0`` failure, ``-1`` unknown.
        reason: The cell's reason for the outcome.
        details: Anything else the cell reported (JSON-serialisable).
        model: Name of the model that decided.
        acquisition: Name of the acquisition that decided.
        p_success: Predicted success probability of the action, or None.
        p_lower: Lower end of the predicted 90% band, or None.
        p_upper: Upper end of the predicted 90% band, or None.
        decision_s: Time from context to action, s.
        refit_s: Duration of the refit that produced the deciding model, s.
        model_n: Number of known throws the deciding model was fitted on (0: no model yet).
        robot_s: Time of the cell's throw less detection, s.
        detect_s: Detection time, where the cell reports it (``details["detect_s"]``), s.
        commit_s: Time this row took to commit, s (written after the commit).
        loop_refit_s: The loop's time on refits before this decision (a synchronous fit, or a
            wait at the staleness bound), s.
        loop_table_s: The loop's time on decision tables before this decision, s.
        backlog: Known outcomes logged before this decision that the deciding model had not
            been fitted on.
        cycle_s: The cell's cycle time for this throw (trigger to ready for the next pick),
            s, or None where the cell reports none.
    """

    run_id: int
    seq: int
    started_at: float
    finished_at: float
    context: tuple[float, ...]
    action: tuple[float, ...]
    outcome: int
    reason: str = ""
    details: dict[str, Any] = field(default_factory=dict)
    model: str = ""
    acquisition: str = ""
    p_success: float | None = None
    p_lower: float | None = None
    p_upper: float | None = None
    decision_s: float | None = None
    refit_s: float | None = None
    model_n: int | None = None
    robot_s: float | None = None
    detect_s: float | None = None
    commit_s: float | None = None
    loop_refit_s: float | None = None
    loop_table_s: float | None = None
    backlog: int | None = None
    cycle_s: float | None = None

    @property
    def result(self) -> Outcome:
        """The outcome as an :class:`~bothrow.types.Outcome` (with its cycle time, if stored)."""
        return Outcome(self.outcome, self.reason, self.details, cycle_time=self.cycle_s)


@dataclass(frozen=True)
class RunInfo:
    """A run and its figures.

    Args:
        id: Run id.
        started_at: Unix time the run started, s.
        code_version: bothrow version that started it.
        space: Its context and action spaces.
        config: Its configuration (cell, preset, seed, ...).
        throws: Number of stored throws.
        successes: Successful throws.
        failures: Failed throws (misses).
        unknown: Throws with an unknown outcome.
        last_seq: Highest sequence number (0 for an empty run).
        last_at: Unix time of the last throw, or None.
        cycle_s: Mean cycle time of the throws whose cell reported one, s (None when none did).
        cycle_known: Number of throws with a cycle time.
        cycle_successes: Successes among them.
    """

    id: int
    started_at: float
    code_version: str
    space: Space
    config: dict[str, Any]
    throws: int
    successes: int
    failures: int
    unknown: int
    last_seq: int
    last_at: float | None
    cycle_s: float | None = None
    cycle_known: int = 0
    cycle_successes: int = 0

    @property
    def success_rate(self) -> float:
        """Successes over known outcomes (NaN for a run without any)."""
        known = self.successes + self.failures
        return self.successes / known if known else math.nan

    @property
    def sorted_per_minute(self) -> float | None:
        """Objects in the bucket per minute of robot cycle time, misses counted as lost time.

        Over the throws with a cycle time; None when no throw has one (an old log).
        """
        if not self.cycle_known or self.cycle_s is None:
            return None
        return 60.0 * self.cycle_successes / (self.cycle_s * self.cycle_known)


def _code_version() -> str:
    from bothrow import __version__

    return __version__


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"{type(x).__name__} is not JSON-serialisable")


def _cycle_seconds(x: Any) -> float | None:
    """A cycle time for the log: None stays None; otherwise finite and > 0 (s), or refused."""
    if x is None:
        return None
    v = float(x)
    if not (math.isfinite(v) and v > 0):
        raise InvalidInput(f"cycle_s={x!r} s must be finite and > 0")
    return v


def _json_float(x: Any) -> float | None:
    return None if x is None else float(x)


def _space_json(space: Space) -> str:
    return json.dumps(space.describe(), sort_keys=True)


def _space_difference(a: Space, b: Space) -> str:
    """A readable description of how two spaces differ ("" when equal)."""
    parts: list[str] = []
    for kind in ("context", "action"):
        ba, bb = getattr(a, kind), getattr(b, kind)
        if ba.describe() != bb.describe():
            parts.append(
                f"{kind} {list(zip(ba.names, ba.lower, ba.upper, strict=True))} != "
                f"{list(zip(bb.names, bb.lower, bb.upper, strict=True))}"
            )
    return "; ".join(parts)


def _open_error(path: str, exc: sqlite3.DatabaseError) -> StoreError:
    """The :class:`StoreError` for a database error met while opening ``path``.

    SQLite opens a file it may not write read-only, without an error; the first write (creating
    the tables, or switching to WAL) then fails with ``SQLITE_READONLY``. Where the folder is
    not writable, the WAL's ``-shm`` file cannot be created (``SQLITE_CANTOPEN``).
    """
    name = getattr(exc, "sqlite_errorname", "") or ""
    text = str(exc)
    if name.startswith("SQLITE_READONLY") or "readonly database" in text:
        return StoreError(
            f"the throw log {path!r} is read-only ({text}): bothrow writes every throw to it, "
            "so it needs write access to the file and its folder"
        )
    if name.startswith("SQLITE_CANTOPEN") or "unable to open database file" in text:
        return StoreError(
            f"cannot open the throw log {path!r} for writing ({text}): its folder must be "
            "writable (SQLite keeps the -wal and -shm files beside it)"
        )
    if name.startswith("SQLITE_CORRUPT") or "malformed" in text:
        return StoreError(f"the throw log {path!r} is corrupt (reading its schema: {text})")
    return StoreError(f"{path!r} is not a bothrow throw log (corrupt or not SQLite: {text})")


def _check_last(last: Any) -> None:
    if isinstance(last, bool) or not isinstance(last, int | np.integer) or last < 1:
        raise InvalidInput(f"last={last!r} must be a positive number of throws")


def _left_by_a_crash(path: str) -> bool:
    """Whether the log's previous writer did not close cleanly.

    SQLite removes the write-ahead log when the last connection closes; a non-empty one left
    while no learner holds a run's lease (a lock file beside the store, see :class:`_RunLease`)
    is a writer's that was killed, or a machine's that lost power.
    """
    import fcntl
    import glob

    try:
        if os.path.getsize(path + "-wal") == 0:
            return False
    except OSError:
        return False
    for lock in glob.glob(glob.escape(path) + "-run*.lock"):
        try:
            fd = os.open(lock, os.O_RDONLY | os.O_CLOEXEC)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return False  # a live learner: the log is its, and in use
        except OSError:
            pass
        finally:
            os.close(fd)  # also drops the probe's shared lock
    return True


class _RunLease:
    """An exclusive lease on one run: a ``flock`` on a lock file beside the store.

    The kernel releases a ``flock`` when its holder's last descriptor closes, so a holder killed
    by SIGKILL, or a crashed machine's reboot, never leaves the run leased. The file itself
    stays (deleting it would let two processes lock two different files of the same name); it
    holds the holder's pid, host and start time, for the refusal message only.
    """

    def __init__(self, lock_path: str, run_id: int, store_path: str) -> None:
        import fcntl

        self.path = lock_path
        try:
            fd = os.open(lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise StoreError(
                f"cannot create the lease file {lock_path!r} for run {run_id}: "
                f"{exc.strerror or exc}"
            ) from exc
        try:
            # A few short tries: a probe of _left_by_a_crash holds it for microseconds.
            for delay in (0.005, 0.02, 0.0):
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if not delay:
                        raise
                    time.sleep(delay)
        except BlockingIOError:
            holder = _lease_holder(fd)
            os.close(fd)
            raise StoreError(
                f"run {run_id} of the throw log {store_path!r} is leased by {holder}: another "
                "'bothrow learn' is running it; stop that one first (the lease ends with its "
                f"process; lock file {lock_path!r})"
            ) from None
        except OSError as exc:
            os.close(fd)
            raise StoreError(f"cannot lock {lock_path!r} for run {run_id}: {exc}") from exc
        info = {
            "pid": os.getpid(),
            "host": os.uname().nodename,
            "since": time.strftime("%Y-%m-%d %H:%M:%S %z"),
        }
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
        self._fd: int | None = fd

    def release(self) -> None:
        """Give the lease up (idempotent)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def _lease_holder(fd: int) -> str:
    """The holder written in a lease file, in words ("an unknown process" if unreadable)."""
    try:
        info = json.loads(os.pread(fd, 4096, 0).decode())
        return f"pid {int(info['pid'])} on {info['host']} since {info['since']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "an unknown process"


def csv_columns(space: Space, timings: bool | str = True) -> list[str]:
    """Header of a CSV export for ``space``: one column per context and action dimension.

    Args:
        space: The store's spaces.
        timings: Include the time-split columns of schema 2 and the cycle time of schema 3
            (True); ``"no-cycle"``: the schema-2 header; False: the schema-1 header (an
            export written before those columns lacks them, and still imports).
    """
    fields = _THROW_FIELDS if timings else _V1_FIELDS
    if timings == "no-cycle":
        fields = _V2_FIELDS
    return (
        ["seq", "started_at", "finished_at"]
        + [f"context.{n}" for n in space.context.names]
        + [f"action.{n}" for n in space.action.names]
        + list(fields[fields.index("outcome") :])
    )


class Store:
    """The throw log, an SQLite database (a file path, or ``":memory:"`` for tests).

    Args:
        path: Database file; created (with its folder) if missing.
        space: The spaces the caller works in. A new store adopts it; an existing store with
            another space is refused. None accepts the store's own space (read it from
            :attr:`space`).
        synchronous: SQLite ``synchronous`` level: ``"FULL"`` (default) survives power loss as
            well as a killed process; ``"NORMAL"`` survives a killed process, and is faster.
        read_only: Open an existing log for reading only (SQLite ``mode=ro``): nothing is
            created, migrated or written, and a writer in another process (``bothrow learn``)
            goes on committing while this handle reads (a WAL reader never blocks it). A log of
            an older schema reads its missing columns as None.
        check: The integrity check of an existing log on opening (a read-only handle makes
            none: it writes nothing, and a damaged page fails its read). ``"full"``: SQLite's
            ``PRAGMA quick_check``, every page of the file (2 s of CPU at a million throws).
            ``"quick"``: bounded work whatever the log's length: the file header, the schema
            and ``meta``, ``quick_check`` of every table but ``throws``, and the newest
            :data:`QUICK_CHECK_TAIL` throws read in full, each found again through the primary
            key (the pages written last, where a lost write lands). ``"auto"`` (default):
            ``"full"`` for a log of at most :data:`FULL_CHECK_BYTES`, or when the previous
            writer did not close cleanly (a non-empty write-ahead log is left while no learner
            holds a run's lease), else ``"quick"``. :attr:`checked` says which ran.

    Raises:
        StoreError: If the file is not a bothrow log (corrupt, foreign, or a newer schema), or
            holds another space; with ``read_only``, also if it does not exist.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        space: Space | None = None,
        synchronous: str = "FULL",
        *,
        read_only: bool = False,
        check: str = "auto",
    ) -> None:
        if synchronous.upper() not in ("FULL", "NORMAL", "EXTRA"):
            raise InvalidInput(f"synchronous={synchronous!r} is not FULL, NORMAL or EXTRA")
        if check not in CHECKS:
            raise InvalidInput(f"check={check!r} is not one of {', '.join(CHECKS)}")
        self.path = str(path)
        self.read_only = bool(read_only)
        self._columns: str | None = None
        self._leases: dict[int, _RunLease] = {}
        #: The check made on opening: ``"full"``, ``"quick"`` or ``"none"`` (a new log, or a
        #: read-only handle).
        self.checked = "none"
        if self.read_only:
            self._open_read_only(space)
            return
        self._check = check
        if check == "auto" and self.path != ":memory:":
            p = Path(self.path)
            small = not p.is_file() or p.stat().st_size <= FULL_CHECK_BYTES
            crashed = not small and _left_by_a_crash(self.path)
            if crashed:
                log.info("%s: the previous writer did not close cleanly: full check", self.path)
            self._check = "full" if small or crashed else "quick"
        if self.path != ":memory:":
            p = Path(self.path)
            if p.is_dir():
                raise StoreError(f"store path {self.path!r} is a folder, not a database file")
            try:
                p.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise StoreError(
                    f"cannot create the throw log's folder {str(p.parent)!r}: {exc.strerror or exc}"
                ) from exc
        try:
            self._db = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
        except sqlite3.Error as exc:
            raise StoreError(f"cannot open the throw log {self.path!r}: {exc}") from exc
        try:
            self._db.execute("PRAGMA foreign_keys = ON")
            self._check_and_create()
            self._db.execute("PRAGMA journal_mode = WAL")
            self._db.execute(f"PRAGMA synchronous = {synchronous.upper()}")
        except sqlite3.DatabaseError as exc:
            self._db.close()
            raise _open_error(self.path, exc) from exc
        except BaseException:
            self._db.close()
            raise
        self._space = self._stored_space()
        if space is not None:
            if self._space is None:
                self._space = space
            elif _space_json(self._space) != _space_json(space):
                diff = _space_difference(self._space, space)
                self._db.close()
                raise StoreError(f"the throw log {self.path!r} holds another space: {diff}")

    # -- opening ------------------------------------------------------------------------------

    def _open_read_only(self, space: Space | None) -> None:
        p = Path(self.path)
        if self.path == ":memory:":
            raise StoreError("a read-only throw log must be a file, not ':memory:'")
        if not p.is_file():
            what = "is a folder, not a throw log" if p.is_dir() else "does not exist"
            raise StoreError(f"no throw log at {self.path!r}: the file {what}")
        uri = f"{p.resolve().as_uri()}?mode=ro"
        try:
            self._db = sqlite3.connect(uri, uri=True, timeout=30.0, isolation_level=None)
            self._db.execute("PRAGMA query_only = ON")
            self._check_and_create()
        except sqlite3.DatabaseError as exc:
            self._db.close()
            raise StoreError(f"cannot read the throw log {self.path!r}: {exc}") from exc
        except BaseException:
            self._db.close()
            raise
        self._space = self._stored_space()
        if space is not None and self._space is not None:
            if _space_json(self._space) != _space_json(space):
                diff = _space_difference(self._space, space)
                self._db.close()
                raise StoreError(f"the throw log {self.path!r} holds another space: {diff}")

    def _check_and_create(self) -> None:
        tables = {
            r[0]
            for r in self._db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")
            if not r[0].startswith("sqlite_")
        }
        if not tables and self.read_only:
            raise StoreError(f"{self.path!r} is an empty database, not a bothrow throw log")
        if not tables:
            # One script, one transaction; OR IGNORE lets two processes create it at once.
            self._db.executescript(
                "BEGIN IMMEDIATE;"
                + _SCHEMA
                + "INSERT OR IGNORE INTO meta (key, value) VALUES ('application', '"
                + _APPLICATION
                + "');"
                + "INSERT OR IGNORE INTO meta (key, value) VALUES ('schema_version', '"
                + str(SCHEMA_VERSION)
                + "');"
                + _DECISION_INDEX
                + ";"
                + _TOTALS_SCHEMA
                + "COMMIT;"
            )
            return
        if "meta" not in tables:
            raise StoreError(
                f"{self.path!r} is an SQLite database but not a bothrow throw log "
                f"(tables: {', '.join(sorted(tables))})"
            )
        meta = dict(self._db.execute("SELECT key, value FROM meta").fetchall())
        if meta.get("application") != _APPLICATION:
            raise StoreError(
                f"{self.path!r} is not a bothrow throw log (application "
                f"{meta.get('application')!r})"
            )
        version = meta.get("schema_version", "")
        if not version.isdigit():
            raise StoreError(f"{self.path!r} has an unreadable schema version {version!r}")
        if int(version) > SCHEMA_VERSION:
            raise StoreError(
                f"{self.path!r} has schema version {version}, newer than this bothrow's "
                f"{SCHEMA_VERSION}: upgrade bothrow"
            )
        missing = {"runs", "throws"} - tables
        if missing:
            raise StoreError(f"{self.path!r} lacks the tables {', '.join(sorted(missing))}")
        if not self.read_only:
            self._integrity(tables)
        if int(version) < SCHEMA_VERSION and not self.read_only:
            self._migrate(int(version))
        if not self.read_only:
            sql = "SELECT name FROM sqlite_schema WHERE type = 'index'"
            if "throws_decision" not in {r[0] for r in self._db.execute(sql)}:
                with self._transaction() as db:
                    db.execute(_DECISION_INDEX)

    def _integrity(self, tables: set[str]) -> None:
        """The check on opening (``self._check``), before anything is written."""
        db = self._db
        kind = "quick" if self._check == "quick" else "full"
        try:
            if kind == "full":
                problems = [str(r[0]) for r in db.execute("PRAGMA quick_check")]
            else:
                problems = self._quick_check()
        except sqlite3.DatabaseError as exc:
            name = getattr(exc, "sqlite_errorname", "") or ""
            corrupt = name.startswith(("SQLITE_CORRUPT", "SQLITE_NOTADB"))
            if not (corrupt or "malformed" in str(exc)):
                raise
            problems = [str(exc)]
        self.checked = kind
        if problems != ["ok"]:
            lines = [
                line.strip()
                for p in problems
                for line in p.splitlines()
                if line.strip() and not line.startswith("*** in database")
            ]
            more = f" (and {len(lines) - 5} more)" if len(lines) > 5 else ""
            raise StoreError(
                f"the throw log {self.path!r} is corrupt ({kind} check): "
                f"{'; '.join(lines[:5])}{more}"
            )

    def _quick_check(self) -> list[str]:
        """The bounded check (see :class:`Store`): its problems, or ``["ok"]``."""
        db = self._db
        problems: list[str] = []
        small = [
            str(r[0])
            for r in db.execute(
                "SELECT name FROM sqlite_schema WHERE type = 'table' AND name != 'throws'"
            )
        ]
        for table in [*small, "sqlite_schema"]:
            found = [str(r[0]) for r in db.execute(f'PRAGMA quick_check("{table}")')]
            problems += [p for p in found if p != "ok"]
        # The newest rows, decoded, and each found again through the primary key's index.
        have = {r[1] for r in db.execute("PRAGMA table_info(throws)")}
        fields = ", ".join(f for f in _THROW_FIELDS if f in have)
        tail = db.execute(
            f"SELECT {fields} FROM throws ORDER BY rowid DESC LIMIT ?", (QUICK_CHECK_TAIL,)
        ).fetchall()
        for r in tail:
            for text in (r[4], r[5], r[8]):
                try:
                    json.loads(text)
                except (TypeError, ValueError) as exc:
                    problems.append(f"throw {r[0]}/{r[1]} holds unreadable JSON {text!r}: {exc}")
                    break
        index = db.execute(
            "SELECT name FROM sqlite_schema WHERE type = 'index' AND tbl_name = 'throws' "
            "AND name LIKE 'sqlite_autoindex_%'"
        ).fetchone()
        if index is not None:
            lost = db.execute(
                "SELECT COUNT(*) FROM (SELECT run_id, seq FROM throws ORDER BY rowid DESC "
                f"LIMIT ?) t WHERE NOT EXISTS (SELECT 1 FROM throws u INDEXED BY {index[0]} "
                "WHERE u.run_id = t.run_id AND u.seq = t.seq)",
                (QUICK_CHECK_TAIL,),
            ).fetchone()[0]
            if lost:
                problems.append(f"{lost} of the newest throws are missing from the primary key")
        return problems[:5] or ["ok"]

    def _migrate(self, version: int) -> None:
        """Bring an older log to the current schema (one transaction; idempotent)."""
        with self._transaction() as db:
            have = {r[1] for r in db.execute("PRAGMA table_info(throws)")}
            for name, kind in _TIMING_COLUMNS + _CYCLE_COLUMNS:
                if name not in have:
                    db.execute(f"ALTER TABLE throws ADD COLUMN {name} {kind}")
            db.execute(_DETECTIONS_TABLE)
            for statement in _TOTALS_SCHEMA.strip().split(";\n"):
                db.execute(statement)
            db.execute(_TOTALS_FILL)
            db.execute(
                "UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION),)
            )
        log.info("migrated %s from schema %d to %d", self.path, version, SCHEMA_VERSION)

    def _stored_space(self) -> Space | None:
        row = self._db.execute("SELECT value FROM meta WHERE key = 'space'").fetchone()
        if row is None:
            return None
        try:
            return Space.from_description(json.loads(row[0]))
        except (ValueError, InvalidInput) as exc:
            raise StoreError(f"{self.path!r} holds an unreadable space: {exc}") from exc

    class _Tx:
        def __init__(self, db: sqlite3.Connection) -> None:
            self.db = db

        def __enter__(self) -> sqlite3.Connection:
            self.db.execute("BEGIN IMMEDIATE")
            return self.db

        def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
            if exc_type is None:
                self.db.execute("COMMIT")
            else:
                self.db.execute("ROLLBACK")

    def _transaction(self) -> Store._Tx:
        if self._db.in_transaction:
            raise StoreError("nested transaction on the throw log")
        return Store._Tx(self._db)

    @property
    def space(self) -> Space | None:
        """The store's spaces (None for a new store that was opened without one)."""
        return self._space

    def lease_run(self, run_id: int) -> None:
        """Take the exclusive lease on a run, held until :meth:`close` (or the process ends).

        ``bothrow learn`` leases its run before the first throw, so a second learner on the
        same run is refused before its robot moves (not at its first commit, after a throw).
        The lease is a lock on the file ``<store>-run<id>.lock`` beside the store, which the
        kernel releases when the holding process dies, however it dies. A ``":memory:"`` store
        is private to its handle and needs no lease.

        Args:
            run_id: The run.

        Raises:
            StoreError: If another handle, in this process or another, holds the lease; the
                message names the run and the holder (pid, host, since when).
        """
        run_id = int(run_id)
        if self.read_only:
            raise StoreError(
                f"the throw log {self.path!r} is open read-only: it cannot lease a run"
            )
        if self.path == ":memory:" or run_id in self._leases:
            return
        self._leases[run_id] = _RunLease(f"{self.path}-run{run_id}.lock", run_id, self.path)

    def close(self) -> None:
        """Close the database and release the run leases (idempotent)."""
        for lease in self._leases.values():
            lease.release()
        self._leases.clear()
        try:
            self._db.close()
        except sqlite3.Error:  # pragma: no cover - closing a broken connection
            pass

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def integrity_check(self) -> str:
        """SQLite's ``PRAGMA integrity_check``: ``"ok"`` for an intact file."""
        return str(self._db.execute("PRAGMA integrity_check").fetchone()[0])

    # -- runs ---------------------------------------------------------------------------------

    def start_run(self, config: dict[str, Any], space: Space | None = None) -> int:
        """Start a new run and return its id.

        Args:
            config: The run's configuration (JSON-serialisable): cell, preset, seed, ...
            space: The run's spaces; the store's own by default. A new store adopts it.

        Raises:
            StoreError: If ``space`` differs from the store's, or no space is known.
            InvalidInput: If ``config`` is not JSON-serialisable.
        """
        space = space or self._space
        if space is None:
            raise StoreError("a new throw log needs a space: pass space= to Store or start_run")
        if self._space is not None and _space_json(space) != _space_json(self._space):
            raise StoreError(
                f"run space differs from the throw log's: {_space_difference(self._space, space)}"
            )
        try:
            config_json = json.dumps(config, sort_keys=True)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"run config {config!r} is not JSON-serialisable: {exc}") from exc
        with self._transaction() as db:
            db.execute(
                "INSERT OR IGNORE INTO meta (key, value) VALUES ('space', ?)", (_space_json(space),)
            )
            cur = db.execute(
                "INSERT INTO runs (started_at, code_version, space, config) VALUES (?, ?, ?, ?)",
                (time.time(), _code_version(), _space_json(space), config_json),
            )
        self._space = space
        run_id = int(cur.lastrowid or 0)
        log.info("started run %d in %s", run_id, self.path)
        return run_id

    def runs(self) -> list[RunInfo]:
        """Every run with its figures, oldest first."""
        return [info for info, _ in self._run_rows(figures=False)]

    def runs_with_figures(self, last: int = 100) -> list[tuple[RunInfo, dict[str, Any]]]:
        """Every run with its :meth:`figures`, oldest first: one pass over the throws for all.

        Raises:
            InvalidInput: If ``last`` is not a positive integer.
        """
        _check_last(last)
        return [
            (info, self._figures(info, agg, last)) for info, agg in self._run_rows(figures=True)
        ]

    def _run_rows(
        self, figures: bool, run_id: int | None = None
    ) -> list[tuple[RunInfo, tuple[Any, ...]]]:
        """Each run's :class:`RunInfo` and, with ``figures``, the aggregates of its figures.

        From ``run_totals`` (schema 5); a read-only handle on an older log computes them in
        one pass over its throws.
        """
        where, params = ("WHERE r.id = ?", (int(run_id),)) if run_id is not None else ("", ())
        tables = {r[0] for r in self._db.execute("SELECT name FROM sqlite_schema")}
        if "run_totals" in tables:
            means = "".join(
                f"1e3 * t.sum_{n} / t.n_{n}, " for n, _ in _TOTALS if n not in ("backlog", "cycle")
            )
            extra = (
                f", {means}1.0 * t.sum_backlog / t.n_backlog, t.max_backlog, t.refit_waits, "
                "t.n_loop_refit, t.max_refit, COALESCE(t.n_decision, 0), "
                "CASE WHEN t.n_cycle > 0 THEN t.sum_cycle END"
                if figures
                else ""
            )
            rows = self._db.execute(
                f"""
                SELECT r.id, r.started_at, r.code_version, r.space, r.config,
                       COALESCE(t.throws, 0), COALESCE(t.successes, 0),
                       COALESCE(t.failures, 0), COALESCE(t.unknown, 0),
                       COALESCE(t.last_seq, 0), t.last_at, t.sum_cycle / t.n_cycle,
                       COALESCE(t.n_cycle, 0), COALESCE(t.cycle_successes, 0){extra}
                FROM runs r LEFT JOIN run_totals t ON t.run_id = r.id {where} ORDER BY r.id
                """,
                params,
            ).fetchall()
            return self._run_infos(rows)
        # A read-only handle on an older schema reads the columns it lacks as NULL.
        have = {r[1] for r in self._db.execute("PRAGMA table_info(throws)")}
        c = {n: (f"t.{n}" if n in have else "NULL") for n in _THROW_FIELDS}
        extra = (
            f""",
            1e3 * AVG({c["decision_s"]}), 1e3 * AVG({c["robot_s"]}), 1e3 * AVG({c["detect_s"]}),
            1e3 * AVG({c["commit_s"]}), 1e3 * AVG({c["loop_refit_s"]}),
            1e3 * AVG({c["loop_table_s"]}), AVG({c["backlog"]}), MAX({c["backlog"]}),
            SUM({c["loop_refit_s"]} > 0), COUNT({c["loop_refit_s"]}), MAX(t.refit_s),
            COUNT(t.decision_s), SUM({c["cycle_s"]})"""
            if figures
            else ""
        )
        rows = self._db.execute(
            f"""
            SELECT r.id, r.started_at, r.code_version, r.space, r.config,
                   COUNT(t.seq), COALESCE(SUM(t.outcome = 1), 0), COALESCE(SUM(t.outcome = 0), 0),
                   COALESCE(SUM(t.outcome = -1), 0), COALESCE(MAX(t.seq), 0), MAX(t.finished_at),
                   AVG({c["cycle_s"]}), COUNT({c["cycle_s"]}),
                   COALESCE(SUM(t.outcome = 1 AND {c["cycle_s"]} IS NOT NULL), 0){extra}
            FROM runs r LEFT JOIN throws t ON t.run_id = r.id {where}
            GROUP BY r.id ORDER BY r.id
            """,
            params,
        ).fetchall()
        return self._run_infos(rows)

    @staticmethod
    def _run_infos(rows: list[Any]) -> list[tuple[RunInfo, tuple[Any, ...]]]:
        return [
            (
                RunInfo(
                    id=int(r[0]),
                    started_at=float(r[1]),
                    code_version=str(r[2]),
                    space=Space.from_description(json.loads(r[3])),
                    config=json.loads(r[4]),
                    throws=int(r[5]),
                    successes=int(r[6]),
                    failures=int(r[7]),
                    unknown=int(r[8]),
                    last_seq=int(r[9]),
                    last_at=None if r[10] is None else float(r[10]),
                    cycle_s=None if r[11] is None else float(r[11]),
                    cycle_known=int(r[12]),
                    cycle_successes=int(r[13]),
                ),
                tuple(r[14:]),
            )
            for r in rows
        ]

    def run(self, run_id: int | None = None) -> RunInfo:
        """One run (the latest when ``run_id`` is None).

        Raises:
            StoreError: If there is no such run.
        """
        runs = self.runs()
        if not runs:
            raise StoreError(f"the throw log {self.path!r} holds no runs")
        if run_id is None:
            return runs[-1]
        for r in runs:
            if r.id == int(run_id):
                return r
        raise StoreError(
            f"run {run_id!r} is not in {self.path!r} (runs: {', '.join(str(r.id) for r in runs)})"
        )

    # -- throws -------------------------------------------------------------------------------

    def next_seq(self, run_id: int) -> int:
        """The sequence number the run's next throw gets."""
        return self._next_seq(self._db, run_id)

    def n_throws(self, run_id: int) -> int:
        """Number of stored throws of a run."""
        row = self._db.execute(
            "SELECT COUNT(*) FROM throws WHERE run_id = ?", (int(run_id),)
        ).fetchone()
        return int(row[0])

    def _row(self, rec: ThrowRecord) -> tuple[Any, ...]:
        space = self._space
        if space is None:
            raise StoreError("the throw log has no space yet: start a run first")
        s = space.context.validate(np.asarray(rec.context, dtype=np.float64))
        a = space.action.validate(np.asarray(rec.action, dtype=np.float64))
        Outcome.from_label(int(rec.outcome))
        if int(rec.seq) < 1:
            raise InvalidInput(f"seq={rec.seq!r} must be >= 1")
        for name in ("started_at", "finished_at"):
            v = float(getattr(rec, name))
            if not math.isfinite(v):
                raise InvalidInput(f"{name}={v!r} is not finite")
        try:
            details = json.dumps(dict(rec.details), sort_keys=True, default=_json_default)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"throw details {rec.details!r} are not JSON: {exc}") from exc
        return (
            int(rec.run_id),
            int(rec.seq),
            float(rec.started_at),
            float(rec.finished_at),
            json.dumps(s.tolist()),
            json.dumps(a.tolist()),
            int(rec.outcome),
            str(rec.reason),
            details,
            str(rec.model),
            str(rec.acquisition),
            _json_float(rec.p_success),
            _json_float(rec.p_lower),
            _json_float(rec.p_upper),
            _json_float(rec.decision_s),
            _json_float(rec.refit_s),
            None if rec.model_n is None else int(rec.model_n),
            _json_float(rec.robot_s),
            _json_float(rec.detect_s),
            _json_float(rec.commit_s),
            _json_float(rec.loop_refit_s),
            _json_float(rec.loop_table_s),
            None if rec.backlog is None else int(rec.backlog),
            _cycle_seconds(rec.cycle_s),
        )

    def record(self, rec: ThrowRecord, previous_commit: tuple[int, float] | None = None) -> None:
        """Commit one throw (its own transaction; durable when this returns).

        Args:
            rec: The throw.
            previous_commit: ``(seq, seconds)``: the commit time of an earlier throw of the same
                run, written in the same transaction (a row's commit time is known only after
                its commit).

        Raises:
            InvalidInput: If a value is invalid (outside the space, unknown outcome code, ...).
            StoreError: If the run does not exist or the sequence number is already taken.
        """
        self.record_many([rec], previous_commit)

    def set_commit_seconds(self, run_id: int, seq: int, seconds: float) -> None:
        """Write a stored throw's commit time, s (the last throw of a session has no successor)."""
        with self._transaction() as db:
            db.execute(
                "UPDATE throws SET commit_s = ? WHERE run_id = ? AND seq = ?",
                (float(seconds), int(run_id), int(seq)),
            )

    def record_many(
        self, records: Sequence[ThrowRecord], previous_commit: tuple[int, float] | None = None
    ) -> None:
        """Commit several throws in one transaction: all of them or, on any error, none.

        Args:
            records: The throws.
            previous_commit: ``(seq, seconds)`` of an earlier throw of the first record's run,
                whose commit time is written in the same transaction.
        """
        rows = [self._row(r) for r in records]
        if not rows:
            return
        placeholders = ", ".join("?" * len(_THROW_FIELDS))
        try:
            with self._transaction() as db:
                for run_id in {r[0] for r in rows}:
                    seqs = [r[1] for r in rows if r[0] == run_id]
                    expected = self._next_seq(db, run_id)
                    if seqs != list(range(expected, expected + len(seqs))):
                        raise StoreError(
                            f"run {run_id}: throws {seqs[:3]}... do not continue the run's "
                            f"sequence at {expected} (no gaps, no repeats)"
                        )
                db.executemany(
                    f"INSERT INTO throws ({', '.join(_THROW_FIELDS)}) VALUES ({placeholders})", rows
                )
                if previous_commit is not None:
                    db.execute(
                        "UPDATE throws SET commit_s = ? WHERE run_id = ? AND seq = ?",
                        (float(previous_commit[1]), rows[0][0], int(previous_commit[0])),
                    )
        except sqlite3.IntegrityError as exc:
            raise StoreError(f"cannot record throws {[r[:2] for r in rows][:3]}: {exc}") from exc

    def record_detection(
        self, run_id: int, seq: int, change_seq: int, adaptation: str, evidence: dict[str, Any]
    ) -> None:
        """Log a detected change of the cell (its own transaction).

        Args:
            run_id: The run.
            seq: The throw whose outcome raised the alarm (a stored throw).
            change_seq: The estimated first changed throw.
            adaptation: What the loop did about it (``transfer``, ``window``, ``none``).
            evidence: The test's evidence (JSON-serialisable).

        Raises:
            InvalidInput: If the evidence is not JSON or ``change_seq`` is after ``seq``.
            StoreError: If the throw is not stored or already has a detection.
        """
        if not 1 <= int(change_seq) <= int(seq):
            raise InvalidInput(f"change_seq={change_seq!r} must be in [1, seq={seq!r}]")
        try:
            text = json.dumps(dict(evidence), sort_keys=True, default=_json_default)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"detection evidence {evidence!r} is not JSON: {exc}") from exc
        try:
            with self._transaction() as db:
                if self._next_seq(db, run_id) <= int(seq):
                    raise StoreError(f"run {run_id} has no throw {seq} to attach a detection to")
                db.execute(
                    "INSERT INTO detections (run_id, seq, change_seq, detected_at, adaptation, "
                    "evidence) VALUES (?, ?, ?, ?, ?, ?)",
                    (int(run_id), int(seq), int(change_seq), time.time(), str(adaptation), text),
                )
        except sqlite3.IntegrityError as exc:
            raise StoreError(
                f"cannot record a detection at run {run_id} throw {seq}: {exc}"
            ) from exc

    def detections(self, run_id: int) -> list[dict[str, Any]]:
        """A run's detected changes, in throw order: dicts with the columns of ``detections``.

        A log written before detections were recorded (schema < 4) has none: a writable handle
        migrates it when it opens, and a read-only one (the dashboard's) reads ``[]``.
        """
        try:
            rows = self._db.execute(
                "SELECT seq, change_seq, detected_at, adaptation, evidence FROM detections "
                "WHERE run_id = ? ORDER BY seq",
                (int(run_id),),
            ).fetchall()
        except sqlite3.OperationalError:
            if self._db.execute(
                "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'detections'"
            ).fetchone():
                raise
            return []
        return [
            {
                "seq": int(r[0]),
                "change_seq": int(r[1]),
                "detected_at": float(r[2]),
                "adaptation": str(r[3]),
                "evidence": json.loads(r[4]),
            }
            for r in rows
        ]

    @staticmethod
    def _next_seq(db: sqlite3.Connection, run_id: int) -> int:
        row = db.execute(
            "SELECT COALESCE(MAX(seq), 0) FROM throws WHERE run_id = ?", (int(run_id),)
        ).fetchone()
        return int(row[0]) + 1

    def throws(self, run_id: int) -> list[ThrowRecord]:
        """Every stored throw of a run, in sequence order."""
        return list(self.iter_throws(run_id))

    def iter_throws(self, run_id: int, after: int = 0) -> Iterator[ThrowRecord]:
        """Iterate over a run's throws in sequence order (those with ``seq > after``)."""
        cur = self._db.execute(
            f"SELECT {self._select_fields()} FROM throws WHERE run_id = ? AND seq > ? ORDER BY seq",
            (int(run_id), int(after)),
        )
        for r in cur:
            yield ThrowRecord(
                run_id=int(r[0]),
                seq=int(r[1]),
                started_at=float(r[2]),
                finished_at=float(r[3]),
                context=tuple(json.loads(r[4])),
                action=tuple(json.loads(r[5])),
                outcome=int(r[6]),
                reason=str(r[7]),
                details=json.loads(r[8]),
                model=str(r[9]),
                acquisition=str(r[10]),
                p_success=r[11],
                p_lower=r[12],
                p_upper=r[13],
                decision_s=r[14],
                refit_s=r[15],
                model_n=r[16],
                robot_s=r[17],
                detect_s=r[18],
                commit_s=r[19],
                loop_refit_s=r[20],
                loop_table_s=r[21],
                backlog=r[22],
                cycle_s=r[23],
            )

    def _select_fields(self) -> str:
        # A read-only handle on an older schema reads the columns it lacks as NULL.
        if self._columns is None:
            have = {r[1] for r in self._db.execute("PRAGMA table_info(throws)")}
            self._columns = ", ".join(f if f in have else "NULL" for f in _THROW_FIELDS)
        return self._columns

    def figures(self, run_id: int, last: int = 100) -> dict[str, Any]:
        """A run's figures, computed in the database (quick at a million throws).

        Args:
            run_id: The run.
            last: Window of the recent figures: the success rate over the last ``last`` known
                outcomes, the sorted objects per minute over the last ``last`` throws.

        Returns:
            ``success_rate_last`` (NaN without a known outcome), ``decision_ms_p50`` and
            ``decision_ms_p99`` (linear interpolation between order statistics, numpy's
            default), ``refit_s_max``, the mean ms per throw of each time-split phase over the
            throws that logged it (``decision_ms_mean``, ``robot_ms_mean``,
            ``detect_ms_mean``, ``commit_ms_mean``, ``refit_ms_mean``, ``table_ms_mean``),
            ``backlog_mean``, ``backlog_max``, ``refit_waits`` (throws whose decision waited
            for a refit), ``cycle_ms_mean`` (mean cycle time over the throws whose cell
            reported one), ``sorted_per_min`` (their successes per minute of their summed
            cycle times: a miss costs its cycle and sorts nothing) and
            ``sorted_per_min_last`` (the same over the last ``last`` throws); None where no
            throw logged the value.

        Raises:
            InvalidInput: If ``last`` is not a positive integer.
            StoreError: If there is no such run.
        """
        _check_last(last)
        rows = self._run_rows(figures=True, run_id=run_id)
        if not rows:
            raise StoreError(f"run {run_id!r} is not in {self.path!r}")
        return self._figures(*rows[0], last)

    def _figures(self, info: RunInfo, r: tuple[Any, ...], last: int) -> dict[str, Any]:
        """:meth:`figures` from the run's aggregates (:meth:`_run_rows`)."""
        db = self._db
        run = info.id
        have = {row[1] for row in db.execute("PRAGMA table_info(throws)")}
        cycle = "cycle_s" if "cycle_s" in have else "NULL"
        recent = db.execute(
            "SELECT AVG(outcome) FROM (SELECT outcome FROM throws WHERE run_id = ? "
            "AND outcome != -1 ORDER BY seq DESC LIMIT ?)",
            (run, int(last)),
        ).fetchone()[0]
        tail = db.execute(
            "SELECT SUM(cycle_s), SUM(outcome = 1) FROM (SELECT outcome, "
            f"{cycle} AS cycle_s FROM throws WHERE run_id = ? ORDER BY seq DESC "
            "LIMIT ?) WHERE cycle_s IS NOT NULL",
            (run, int(last)),
        ).fetchone()
        n = int(r[11])
        p50, p99 = (None if not n else 1e3 * self._decision_percentile(run, n, q) for q in (50, 99))
        names = ("decision", "robot", "detect", "commit", "refit", "table")
        out: dict[str, Any] = {f"{n}_ms_mean": r[i] for i, n in enumerate(names)}
        out.update(
            success_rate_last=math.nan if recent is None else float(recent),
            decision_ms_p50=p50,
            decision_ms_p99=p99,
            refit_s_max=r[10],
            backlog_mean=r[6],
            backlog_max=r[7],
            refit_waits=int(r[8]) if r[9] else None,
            cycle_ms_mean=None if info.cycle_s is None else 1e3 * info.cycle_s,
            sorted_per_min=None if r[12] is None else 60.0 * info.cycle_successes / float(r[12]),
            sorted_per_min_last=None if tail[0] is None else 60.0 * int(tail[1]) / tail[0],
        )
        return out

    def _decision_percentile(self, run_id: int, n: int, percent: float) -> float:
        """The ``percent`` percentile of a run's ``n`` logged decision times, s.

        Numpy's default (linear interpolation between the order statistics around
        ``(n - 1) * percent / 100``), from the two order statistics SQLite selects with a
        bounded sort, from whichever end of the order is nearer.
        """
        h = (n - 1) * (percent / 100)
        lo = math.floor(h)
        hi = min(lo + 1, n - 1)
        t = h - lo
        base = "SELECT decision_s FROM throws WHERE run_id = ? AND decision_s IS NOT NULL "
        if lo < n // 2:
            sql, offset = base + "ORDER BY decision_s LIMIT ? OFFSET ?", lo
        else:
            sql, offset = base + "ORDER BY decision_s DESC LIMIT ? OFFSET ?", n - 1 - hi
        rows = [float(v[0]) for v in self._db.execute(sql, (run_id, hi - lo + 1, offset))]
        a, b = (rows[0], rows[-1]) if lo < n // 2 else (rows[-1], rows[0])
        # numpy's _lerp: the same rounding as np.percentile.
        d = b - a
        return b - d * (1 - t) if t >= 0.5 else a + d * t

    def arrays(self, run_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A run's contexts (``n x d_s``), actions (``n x d_a``) and outcome codes (``n``)."""
        recs = self.throws(run_id)
        space = self._space
        ds = space.context.dim if space else 1
        da = space.action.dim if space else 3
        S = np.asarray([r.context for r in recs], dtype=np.float64).reshape(-1, ds)
        A = np.asarray([r.action for r in recs], dtype=np.float64).reshape(-1, da)
        y = np.asarray([r.outcome for r in recs], dtype=np.int64)
        return S, A, y

    # -- warm starts --------------------------------------------------------------------------

    def warm_start(self, controller: Any, run_id: int | None = None, refit: bool = True) -> int:
        """Feed a stored run's throws to a controller and refit it once.

        "Learn on the line from what we learnt yesterday": the controller continues from the
        run's data (unknown outcomes are counted, not trained on).

        Args:
            controller: A :class:`~bothrow.controller.Controller` (in the store's space).
            run_id: The run (the latest by default).
            refit: Refit once at the end (synchronously).

        Returns:
            The number of throws fed.

        Raises:
            StoreError: If the controller works in another space, or there is no such run.
        """
        info = self.run(run_id)
        if _space_json(info.space) != _space_json(controller.space):
            raise StoreError(
                f"run {info.id} was recorded in another space than the controller's: "
                f"{_space_difference(info.space, controller.space)}"
            )
        n = 0
        for rec in self.iter_throws(info.id):
            controller.observe(rec.context, rec.action, rec.result, refit=False)
            n += 1
        if refit and controller.n_observations:
            controller.refit()
        log.info(
            "warm-started %s from run %d: %d throws (%d known)",
            controller.name,
            info.id,
            n,
            controller.n_observations,
        )
        return n

    # -- CSV ----------------------------------------------------------------------------------

    def export_csv(self, run_id: int, path: str | os.PathLike[str]) -> int:
        """Write a run's throws to a CSV file (see :func:`csv_columns`); returns the row count."""
        info = self.run(run_id)
        cols = csv_columns(info.space)
        n = 0
        with open(path, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            for r in self.iter_throws(info.id):
                w.writerow(
                    [r.seq, repr(r.started_at), repr(r.finished_at)]
                    + [repr(float(v)) for v in r.context]
                    + [repr(float(v)) for v in r.action]
                    + [
                        Outcome.from_label(r.outcome).name,
                        r.reason,
                        json.dumps(r.details, sort_keys=True),
                        r.model,
                        r.acquisition,
                    ]
                    + [
                        "" if v is None else repr(v)
                        for v in (r.p_success, r.p_lower, r.p_upper, r.decision_s, r.refit_s)
                    ]
                    + ["" if r.model_n is None else r.model_n]
                    + [
                        "" if v is None else repr(v)
                        for v in (r.robot_s, r.detect_s, r.commit_s, r.loop_refit_s, r.loop_table_s)
                    ]
                    + ["" if r.backlog is None else r.backlog]
                    + ["" if r.cycle_s is None else repr(r.cycle_s)]
                )
                n += 1
        return n

    def import_csv(self, path: str | os.PathLike[str], config: dict[str, Any] | None = None) -> int:
        """Import a CSV file (as written by :meth:`export_csv`) as a new run.

        Every row is validated before anything is written; then all rows go in one
        transaction with the new run. A malformed row is reported with its line number and
        nothing already stored changes.

        Args:
            path: The CSV file.
            config: The new run's configuration (``{"imported_from": path}`` is added).

        Returns:
            The new run's id.

        Raises:
            InvalidInput: For a malformed header or row, naming the line and the value.
            StoreError: If the store has no space yet.
        """
        space = self._space
        if space is None:
            raise StoreError("import into a new throw log needs a space: pass space= to Store")
        records = list(_read_csv(Path(path), space))
        cfg = dict(config or {})
        cfg["imported_from"] = str(path)
        with self._transaction() as db:
            cur = db.execute(
                "INSERT INTO runs (started_at, code_version, space, config) VALUES (?, ?, ?, ?)",
                (time.time(), _code_version(), _space_json(space), json.dumps(cfg, sort_keys=True)),
            )
            run_id = int(cur.lastrowid or 0)
            rows = [self._row(_with_run(r, run_id)) for r in records]
            placeholders = ", ".join("?" * len(_THROW_FIELDS))
            db.executemany(
                f"INSERT INTO throws ({', '.join(_THROW_FIELDS)}) VALUES ({placeholders})", rows
            )
        log.info("imported %d throws from %s as run %d", len(records), path, run_id)
        return run_id


def _with_run(rec: ThrowRecord, run_id: int) -> ThrowRecord:
    from dataclasses import replace

    return replace(rec, run_id=run_id)


def _read_csv(path: Path, space: Space) -> Iterator[ThrowRecord]:
    cols = csv_columns(space)
    try:
        fh = open(path, newline="", encoding="utf-8")
    except OSError as exc:
        raise InvalidInput(f"cannot read CSV {str(path)!r}: {exc}") from exc
    with fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise InvalidInput(f"{path}:1: empty file, expected the header {cols}") from None
        except csv.Error as exc:
            raise InvalidInput(f"{path}:1: {exc}") from exc
        except UnicodeDecodeError as exc:
            raise _not_utf8(path, exc) from exc
        older = (csv_columns(space, timings="no-cycle"), csv_columns(space, timings=False))
        if header != cols and header not in older:
            raise InvalidInput(f"{path}:1: header {header} does not match this space's {cols}")
        cols = header
        ds, da = space.context.dim, space.action.dim
        last_seq = 0
        while True:
            try:
                row = next(reader)
            except StopIteration:
                return
            except csv.Error as exc:
                raise InvalidInput(f"{path}:{reader.line_num}: {exc}") from exc
            except UnicodeDecodeError as exc:
                raise _not_utf8(path, exc) from exc
            line = reader.line_num
            if not row:
                continue
            if len(row) != len(cols):
                raise InvalidInput(f"{path}:{line}: {len(row)} fields, expected {len(cols)}")
            val = dict(zip(cols, row, strict=True))
            try:
                rec = _parse_row(val, ds, da, space)
            except InvalidInput as exc:
                raise InvalidInput(f"{path}:{line}: {exc}") from exc
            if rec.seq <= last_seq:
                raise InvalidInput(
                    f"{path}:{line}: seq {rec.seq} does not follow {last_seq} (must increase)"
                )
            last_seq = rec.seq
            yield rec


def _not_utf8(path: Path, exc: UnicodeDecodeError) -> InvalidInput:
    # The decoder works on buffered chunks, so its offset is not a position in the file.
    bad = bytes(exc.object[exc.start : exc.start + 4])
    return InvalidInput(
        f"CSV {str(path)!r} is not UTF-8 text (bytes {bad!r}...: {exc.reason}); "
        "'bothrow runs --export' writes UTF-8"
    )


def _number(name: str, text: str, optional: bool = False) -> float | None:
    if optional and text == "":
        return None
    try:
        v = float(text)
    except ValueError:
        raise InvalidInput(f"{name}={text!r} is not a number") from None
    if not math.isfinite(v):
        raise InvalidInput(f"{name}={text!r} is not finite")
    return v


def _parse_row(val: dict[str, str], ds: int, da: int, space: Space) -> ThrowRecord:
    seq_text = val["seq"]
    if not seq_text.isdigit() or int(seq_text) < 1:
        raise InvalidInput(f"seq={seq_text!r} is not a positive integer")
    s = [_number(f"context.{n}", val[f"context.{n}"]) for n in space.context.names]
    a = [_number(f"action.{n}", val[f"action.{n}"]) for n in space.action.names]
    space.context.validate(np.asarray(s, dtype=np.float64))
    space.action.validate(np.asarray(a, dtype=np.float64))
    label = val["outcome"].strip().upper()
    if label not in ("SUCCESS", "FAILURE", "UNKNOWN", "1", "0", "-1"):
        raise InvalidInput(
            f"outcome={val['outcome']!r} is not SUCCESS, FAILURE or UNKNOWN (or 1, 0, -1)"
        )
    code = {"SUCCESS": 1, "FAILURE": 0, "UNKNOWN": -1}.get(label)
    code = int(label) if code is None else code
    try:
        details = json.loads(val["details"]) if val["details"] else {}
    except json.JSONDecodeError as exc:
        raise InvalidInput(f"details={val['details']!r} is not JSON: {exc}") from exc
    if not isinstance(details, dict):
        raise InvalidInput(f"details={val['details']!r} is not a JSON object")
    model_n = val["model_n"]
    if model_n and not model_n.isdigit():
        raise InvalidInput(f"model_n={model_n!r} is not a non-negative integer")
    backlog = val.get("backlog", "")
    if backlog and not backlog.isdigit():
        raise InvalidInput(f"backlog={backlog!r} is not a non-negative integer")
    timing = {
        name: _number(name, val.get(name, ""), optional=True)
        for name in ("robot_s", "detect_s", "commit_s", "loop_refit_s", "loop_table_s")
    }
    return ThrowRecord(
        run_id=0,
        seq=int(seq_text),
        started_at=float(_number("started_at", val["started_at"]) or 0.0),
        finished_at=float(_number("finished_at", val["finished_at"]) or 0.0),
        context=tuple(float(v) for v in s if v is not None),
        action=tuple(float(v) for v in a if v is not None),
        outcome=code,
        reason=val["reason"],
        details=details,
        model=val["model"],
        acquisition=val["acquisition"],
        p_success=_number("p_success", val["p_success"], optional=True),
        p_lower=_number("p_lower", val["p_lower"], optional=True),
        p_upper=_number("p_upper", val["p_upper"], optional=True),
        decision_s=_number("decision_s", val["decision_s"], optional=True),
        refit_s=_number("refit_s", val["refit_s"], optional=True),
        model_n=int(model_n) if model_n else None,
        backlog=int(backlog) if backlog else None,
        cycle_s=_cycle_seconds(_number("cycle_s", val.get("cycle_s", ""), optional=True)),
        **timing,
    )
