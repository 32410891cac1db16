"""The online learning loop: choose, throw, record, observe, refit, for as long as the line runs.

For each object the loop takes its context from the cell, asks the controller for an action,
throws, commits the throw to the :class:`~bothrow.store.Store` (one transaction, before the next
decision) and feeds the outcome to the controller. Refits run in a background thread on a
snapshot of the data and are installed between two throws: each decision uses the newest model
that was ready at that instant, as long as that model is at most ``max_staleness`` known outcomes
behind the log (:data:`DEFAULT_MAX_STALENESS`). When a decision would use an older model the loop
waits for the refit in flight, logs it and counts it (:attr:`LoopStats.waits`); at a real cell's
pace (a throw a second, a refit in a fraction of that) it never waits, and a simulator that
throws as fast as it can is held to a model at most ``max_staleness`` throws old. When no newer
data is waiting for a fit, the worker also tabulates the new model's decisions
(:mod:`bothrow.table`) so that a decision is a lookup where the table is exact enough.

Each throw's time is split (:attr:`LoopStats.time_s`, and the throw log's timing columns):
decision, robot (``cell.throw``), detection (the part of ``cell.throw`` a cell reports as
``details["detect_s"]``), store commit, refit (the loop's own time on refits: synchronous fits
and waits at the staleness bound) and table build (tables built in the loop's thread).

An unknown outcome (the camera could not tell) is recorded and never trained on. A failed refit
(non-PSD matrix, NaN loss) keeps the last good model, warns
(:class:`~bothrow.errors.FitWarning`) and the loop goes on.

Example:
    >>> from bothrow import Controller
    >>> from bothrow.store import Store
    >>> from sims.projectile import ProjectileCell
    >>> ctrl = Controller.preset("paper", seed=0, refit_every=0)
    >>> with Store(":memory:", space=ctrl.space) as store:
    ...     stats = run(ProjectileCell(seed=0), ctrl, store, throws=5)
    >>> stats.throws
    5
"""

from __future__ import annotations

import bisect
import contextlib
import logging
import math
import signal
import threading
import time
import warnings
from array import array
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from bothrow import _defaults
from bothrow._threads import one_thread
from bothrow.drift import ADAPTATIONS, DEFAULT_ADAPT, BernoulliCusum, Detection
from bothrow.errors import FitWarning, InvalidInput
from bothrow.models.base import SuccessModel
from bothrow.space import Space
from bothrow.store import Store, ThrowRecord
from bothrow.table import DecisionTable, build_table, serves_exploration, tabulated_acquisitions
from bothrow.types import Cell, Outcome

if TYPE_CHECKING:
    from bothrow.controller import Controller

__all__ = [
    "DEFAULT_MAX_STALENESS",
    "DEFAULT_STALENESS_FRACTION",
    "PHASES",
    "TABLE_MIN_DECISIONS",
    "LoopStats",
    "Paced",
    "Refitter",
    "allowed_lag",
    "interrupt_after_throw",
    "resume_adaptation",
    "run",
]

log = logging.getLogger(__name__)

#: Default staleness bound: a decision uses a model at most this many known outcomes behind the
#: log. A real cell (a throw a second, refits well under a second) stays far below it and never
#: waits; a simulator that throws as fast as it can is held to it (docs/online.md).
DEFAULT_MAX_STALENESS = _defaults.MAX_STALENESS

#: Default relative staleness bound (None: the absolute bound alone). A relative bound
#: ``fraction`` lets a model fitted on ``n`` outcomes lag at most ``max(1, floor(fraction * n))``
#: of them (and at most the absolute bound); 1/32 held the 100-throw simulated run to a lag of
#: 1-3 and learnt less than the absolute bound there (docs/online.md), so it is not the default.
DEFAULT_STALENESS_FRACTION = _defaults.STALENESS_FRACTION

#: A synchronous refit tabulates its model only when the schedule lets the model make at least
#: this many decisions (``refit_every >= TABLE_MIN_DECISIONS``): a 101-context table of
#: ``gp-ucb`` took 1.4-3.7 s to build, as long as 25-60 direct decisions (about 60 ms each).
TABLE_MIN_DECISIONS = 50

#: The phases of a throw's time, in the order they are shown.
PHASES = ("decision", "robot", "detect", "commit", "refit", "table")


