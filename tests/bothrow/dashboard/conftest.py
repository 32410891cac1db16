from __future__ import annotations

import importlib.util
import sqlite3
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from bothrow import Controller, paper_space
from bothrow.loop import Paced, run
from bothrow.store import Store, ThrowRecord

ROOT = Path(__file__).resolve().parents[3]
_spec = importlib.util.spec_from_file_location("check_site", ROOT / "docs" / "check_site.py")
check_site = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(check_site)

CHROMIUM = check_site.find_chromium()


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """The system Chromium driven by Playwright (never a downloaded browser)."""
    if CHROMIUM is None:
        pytest.skip("Chromium not installed (apt-get install -y chromium): no browser to test in")
    with check_site.launch(CHROMIUM) as b:
        yield b


class LoopThread:
    """The learning loop in a thread of its own, writing a run to a file store."""

    def __init__(
        self,
        path: Path,
        cell: Any,
        preset: str,
        throws: int,
        pace: float,
        config: dict[str, Any],
        refit_every: int = 5,
    ) -> None:
        self.path = path
        self.run_id: int | None = None
        self.error: BaseException | None = None
        self.stop = threading.Event()
        self._started = threading.Event()
        self._args = (cell, preset, throws, pace, config, refit_every)
        self.thread = threading.Thread(target=self._work, daemon=True)
        self.thread.start()
        assert self._started.wait(60), "the loop did not start"
        if self.error is not None:
            raise self.error

    def _work(self) -> None:
        cell, preset, throws, pace, config, refit_every = self._args
        try:
            space = getattr(cell, "space", None)
            ctrl = Controller.preset(preset, seed=0, space=space, refit_every=refit_every)
            with Store(self.path, space=ctrl.space) as store:
                self.run_id = store.start_run({**config, "preset": preset, "seed": 0})
                self._started.set()
                run(
                    Paced(cell, pace),
                    ctrl,
                    store,
                    throws,
                    run_id=self.run_id,
                    background=False,
                    table=False,
                    stop=self.stop,
                )
        except BaseException as exc:  # noqa: BLE001 - re-raised in the test's thread
            self.error = exc
            self._started.set()

    def join(self, timeout: float = 120.0) -> None:
        self.thread.join(timeout)
        assert not self.thread.is_alive(), "the loop did not finish"
        if self.error is not None:
            raise self.error


@pytest.fixture
def loop_thread() -> Iterator[Callable[..., LoopThread]]:
    made: list[LoopThread] = []

    def start(*args: Any, **kwargs: Any) -> LoopThread:
        lt = LoopThread(*args, **kwargs)
        made.append(lt)
        return lt

    yield start
    for lt in made:
        lt.stop.set()
        lt.thread.join(60)


def raw_throws(path: Path, run_id: int, last_seq: int) -> list[sqlite3.Row]:
    """The run's stored rows up to ``last_seq``, read with plain sqlite3 (not bothrow's Store)."""
    db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    db.row_factory = sqlite3.Row
    try:
        return db.execute(
            "SELECT * FROM throws WHERE run_id = ? AND seq <= ? ORDER BY seq", (run_id, last_seq)
        ).fetchall()
    finally:
        db.close()


def static_log(path: Path, n: int = 6, evidence: dict[int, str] | None = None) -> int:
    """A finished run of ``n`` throws logged without a time split or cycle times (an old log)."""
    with Store(path, space=paper_space()) as st:
        run = st.start_run({"cell": "sim:projectile", "preset": "gp-ucb", "seed": 0})
        for seq in range(1, n + 1):
            details = {"evidence": evidence[seq]} if evidence and seq in evidence else {}
            st.record(
                ThrowRecord(
                    run,
                    seq,
                    100.0 + seq,
                    100.5 + 2 * seq,
                    (0.01 * seq,),
                    (0.08, 0.07, 0.06),
                    seq % 2,
                    details=details,
                    decision_s=1e-3 * seq,
                    model_n=seq - 1,
                )
            )
    return run
