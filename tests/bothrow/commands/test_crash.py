"""Crash safety: ``bothrow learn`` killed with SIGKILL at random moments, resumed each time."""

import os
import queue
import re
import signal
import sqlite3
import subprocess
import sys
import threading
import time

import numpy as np

from bothrow.store import Store

KILLS = 20
TOTAL = 100


def _reader(stream, out):
    for line in iter(stream.readline, ""):
        out.put(line)
    out.put(None)


def _start(cmd, env):
    p = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, bufsize=1
    )
    lines: queue.Queue = queue.Queue()
    err: list[str] = []
    threads = [
        threading.Thread(target=_reader, args=(p.stdout, lines), daemon=True),
        threading.Thread(target=lambda: err.extend(iter(p.stderr.readline, "")), daemon=True),
    ]
    for t in threads:
        t.start()
    return p, lines, err, threads


def _finish(p, lines, threads, acked):
    """Collect the acknowledgements still in the pipe (printed before the kill: committed)."""
    p.wait(timeout=300)
    while (line := lines.get(timeout=30)) is not None:
        _take(line, acked)
    for t in threads:
        t.join(timeout=30)
    p.stdout.close()
    p.stderr.close()


def _take(line, acked):
    ack = _acks(line)
    if ack is None:
        return 0
    seq, outcome = ack
    assert seq not in acked, f"seq {seq} acknowledged twice"
    acked[seq] = outcome
    return 1


def _acks(line):
    """(seq, outcome) of a complete acknowledgement line; None for one cut by the kill."""
    if not line.endswith("\n"):
        return None
    m = re.fullmatch(r"throw (\d+) (\d+) (SUCCESS|FAILURE|UNKNOWN)\n", line)
    assert m, f"unexpected output {line!r}"
    return int(m.group(2)), m.group(3)


def test_sigkill_at_random_moments_loses_and_duplicates_nothing(tmp_path):
    db = tmp_path / "crash.db"
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    base = [sys.executable, "-m", "bothrow.cli", "learn", "--cell", "sim:projectile"]
    base += ["--preset", "paper", "--store", str(db), "--throws", str(TOTAL), "--seed", "5"]
    base += ["--refit-every", "4", "--table-size", "5", "--print-throws", "--quiet"]
    rng = np.random.default_rng(20261212)
    acked: dict[int, str] = {}
    resumes: list[str] = []
    kills = 0
    while kills < KILLS:
        cmd = base + (["--resume"] if acked else [])
        p, lines, err, threads = _start(cmd, env)
        # Half the kills land after a few committed throws (mid-loop: between a throw and its
        # commit, inside a refit, inside a commit), the others at a random time from start-up.
        after = int(rng.integers(1, 5)) if (kills % 2 == 0 or not acked) else 0
        deadline = time.monotonic() + (60 if after else rng.uniform(0.05, 2.5))
        seen = 0
        while time.monotonic() < deadline and (after == 0 or seen < after):
            try:
                line = lines.get(timeout=max(deadline - time.monotonic(), 0.001))
            except queue.Empty:
                break
            if line is None:
                break
            seen += _take(line, acked)
        if after:
            time.sleep(rng.uniform(0.0, 0.03))
        if p.poll() is None:
            p.send_signal(signal.SIGKILL)
            kills += 1
        _finish(p, lines, threads, acked)
        resumes += [e for e in err if e.startswith("resumed run")]
        assert len(acked) < TOTAL, "the run ended before all the kills: raise TOTAL"
        if p.returncode not in (-signal.SIGKILL, 0):
            raise AssertionError(f"bothrow learn failed ({p.returncode}): {''.join(err)}")

    p, lines, err, threads = _start(base + ["--resume"], env)
    _finish(p, lines, threads, acked)
    assert p.returncode == 0, "".join(err)
    resumes += [e for e in err if e.startswith("resumed run")]

    assert kills >= 20
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    con.close()
    with Store(db) as store:
        assert [r.id for r in store.runs()] == [1]
        recs = store.throws(1)
    seqs = [r.seq for r in recs]
    assert seqs == list(range(1, TOTAL + 1))  # every throw once, no gaps
    stored = {r.seq: r.result.name for r in recs}
    assert all(stored[s] == o for s, o in acked.items())  # every acknowledged throw, as seen
    # A throw committed but killed before (or while) its acknowledgement was printed is stored
    # and unacknowledged: at most one per kill.
    assert TOTAL - kills <= len(acked) <= TOTAL
    # Each restart re-trained on exactly the stored throws, and its first decision used that.
    assert len(resumes) >= KILLS // 2
    for line in resumes:
        m = re.match(r"resumed run 1 at seq (\d+): re-trained on (\d+) known throws \((\d+) ", line)
        assert m, line
        first, known, n_stored = map(int, m.groups())
        assert n_stored == first - 1
        assert known == sum(r.outcome != -1 for r in recs[: first - 1])
        if known:
            assert recs[first - 1].model_n == known