@dataclass
class LoopStats:
    """What the loop has done so far (updated after every recorded throw).

    Args:
        run_id: The run being extended.
        first_seq: Sequence number of this session's first throw.
        throws: Throws recorded in this session.
        successes: Successes in this session.
        misses: Failures in this session (objects that missed the bucket).
        unknown: Unknown outcomes in this session.
        refits: Models installed in this session.
        failed_refits: Refits that failed (the last good model was kept).
        last_refit_s: Duration of the fit behind the installed model, s.
        last_table_s: Build time of its decision table, s (0 without one).
        model_n: Throws the current model was fitted on.
        table: Summary of the current decision table, or None.
        decision_s: Every decision time of this session, s.
        stopped: Why the loop ended: ``"budget"``, ``"interrupted"``, ``"cell"`` (the cell
            ran out of objects) or ``""`` while running.
        window: Size of the running success-rate window.
        max_staleness: The absolute staleness bound (None: none).
        lag_bound: The bound in force at the last decision, the relative bound included
            (:func:`allowed_lag`; None: unbounded).
        backlog: Known outcomes the model of the last decision had not been fitted on.
        max_backlog: Largest backlog of any decision of this session.
        waits: Decisions that waited for a refit at the staleness bound.
        wait_s: Time spent in those waits, s.
        time_s: Total time per phase of :data:`PHASES` over this session's throws, s.
        background_fit_s: Time the background worker spent fitting, s.
        background_table_s: Time the background worker spent building tables, s.
        detections: Changes of the cell detected in this session (:mod:`bothrow.drift`).
        adaptation: What the loop does after a detection (``transfer``, ``window``, ``none``;
            ``""`` when it does not test for changes).
        caught_up: Decisions made with the model conditioned on outcomes it had not been
            fitted on (see ``catch_up`` of :func:`run`).
        catch_up: Whether this session's decisions caught up (the setting it ran with).
        ranges_doubted: Whether the current model (a physics-informed one) predicts with its
            cell file's ranges doubted (:attr:`~bothrow.models.PhysicsGP.doubted`).
    """

    run_id: int
    first_seq: int
    throws: int = 0
    successes: int = 0
    misses: int = 0
    unknown: int = 0
    refits: int = 0
    failed_refits: int = 0
    last_refit_s: float | None = None
    last_table_s: float = 0.0
    model_n: int = 0
    table: dict[str, Any] | None = None
    decision_s: list[float] = field(default_factory=list)
    stopped: str = ""
    window: int = 50
    max_staleness: int | None = None
    lag_bound: int | None = None
    backlog: int = 0
    max_backlog: int = 0
    waits: int = 0
    wait_s: float = 0.0
    time_s: dict[str, float] = field(default_factory=lambda: dict.fromkeys(PHASES, 0.0))
    background_fit_s: float = 0.0
    background_table_s: float = 0.0
    detections: list[Detection] = field(default_factory=list)
    adaptation: str = ""
    caught_up: int = 0
    catch_up: bool = False
    ranges_doubted: bool = False
    _recent: deque[int] = field(default_factory=deque, repr=False)

    @property
    def last_seq(self) -> int:
        """Sequence number of the last recorded throw (``first_seq - 1`` before any)."""
        return self.first_seq + self.throws - 1

    @property
    def running_success_rate(self) -> float:
        """Success rate over the last ``window`` known outcomes (NaN before any)."""
        return sum(self._recent) / len(self._recent) if self._recent else math.nan

    def _add(self, outcome: Outcome) -> None:
        self.throws += 1
        if not outcome.known:
            self.unknown += 1
            return
        self.successes += int(outcome.succeeded)
        self.misses += int(not outcome.succeeded)
        self._recent.append(int(outcome.succeeded))
        while len(self._recent) > self.window:
            self._recent.popleft()

    def per_throw_s(self) -> dict[str, float]:
        """Mean time per throw in each phase of :data:`PHASES`, s (zeros before any throw)."""
        n = max(self.throws, 1)
        return {k: v / n for k, v in self.time_s.items()}

    def line(self, total: int | None = None) -> str:
        """A one-line progress report."""
        of = f"/{total}" if total else ""
        rate = self.running_success_rate
        refit = "-" if self.last_refit_s is None else f"{self.last_refit_s:.2f} s"
        bound = "" if self.lag_bound is None else f"/{self.lag_bound}"
        return (
            f"run {self.run_id} throw {self.last_seq}{of}: success (last {self.window}) "
            f"{'-' if math.isnan(rate) else f'{100 * rate:.0f}%'}, misses {self.misses}, "
            f"unknown {self.unknown}, refits {self.refits} (last {refit}, n={self.model_n}), "
            f"backlog {self.backlog}{bound}, waited {self.waits}x ({self.wait_s:.1f} s)"
            + (f", caught up {self.caught_up} decisions" if self.caught_up else "")
            + (", cell file's ranges doubted" if self.ranges_doubted else "")
            + self._changes()
        )

    def _changes(self) -> str:
        if not self.adaptation:
            return ""
        if not self.detections:
            return ", changes 0"
        last = self.detections[-1]
        return (
            f", changes {len(self.detections)} (last at throw {last.seq}, from "
            f"{last.change_seq}; {self.adaptation})"
        )

    def split_line(self) -> str:
        """Where the time per throw goes, one line (ms per throw, and the background work)."""
        parts = ", ".join(f"{k} {1e3 * v:.1f}" for k, v in self.per_throw_s().items())
        return (
            f"  time per throw (ms): {parts}; background: fits {self.background_fit_s:.1f} s, "
            f"tables {self.background_table_s:.1f} s"
        )


def _report_ranges(previous: Any, model: Any, n: int) -> None:
    """Warn when a physics model starts to favour ranges wider than its cell file's."""
    if not getattr(model, "doubted", False) or getattr(previous, "doubted", False):
        return
    beyond = model.beyond_ranges()
    where = "; ".join(
        f"{name} {mean:.4g} +- {sd:.2g} (file: {low:.4g} to {high:.4g})"
        for name, (mean, sd, low, high) in beyond.items()
    )
    log.warning(
        "after %d throws the outcomes favour wider ranges than the cell file's (log odds "
        "%.1f)%s: check the cell description",
        n,
        model.log_doubt_odds,
        f"; beyond them: {where}" if where else "",
    )


@dataclass(frozen=True)
class _Fit:
    model: SuccessModel | None
    table: DecisionTable | None
    seconds: float
    n: int
    error: BaseException | None = None
    table_only: bool = False
    table_seconds: float = 0.0


class Refitter:
    """Refits a controller's model in a background thread and installs the result on request.

    :meth:`request` asks for a refit on every known outcome so far; requests made while a fit
    runs are merged into one that starts, with the newest data, as soon as it ends.
    :meth:`poll`, called by the loop between throws, installs a finished model (and its
    decision table) and starts the pending request. Nothing here ever blocks the caller,
    except :meth:`wait` and :meth:`wait_for`.

    A background fit tabulates its model only when no newer request is waiting: while the loop
    outruns the refits, each model serves a few decisions before the next one lands, and a table
    would cost more than those decisions (see :data:`TABLE_MIN_DECISIONS`); a synchronous fit
    tabulates when ``refit_every`` is 0 or at least :data:`TABLE_MIN_DECISIONS`.

    Args:
        controller: The controller whose model is refitted.
        seed: Seed for the fits and the tables' optimiser restarts.
        table: Whether to tabulate decisions after each fit.
        table_size: Grid contexts in a table.
        tolerance: Interpolation tolerance of a table (see :func:`~bothrow.table.build_table`).
        background: False fits synchronously inside :meth:`request` (deterministic; for tests
            and studies).
        wait_for_table: Install a new model together with its table (decisions stay lookups;
            the model is newer by the table's build time later). False installs the model as
            soon as it is fitted (decisions optimise directly until its table follows).
    """

    def __init__(
        self,
        controller: Controller,
        seed: int | None = None,
        table: bool = True,
        table_size: int = 101,
        tolerance: float = 0.01,
        background: bool = True,
        wait_for_table: bool = True,
    ) -> None:
        self.controller = controller
        self.wait_for_table = bool(wait_for_table)
        self.rng = np.random.default_rng(seed)
        self.table = bool(table)
        self.table_size = int(table_size)
        self.tolerance = float(tolerance)
        self.background = bool(background)
        self._thread: threading.Thread | None = None
        self._results: list[_Fit] = []
        self._pending = False
        self._closing = False
        self._lock = threading.Lock()
        #: Set while the loop's thread waits for a fit: a table being built is cancelled, and
        #: its model, already fitted, is installed without it.
        self._urgent = threading.Event()
        #: Set by the worker whenever it has something new (a fit, a table, its end).
        self._news = threading.Event()
        #: The fit whose table is being built (installable at once when the loop waits), and
        #: whether the waiting loop installed it.
        self._early: _Fit | None = None
        self._early_taken = False
        self.installed: _Fit | None = None
        self.fits = 0
        self.failures = 0
        #: Training-set size of the newest finished fit, installed or failed (0 before any).
        self.done_n = 0
        #: The newest finished fit, installed or failed.
        self.last_finished: _Fit | None = None
        #: Time spent fitting and tabulating over all finished fits, s.
        self.fit_seconds = 0.0
        self.table_seconds = 0.0

    @property
    def busy(self) -> bool:
        """Whether a fit is running."""
        return self._thread is not None and self._thread.is_alive()

    def request(self) -> None:
        """Ask for a refit on all known outcomes so far (merged with one already waiting)."""
        self._pending = True
        if not self.background:
            self._start()
            self._thread = None
            self.poll()
            return
        if not self.busy:
            self.poll()

    def _start(self) -> None:
        self._pending = False
        n = int(self.controller.n_observations)
        if n <= int(self.controller.window_start):
            return
        seed = int(self.rng.integers(2**31))
        if self.background:
            self._thread = threading.Thread(
                target=self._work, args=(n, seed), name="bothrow-refit", daemon=True
            )
            self._thread.start()
        else:
            self._work(n, seed)

    def _tabulate_now(self) -> bool:
        if not self.table or self._closing:
            return False
        if self.background:
            return not self._pending
        every = int(self.controller.refit_every)
        return every == 0 or every >= TABLE_MIN_DECISIONS

    def _work(self, n: int, seed: int) -> None:
        try:
            with one_thread():
                self._fit_and_tabulate(n, seed)
        finally:
            self._news.set()

    def _cancelled(self) -> bool:
        """Whether a table being built is no longer wanted.

        The loop waits for the next fit, took this table's model without it, or is closing.
        """
        return self._closing or self._urgent.is_set() or self._early_taken

    def _fit_and_tabulate(self, n: int, seed: int) -> None:
        ctrl = self.controller
        start = time.perf_counter()
        try:
            # The controller's lists only grow, so the rows before n are a consistent snapshot.
            X, y = ctrl.training_data(n)
            model = ctrl.fit_model(X, y, seed, n)
            if not model.is_fitted:
                raise RuntimeError("the fit returned an unfitted model")
        except Exception as exc:  # noqa: BLE001 - any numerical failure must not stop the cell
            with self._lock:
                self._results.append(_Fit(None, None, time.perf_counter() - start, n, exc))
            return
        seconds = time.perf_counter() - start
        tabulate = self._tabulate_now()
        if not tabulate or not self.wait_for_table:
            # The model goes in at once (decisions optimise directly); its table may follow.
            with self._lock:
                self._results.append(_Fit(model, None, seconds, n))
            if not tabulate:
                return
        else:
            # Held for its table, unless the loop has to wait for it meanwhile (wait_for).
            with self._lock:
                self._early, self._early_taken = _Fit(model, None, seconds, n), False
            self._news.set()
        t_table = time.perf_counter()
        table = None
        try:
            table = build_table(
                model,
                tabulated_acquisitions(ctrl),
                ctrl.space.context.dim,
                ctrl.space.action.dim,
                np.random.default_rng(seed),
                size=self.table_size,
                tolerance=self.tolerance,
                cancel=self._cancelled,
            )
        except Exception as exc:  # noqa: BLE001 - decisions fall back to optimisation
            log.warning("decision table failed (%r); optimising decisions directly", exc)
        t_table = time.perf_counter() - t_table
        if self.wait_for_table:
            with self._lock:
                taken, self._early, self._early_taken = self._early_taken, None, False
                if not taken:
                    self._results.append(_Fit(model, table, seconds, n, table_seconds=t_table))
                else:
                    self._results.append(
                        _Fit(model, table, seconds, n, table_only=True, table_seconds=t_table)
                    )
        elif table is not None:
            with self._lock:
                self._results.append(
                    _Fit(model, table, seconds, n, table_only=True, table_seconds=t_table)
                )

    def poll(self) -> bool:
        """Install a finished fit and start a pending request; returns whether one was installed.

        A failed fit emits a :class:`~bothrow.errors.FitWarning` here (in the caller's thread)
        and keeps the current model.
        """
        with self._lock:
            results, self._results = self._results, []
        installed = False
        for fit in results:
            self.table_seconds += fit.table_seconds
            if fit.table_only:
                if self.controller.model is fit.model and fit.table is not None:
                    self.controller.attach_table(fit.table)
                    self.installed = fit
                continue
            installed = self._finished(fit) or installed
        if self._pending and not self.busy:
            self._start()
        return installed

    def _install_early(self) -> bool:
        """Install the fit whose table is being built, without it (the loop must wait)."""
        with self._lock:
            fit = self._early
            if fit is None or self._early_taken:
                return False
            self._early_taken = True
        log.debug("installing the model fitted on %d throws before its table", fit.n)
        return self._finished(fit)

    def _finished(self, fit: _Fit) -> bool:
        """Count a finished fit and install its model (False for a failed fit)."""
        self.fits += 1
        self.fit_seconds += fit.seconds
        self.done_n = max(self.done_n, fit.n)
        self.last_finished = fit
        if fit.model is None:
            self.failures += 1
            self.controller.failed_refits += 1
            warnings.warn(
                f"refit on {fit.n} throws failed ({fit.error!r}); keeping the last good model",
                FitWarning,
                stacklevel=3,
            )
            return False
        previous = self.controller.model
        self.controller.install(fit.model, fit.table, fit.seconds, n=fit.n)
        self.installed = fit
        _report_ranges(previous, fit.model, fit.n)
        log.debug("installed a model fitted on %d throws (%.2f s)", fit.n, fit.seconds)
        return True

    def close(self) -> None:
        """Drop a pending request and wait for the running fit to end (it is not installed).

        Called when the loop ends, so that no fit outlives the loop; a fit that ends after
        this builds no decision table (nothing would use it).
        """
        self._pending = False
        self._closing = True
        thread = self._thread
        if thread is not None and thread.is_alive():
            log.info("waiting for the refit in progress to end")
            thread.join()
        with self._lock:
            self._results = []

    def wait_for(self, n: int) -> float:
        """Wait until a fit on at least ``n`` known outcomes has finished and is installed.

        Returns at once when nothing requested could meet it (no fit running or pending). A
        failed fit ends the wait too (the last good model stays, with its warning). A model
        whose decision table is being built is installed at once, without it, and the table
        is cancelled, so that the next fit starts: the loop waits for a fit, never for a table.

        Returns:
            Seconds waited.
        """
        start = time.perf_counter()
        self._urgent.set()
        try:
            while True:
                self._news.clear()
                self.poll()
                self._install_early()
                if self.done_n >= int(n):
                    break
                thread = self._thread
                if thread is None or not thread.is_alive():
                    with self._lock:
                        finished = bool(self._results)
                    if not finished:
                        break
                    continue
                # The worker signals news; the timeout covers its last moments, between its
                # final signal and its end, when a pending fit cannot start yet.
                self._news.wait(0.05)
        finally:
            self._urgent.clear()
        return time.perf_counter() - start

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for the running fit (and a pending one) to finish and install it.

        Returns:
            Whether everything finished within ``timeout`` seconds.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            thread = self._thread
            if thread is not None:
                left = None if deadline is None else max(deadline - time.monotonic(), 0.0)
                thread.join(left)
                if thread.is_alive():
                    return False
            self.poll()
            if not self.busy and not self._pending and not self._results:
                return True


def _prediction(
    model: SuccessModel, space: Space, context: np.ndarray, action: np.ndarray
) -> tuple[float | None, float | None, float | None]:
    if not model.is_fitted:
        return None, None, None
    X = torch.as_tensor(space.joint_unit(context[None, :], action[None, :]))
    with torch.no_grad(), one_thread():
        p = float(model.probability(X)[0])
        if not model.has_uncertainty:
            return p, None, None
        try:
            lo, hi = model.interval(X, 0.9)
        except NotImplementedError:
            return p, None, None
    return p, float(lo[0]), float(hi[0])


class Paced:
    """A Cell whose objects arrive no faster than one per ``period`` seconds (a conveyor).

    A simulator answers at once, so a loop on it would outrun every refit; pacing it at the
    line's rate shows what the line would see. The wait happens in :meth:`next_object`, before
    the decision, so it never counts as decision time.

    Args:
        cell: The cell to pace.
        period: Seconds between arrivals (``>= 0``; 0 does not pace).
    """

    def __init__(self, cell: Cell, period: float) -> None:
        if not float(period) >= 0.0:
            raise InvalidInput(f"pace period={period!r} s must be >= 0")
        self.cell = cell
        self.period = float(period)
        self._next = time.monotonic()

    def next_object(self) -> Any:
        """Wait for the next arrival, then return the cell's next context."""
        wait = self._next - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        self._next = max(self._next, time.monotonic() - self.period) + self.period
        return self.cell.next_object()

    def throw(self, context: Any, action: np.ndarray) -> Outcome:
        """Throw on the wrapped cell."""
        return self.cell.throw(context, action)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.cell, name)


@contextlib.contextmanager
def interrupt_after_throw(stop: threading.Event) -> Iterator[threading.Event]:
    """Make Ctrl-C (SIGINT) set ``stop``, so the loop ends cleanly after the current throw.

    A second Ctrl-C interrupts at once (the throw in flight is then not recorded). Outside the
    main thread this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum: int, frame: Any) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        log.warning("stopping after the current throw (Ctrl-C again to stop at once)")
        stop.set()

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, previous)


def _sync(stats: LoopStats, refitter: Refitter) -> None:
    stats.refits = refitter.fits - refitter.failures
    stats.failed_refits = refitter.failures
    stats.background_fit_s = refitter.fit_seconds if refitter.background else 0.0
    stats.background_table_s = refitter.table_seconds if refitter.background else 0.0
    fit = refitter.installed
    if fit is not None:
        stats.last_refit_s = fit.seconds
        stats.last_table_s = fit.table_seconds
        stats.model_n = fit.n
        stats.table = None if fit.table is None else fit.table.summary()
    stats.ranges_doubted = bool(getattr(refitter.controller.model, "doubted", False))


def allowed_lag(n: int, max_staleness: int | None, fraction: float | None) -> int | None:
    """Known outcomes a deciding model may lag behind the log when ``n`` are known.

    ``min(max_staleness, max(1, floor(fraction * n)))``: the relative bound tightens the
    absolute one early on. ``max_staleness=None`` is unbounded (the loop never waits);
    ``fraction=None`` leaves the absolute bound alone.

    Example:
        >>> [allowed_lag(n, 8, 1 / 32) for n in (0, 40, 64, 100, 256, 10_000)]
        [1, 1, 2, 3, 8, 8]
        >>> allowed_lag(5, 0, 1 / 32), allowed_lag(100, None, 1 / 32), allowed_lag(100, 8, None)
        (0, None, 8)
    """
    if max_staleness is None or fraction is None:
        return max_staleness
    return min(int(max_staleness), max(1, math.floor(float(fraction) * max(int(n), 0))))


def _check_fraction(fraction: Any) -> float | None:
    if fraction is None:
        return None
    if isinstance(fraction, bool) or not isinstance(fraction, (int, float, np.floating)):
        raise InvalidInput(f"staleness_fraction={fraction!r} must be a number in (0, 1] or None")
    if not 0.0 < float(fraction) <= 1.0:
        raise InvalidInput(f"staleness_fraction={fraction!r} must be in (0, 1] (or None)")
    return float(fraction)


def _check_staleness(max_staleness: Any) -> int | None:
    if max_staleness is None:
        return None
    if isinstance(max_staleness, bool) or not isinstance(max_staleness, (int, np.integer)):
        raise InvalidInput(f"max_staleness={max_staleness!r} must be an integer >= 0 or None")
    if int(max_staleness) < 0:
        raise InvalidInput(f"max_staleness={max_staleness!r} must be >= 0 (or None: unbounded)")
    return int(max_staleness)


def _detect_seconds(outcome: Outcome, throw_s: float) -> float | None:
    v = outcome.details.get("detect_s") if outcome.details else None
    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0:
        return min(float(v), throw_s)
    return None


def _adapt(
    found: Detection,
    start: int,
    mode: str,
    controller: Controller,
    refitter: Refitter,
    store: Store,
    run_id: int,
) -> float:
    """Log a detection and adapt to it; returns the seconds the loop waited for the new model."""
    log.warning("%s; adaptation: %s", found.describe(), mode)
    store.record_detection(run_id, found.seq, found.change_seq, mode, found.evidence())
    if mode == "none":
        return 0.0
    t0 = time.perf_counter()
    # A fit in flight works on the old window: let it land before the window moves.
    refitter.wait()
    controller.adapt(start, mode)
    refitter.request()
    refitter.wait_for(int(controller.n_observations))
    return time.perf_counter() - t0


def _transfers(model: Any) -> bool:
    """Whether ``model``'s restart after a change takes its posterior (``transfer``).

    A model without :meth:`restarted` cannot restart at all, and one that declares
    ``restart_transfers = False`` takes no posterior from the model before the change (the
    physics-informed model's ``transfer`` keeps the old throws themselves, which the
    controller holds), so a base model fitted on those throws would go unused.
    """
    return hasattr(model, "restarted") and bool(getattr(model, "restart_transfers", True))


def resume_adaptation(controller: Controller, store: Store, run_id: int, offset: int = 0) -> bool:
    """Put a resumed run's controller back in the state its last adaptation left it in.

    A resumed controller is fed every stored throw of the run (:meth:`Store.warm_start`); if
    the loop had adapted to a detected change, the training window starts again at the
    change, and a ``transfer`` adaptation's base model is refitted on the throws before it
    (for a model whose restart takes that base's posterior).

    Args:
        controller: The controller, fed the run's throws (after ``offset`` known outcomes
            from elsewhere, e.g. a warm start from another run).
        store: The store.
        run_id: The run.
        offset: Known outcomes the controller held before the run's throws.

    Returns:
        Whether an adaptation was replayed.
    """
    adapted = [d for d in store.detections(run_id) if d["adaptation"] in ("transfer", "window")]
    if not adapted:
        return False
    last = adapted[-1]
    start = int(offset) + sum(
        1 for r in store.iter_throws(run_id) if r.seq < last["change_seq"] and r.outcome != -1
    )
    start = min(start, int(controller.n_observations))
    if last["adaptation"] == "transfer" and start > 0 and _transfers(controller.model):
        X, y = controller.training_data(start)
        seed = int(controller.rng.integers(2**31))
        controller.install(controller.fit_model(X, y, seed, start))
    controller.adapt(start, last["adaptation"])
    log.info("resumed the %s adaptation from throw %d", last["adaptation"], last["change_seq"])
    return True


def run(
    cell: Cell,
    controller: Controller,
    store: Store,
    throws: int | None = None,
    *,
    run_id: int | None = None,
    config: dict[str, Any] | None = None,
    background: bool = True,
    table: bool = True,
    table_size: int = 101,
    tolerance: float = 0.01,
    seed: int | None = None,
    stop: threading.Event | None = None,
    progress: Callable[[LoopStats, ThrowRecord], None] | None = None,
    wait_for_table: bool = True,
    wait_at_end: bool = False,
    window: int = 50,
    max_staleness: int | None = DEFAULT_MAX_STALENESS,
    staleness_fraction: float | None = DEFAULT_STALENESS_FRACTION,
    detector: BernoulliCusum | None = None,
    adapt: str | None = DEFAULT_ADAPT,
    catch_up: bool | None = None,
) -> LoopStats:
    """Run the online learning loop on ``cell`` until the budget is spent or it is stopped.

    Args:
        cell: Any Cell (``next_object()``, ``throw(context, action)``).
        controller: The :class:`~bothrow.controller.Controller`; its ``refit_every`` sets the
            refit schedule (0: never refit).
        store: The throw log; every throw is committed before the next decision.
        throws: Number of throws to make in this call (None: until stopped).
        run_id: Run to extend (resume); a new run is started by default.
        config: Configuration recorded with a new run.
        background: Refit in a background thread (False: synchronously, deterministic).
        table: Tabulate decisions after refits (see :class:`Refitter` for when), where a table
            serves the loop's throws (:func:`~bothrow.table.serves_exploration`): the loop
            throws ``act`` alone, so a policy that draws afresh at every throw (Thompson
            sampling, information-directed) gets none, and its models are installed as soon
            as they are fitted.
        table_size: Grid contexts in a table.
        tolerance: Interpolation tolerance of a table.
        seed: Seed of the refits (drawn from the controller's generator by default).
        stop: Set it to stop after the current throw (see :func:`interrupt_after_throw`).
        progress: Called after each recorded throw with the stats and the record.
        wait_for_table: Install each model with its decision table (see :class:`Refitter`).
        wait_at_end: Wait for the last refit to finish and install it before returning.
        window: Size of the running success-rate window.
        max_staleness: The most known outcomes a deciding model may be behind the log; at the
            bound the loop waits for the refit in flight (None: never wait). A bound below
            ``refit_every - 1`` acts as ``refit_every - 1``, the schedule's own lag.
        staleness_fraction: The relative bound: a model fitted on ``n`` outcomes (since the
            training window's start) may lag at most ``max(1, floor(fraction * n))`` of them,
            and at most ``max_staleness`` (see :func:`allowed_lag`; None: the absolute bound
            alone; no effect when ``max_staleness`` is None).
        detector: The change test (:class:`~bothrow.drift.BernoulliCusum` with its defaults
            when None), fed each known outcome with the deciding model's prediction.
        adapt: What to do when it detects a change (each detection is logged in the store
            either way): ``"transfer"`` (default) or ``"window"`` train from the estimated
            change on (see :meth:`~bothrow.controller.Controller.adapt`; the loop waits for
            that first fit), ``"none"`` only logs; None does not test for changes at all.
        catch_up: While the model is behind the log, decide with it conditioned on the
            outcomes it lacks (:attr:`~bothrow.controller.Controller.catch_up`; a decision
            its table serves stays a lookup). None (default): with background refits only,
            so that a synchronous schedule decides exactly as before.

    Returns:
        The session's :class:`LoopStats`.

    Raises:
        InvalidInput: For a negative budget or a bad ``max_staleness`` or
            ``staleness_fraction``.
        BothrowError: From the cell (a hardware error) or the store; every throw recorded
            before it stays recorded.
    """
    if throws is not None and int(throws) < 0:
        raise InvalidInput(f"throws={throws!r} must be >= 0")
    bound = _check_staleness(max_staleness)
    fraction = _check_fraction(staleness_fraction)
    if adapt is not None and adapt not in ADAPTATIONS:
        raise InvalidInput(f"adapt={adapt!r} is not one of {', '.join(ADAPTATIONS)} (or None)")
    if adapt is not None and detector is None:
        detector = BernoulliCusum()
    if run_id is None:
        run_id = store.start_run(config or {}, controller.space)
    stop = stop or threading.Event()
    if seed is None:
        seed = int(controller.rng.integers(2**31))
    table = bool(table) and serves_exploration(controller)
    refitter = Refitter(controller, seed, table, table_size, tolerance, background, wait_for_table)
    caller_catch_up = controller.catch_up
    controller.catch_up = bool(background) if catch_up is None else bool(catch_up)
    caught_before = controller.caught_up_decisions
    stats = LoopStats(
        run_id=int(run_id),
        first_seq=store.next_seq(run_id),
        window=window,
        max_staleness=bound,
        adaptation=adapt or "",
        catch_up=controller.catch_up,
    )
    # Sequence numbers of this session's known outcomes, in the controller's order: a
    # detection's estimated change (a seq) becomes an index into the controller's data.
    known_seqs = array("q")
    known_offset = int(controller.n_observations)
    space = controller.space
    model_name = getattr(controller.model, "name", "")
    acq_name = getattr(controller.acquisition, "name", "")
    since = 0
    every = int(controller.refit_every)
    if controller.model.is_fitted:
        stats.model_n = int(controller.n_observations)
    if every and controller.n_observations and not controller.model.is_fitted:
        refitter.request()
    # The loop's own time on refits and tables since the last decision: it belongs to the
    # next throw (it delayed that decision).
    refit_s, table_s = 0.0, 0.0
    last_commit: tuple[int, float] | None = None
    told = False
    try:
        while throws is None or stats.throws < int(throws):
            if stop.is_set():
                stats.stopped = "interrupted"
                break
            refitter.poll()
            _sync(stats, refitter)
            try:
                context = cell.next_object()
            except StopIteration:
                stats.stopped = "cell"
                break
            known = int(controller.n_observations)
            lag = allowed_lag(known - int(controller.window_start), bound, fraction)
            if lag is not None:
                lag = max(lag, every - 1)  # the schedule's own lag: no refit could be nearer
            stats.lag_bound = lag
            if every and lag is not None and known - stats.model_n > lag:
                if not told:
                    log.info(
                        "the model is %d known outcomes behind the log (bound %d): waiting "
                        "for the refit in flight (the cell throws faster than the model refits)",
                        known - stats.model_n,
                        lag,
                    )
                    told = True
                waited = refitter.wait_for(known - lag)
                _sync(stats, refitter)
                stats.waits += 1
                stats.wait_s += waited
                refit_s += waited
                log.debug("waited %.3f s for a model on >= %d throws", waited, known - lag)
            started = time.time()
            t0 = time.perf_counter()
            model = controller.model
            model_n = stats.model_n if model.is_fitted else 0
            backlog = known - model_n
            action = controller.act(context)
            stats.caught_up = controller.caught_up_decisions - caught_before
            t1 = time.perf_counter()
            outcome = Outcome.from_label(cell.throw(context, action))
            t2 = time.perf_counter()
            finished = time.time()
            decision_s, throw_s = t1 - t0, t2 - t1
            detect_s = _detect_seconds(outcome, throw_s)
            s = space.context.validate(context)
            p, lo, hi = _prediction(model, space, s, action)
            rec = ThrowRecord(
                run_id=int(run_id),
                seq=stats.first_seq + stats.throws,
                started_at=started,
                finished_at=finished,
                context=tuple(float(v) for v in s),
                action=tuple(float(v) for v in action),
                outcome=outcome.code,
                reason=outcome.reason,
                details=dict(outcome.details),
                model=model_name,
                acquisition=acq_name,
                p_success=p,
                p_lower=lo,
                p_upper=hi,
                decision_s=decision_s,
                refit_s=stats.last_refit_s if model.is_fitted else None,
                model_n=model_n,
                robot_s=throw_s - (detect_s or 0.0),
                detect_s=detect_s,
                loop_refit_s=refit_s,
                loop_table_s=table_s,
                backlog=backlog,
                cycle_s=outcome.cycle_time,
            )
            t3 = time.perf_counter()
            store.record(rec, previous_commit=last_commit)
            commit_s = time.perf_counter() - t3
            last_commit = (rec.seq, commit_s)
            stats._add(outcome)
            stats.decision_s.append(decision_s)
            stats.backlog = backlog
            stats.max_backlog = max(stats.max_backlog, backlog)
            for phase, v in zip(
                PHASES,
                (decision_s, rec.robot_s, detect_s or 0.0, commit_s, refit_s, table_s),
                strict=True,
            ):
                stats.time_s[phase] += float(v or 0.0)
            refit_s, table_s = 0.0, 0.0
            controller.observe(s, action, outcome, refit=False)
            adapted = False
            if outcome.known and detector is not None and adapt is not None:
                known_seqs.append(rec.seq)
                found = detector.update(
                    rec.seq, p, outcome.code, model_n - int(controller.window_start)
                )
                if found is not None:
                    start = known_offset + bisect.bisect_left(known_seqs, found.change_seq)
                    refit_s += _adapt(found, start, adapt, controller, refitter, store, run_id)
                    stats.detections.append(found)
                    _sync(stats, refitter)
                    # The adaptation's fit already holds this outcome (with `none` nothing
                    # was fitted: the refit schedule goes on as if no test ran).
                    adapted = adapt != "none"
                    if adapted:
                        since = 0
            if outcome.known and not adapted:
                since += 1
                if every and since >= every:
                    since = 0
                    t4 = time.perf_counter()
                    before = refitter.last_finished
                    refitter.request()
                    if not background:
                        spent = time.perf_counter() - t4
                        fit = refitter.last_finished
                        table_s = (
                            fit.table_seconds if fit is not None and fit is not before else 0.0
                        )
                        refit_s = max(spent - table_s, 0.0)
                    _sync(stats, refitter)
            if progress is not None:
                progress(stats, rec)
        else:
            stats.stopped = "budget"
    finally:
        stats.time_s["refit"] += refit_s
        stats.time_s["table"] += table_s
        if last_commit is not None:
            with contextlib.suppress(Exception):  # a figure; the throws are already durable
                store.set_commit_seconds(int(run_id), *last_commit)
        if wait_at_end and stats.stopped in ("budget", "cell"):
            refitter.wait()
        refitter.close()
        _sync(stats, refitter)
        controller.catch_up = caller_catch_up
    log.info("loop ended (%s): %s", stats.stopped, stats.line())
    return stats
