import os
import signal
import threading

import numpy as np
import pytest
import torch

from bothrow import Controller
from bothrow.errors import FitWarning, InvalidInput
from bothrow.loop import (
    Paced,
    Refitter,
    allowed_lag,
    interrupt_after_throw,
    resume_adaptation,
    run,
)
from bothrow.store import Store, ThrowRecord
from bothrow.table import build_table, tabulated_acquisitions
from bothrow.types import Outcome
from sims.projectile import ProjectileCell


class CameraBlindEvery:
    """A projectile cell whose camera cannot tell the outcome of every k-th throw."""

    def __init__(self, cell, k):
        self.cell, self.k, self.n = cell, k, 0

    def next_object(self):
        return self.cell.next_object()

    def throw(self, s, a):
        self.n += 1
        r = self.cell.throw(s, a)
        return Outcome(-1, "camera") if self.n % self.k == 0 else r


def _paper(seed=0, refit_every=1):
    return Controller.preset("paper", seed=seed, refit_every=refit_every)


@pytest.fixture
def store(tmp_path):
    with Store(tmp_path / "t.db", space=_paper().space) as st:
        yield st


def test_every_throw_is_recorded_in_sequence(store):
    ctrl = _paper(refit_every=10)
    stats = run(
        CameraBlindEvery(ProjectileCell(seed=1), 7),
        ctrl,
        store,
        throws=30,
        background=False,
        table=False,
        config={"cell": "test"},
    )
    recs = store.throws(stats.run_id)
    assert [r.seq for r in recs] == list(range(1, 31))
    assert stats.throws == 30 and stats.stopped == "budget"
    assert stats.unknown == 4 and stats.successes + stats.misses == 26
    assert sum(r.outcome == -1 for r in recs) == 4
    assert ctrl.n_observations == 26 and ctrl.n_unknown == 4  # unknowns are not trained on
    assert stats.refits == 2 and stats.model_n == 20
    # Before the first model: no prediction; afterwards, the model's prediction of each action.
    assert all(r.p_success is None and r.model_n == 0 for r in recs[:11])
    assert all(0.0 <= r.p_success <= 1.0 and r.model_n >= 10 for r in recs[12:])
    assert all(r.decision_s >= 0 for r in recs)
    assert store.run(stats.run_id).config == {"cell": "test"}


def test_resume_continues_sequence_and_learning(store):
    ctrl = _paper(refit_every=5)
    first = run(ProjectileCell(seed=2), ctrl, store, throws=15, background=False, table=False)
    again = _paper(seed=1, refit_every=5)
    store.warm_start(again, first.run_id)
    assert again.n_observations == 15 and again.model.is_fitted
    second = run(
        ProjectileCell(seed=3),
        again,
        store,
        throws=10,
        run_id=first.run_id,
        background=False,
        table=False,
    )
    assert second.first_seq == 16 and second.last_seq == 25
    assert [r.seq for r in store.throws(first.run_id)] == list(range(1, 26))
    # The resumed run's first decision already used the model trained on the stored throws.
    assert store.throws(first.run_id)[15].model_n == 15


def test_failed_refit_keeps_last_good_model_and_loop_goes_on(store):
    ctrl = _paper(refit_every=5)
    run(ProjectileCell(seed=4), ctrl, store, throws=10, background=False, table=False)
    good = ctrl.model
    assert good.is_fitted
    # A NaN weight penalty makes the next fit's loss NaN: a real numerical failure.
    good.alpha = float("nan")
    with pytest.warns(FitWarning, match="keeping the last good model"):
        stats = run(ProjectileCell(seed=5), ctrl, store, throws=10, background=False, table=False)
    assert stats.failed_refits == 2 and stats.throws == 10 and stats.stopped == "budget"
    assert ctrl.model is good
    recs = store.throws(stats.run_id)
    assert all(r.p_success is not None for r in recs)


def test_background_refit_never_delays_a_throw(store):
    ctrl = _paper(refit_every=1)
    stats = run(ProjectileCell(seed=6), ctrl, store, throws=60, table=False, wait_at_end=True)
    recs = store.throws(stats.run_id)
    # The loop kept throwing while the first fit (requested after throw 1) ran.
    assert sum(r.model_n == 0 for r in recs) > 5
    assert stats.refits >= 1 and ctrl.model.is_fitted
    assert stats.model_n == 60  # wait_at_end installed a model fitted on every throw


def test_stop_event_ends_after_the_current_throw(store):
    stop = threading.Event()

    def progress(stats, rec):
        if rec.seq == 5:
            stop.set()

    stats = run(
        ProjectileCell(seed=7),
        _paper(),
        store,
        throws=50,
        stop=stop,
        progress=progress,
        table=False,
    )
    assert stats.stopped == "interrupted" and stats.throws == 5
    assert store.n_throws(stats.run_id) == 5


def test_sigint_stops_cleanly_after_the_current_throw(store):
    stop = threading.Event()

    def progress(stats, rec):
        if rec.seq == 3:
            os.kill(os.getpid(), signal.SIGINT)

    # The handler in force before (Python's default, or SIG_IGN in a background job) comes back.
    before = signal.getsignal(signal.SIGINT)
    with interrupt_after_throw(stop):
        stats = run(
            ProjectileCell(seed=8),
            _paper(refit_every=0),
            store,
            throws=50,
            stop=stop,
            progress=progress,
        )
    assert stats.stopped == "interrupted" and store.n_throws(stats.run_id) == 3
    assert signal.getsignal(signal.SIGINT) is before


def test_bad_budget(store):
    with pytest.raises(InvalidInput, match="throws=-1"):
        run(ProjectileCell(seed=0), _paper(), store, throws=-1)
    with pytest.raises(InvalidInput, match="pace"):
        Paced(ProjectileCell(seed=0), -1.0)


def _trained(seed=0, n=120):
    ctrl = _paper(seed=seed, refit_every=0)
    cell = ProjectileCell(seed=seed)
    for _ in range(n):
        s = cell.next_object()
        a = ctrl.act(s)
        ctrl.observe(s, a, cell.throw(s, a))
    ctrl.refit()
    return ctrl, cell


def test_table_matches_direct_optimisation_where_used():
    ctrl, _ = _trained()
    rng = np.random.default_rng(0)
    table = build_table(ctrl.model, tabulated_acquisitions(ctrl), 1, 3, rng, size=21)
    assert table is not None and table.model is ctrl.model
    entry = next(iter(table.entries.values()))
    assert entry.coverage > 0.5 and entry.max_error <= 0.01
    # At a node the lookup is the node's action; between nodes it interpolates.
    k = int(np.flatnonzero(np.isclose(entry.nodes, 0.25))[0])
    np.testing.assert_allclose(table.lookup(ctrl.greedy, [0.25]), entry.actions[k], atol=1e-12)
    np.testing.assert_allclose(entry.nodes[[0, -1]], [0.0, 1.0])
    assert np.all(np.diff(entry.nodes) > 0)
    ctrl.attach_table(table)
    S = np.random.default_rng(1).uniform(-0.2, 0.2, 20)
    A_table = np.array([ctrl.best(s) for s in S])
    covered = [table.lookup(ctrl.greedy, ctrl.space.context.to_unit(s)) is not None for s in S]
    ctrl.attach_table(None)
    A_direct = ctrl.best_many(S)
    p_table = ctrl.success_probability(S, A_table)
    p_direct = ctrl.success_probability(S, A_direct)
    gap = (p_direct - p_table)[np.array(covered)]
    assert gap.size and gap.max() <= 0.02  # the 0.01 tolerance plus the restarts' own spread


def test_table_falls_back_where_interpolation_is_not_exact():
    ctrl, _ = _trained(seed=1)
    table = build_table(
        ctrl.model, [ctrl.greedy], 1, 3, np.random.default_rng(0), size=9, tolerance=1e-4, refine=1
    )
    assert table is not None
    entry = table.entries[id(ctrl.greedy)]
    assert (~entry.ok).any() and entry.ok.any()
    assert entry.nodes.size > 9  # failing intervals were split once
    mid = 0.5 * (entry.nodes[1:] + entry.nodes[:-1])
    bad = float(mid[np.flatnonzero(~entry.ok)[0]])
    good = float(mid[np.flatnonzero(entry.ok)[0]])
    assert table.lookup(ctrl.greedy, [bad]) is None
    assert table.lookup(ctrl.greedy, [good]) is not None
    # Where the table does not cover the context, the controller optimises directly.
    ctrl.attach_table(table)
    s = ctrl.space.context.from_unit([bad])[0]
    a = ctrl.best(s)
    assert ctrl.space.action.contains(a)
    # Epsilon-greedy keeps exploring at its rate with a table: it always returns an action.
    rng = np.random.default_rng(2)
    picks = [table.choose(ctrl.acquisition, [bad], rng) for _ in range(30)]
    assert all(p is not None and p.shape == (3,) for p in picks)


def test_table_refuses_bad_settings_and_other_models():
    ctrl, _ = _trained(seed=2, n=40)
    rng = np.random.default_rng(0)
    with pytest.raises(InvalidInput, match="size"):
        build_table(ctrl.model, [ctrl.greedy], 1, 3, rng, size=2)
    with pytest.raises(InvalidInput, match="not deterministic"):
        build_table(ctrl.model, [ctrl.acquisition], 1, 3, rng, size=5)
    assert build_table(ctrl.model, [ctrl.greedy], 2, 3, rng) is None
    table = build_table(ctrl.model, [ctrl.greedy], 1, 3, rng, size=5, tolerance=1.0)
    other, _ = _trained(seed=3, n=40)
    with pytest.raises(InvalidInput, match="another model"):
        other.attach_table(table)
    # A model swapped in later is never decided with the old model's table.
    ctrl.attach_table(table)
    ctrl.install(other.model)
    assert ctrl.table is None


def test_refitter_background_installs_newest_model():
    ctrl, cell = _trained(seed=4, n=30)
    ref = Refitter(ctrl, seed=0, table=True, table_size=5, tolerance=1.0)
    old = ctrl.model
    ref.request()
    for _ in range(10):  # more data and more requests while the fit runs: merged into one
        s = cell.next_object()
        a = ctrl.space.action.sample(np.random.default_rng(0))
        ctrl.observe(s, a, cell.throw(s, a), refit=False)
        ref.request()
    assert ref.wait(timeout=120)
    assert ctrl.model is not old and ref.installed.n == 40
    assert ctrl.table is not None and ctrl.table.model is ctrl.model
    assert ref.fits <= 3
    with torch.no_grad():
        assert ctrl.model.probability(torch.full((1, 4), 0.5)).shape == (1,)


class GatedFitController(Controller):
    """A controller whose refits (real fits) finish only once the loop cannot go on without them.

    Each fit is held until the loop's thread waits for it (at the staleness bound, or when the
    loop ends), then fits for real: the slowest refit the loop can meet, made deterministic.
    """

    release: threading.Event | None = None

    def fit_model(self, X, y, seed, n=None):
        import sys
        import time

        main = threading.main_thread().ident
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            frame = sys._current_frames().get(main)
            waiting = False
            while frame is not None:
                waiting = waiting or frame.f_code.co_name in ("wait_for", "close")
                frame = frame.f_back
            if waiting:
                break
            if self.release is not None and self.release.is_set():
                break
            time.sleep(0.005)
        return super().fit_model(X, y, seed, n)


def test_a_fit_that_ends_after_close_builds_no_table(monkeypatch):
    import bothrow.loop

    built = []
    monkeypatch.setattr(bothrow.loop, "build_table", lambda *a, **k: built.append(a))
    base, cell, rng = _paper(seed=5), ProjectileCell(seed=5), np.random.default_rng(1)
    ctrl = GatedFitController(base.space, base.model, base.acquisition, refit_every=0, seed=5)
    for _ in range(6):
        s = cell.next_object()
        a = ctrl.space.action.sample(rng)
        ctrl.observe(s, a, cell.throw(s, a))
    ref = Refitter(ctrl, seed=0, table=True, table_size=5)
    ref.request()  # held until close() waits for it; no newer request is pending then
    ref.close()
    assert ref.installed is None and built == []


def test_the_loop_waits_for_a_fit_never_for_a_table(monkeypatch):
    # The first table is slow: it builds only once it is cancelled (or after a minute, which
    # would fail the test below). Waiting for a fit installs its model at once, without that
    # table, and cancels it, so the next fit starts; that fit's table builds normally.
    import time

    import bothrow.loop

    real = bothrow.loop.build_table
    calls = []

    def slow_first(*args, cancel=None, **kwargs):
        calls.append(cancel)
        if len(calls) == 1:
            deadline = time.monotonic() + 60.0
            while not cancel() and time.monotonic() < deadline:
                time.sleep(0.01)
        return real(*args, cancel=cancel, **kwargs)

    monkeypatch.setattr(bothrow.loop, "build_table", slow_first)
    ctrl, cell = _trained(seed=3, n=30)
    ref = Refitter(ctrl, seed=0, table=True, table_size=5, tolerance=1.0)
    ref.request()  # nothing newer is waiting, so this fit's table is built (slowly)
    while not calls:
        time.sleep(0.01)
    rng = np.random.default_rng(2)
    for _ in range(3):
        s = cell.next_object()
        a = ctrl.space.action.sample(rng)
        ctrl.observe(s, a, cell.throw(s, a), refit=False)
    ref.request()  # pending behind the table
    ref.wait_for(30)
    assert ctrl.model_n == 30 and ctrl.table is None  # the model, without its table
    assert calls[0]() is True  # that table is cancelled
    assert ref.wait(timeout=120)
    assert ref.installed.n == 33 and ctrl.model_n == 33
    assert len(calls) == 2 and ctrl.table is not None and ctrl.table.model is ctrl.model
    assert ref.fits == 2 and ref.failures == 0


@pytest.mark.parametrize("k", [2, 4], ids=["K=2", "K=4"])
def test_slow_refit_makes_the_loop_wait_exactly_at_the_bound(store, k):
    base = _paper(seed=9, refit_every=1)
    ctrl = GatedFitController(base.space, base.model, base.acquisition, refit_every=1, seed=9)
    stats = run(
        ProjectileCell(seed=9),
        ctrl,
        store,
        throws=3 * (k + 2),
        table=False,
        max_staleness=k,
        staleness_fraction=None,
    )
    recs = store.throws(stats.run_id)
    backlog = [r.backlog for r in recs]
    # Throw j (1-based) is decided with j - 1 known outcomes; the first fit (on 1) is held, so
    # the backlog climbs 0, 1, ..., k, and throw k + 2 waits for that fit instead of exceeding k.
    assert backlog[: k + 1] == list(range(k + 1))
    assert all(r.loop_refit_s == 0.0 for r in recs[: k + 1])
    assert recs[k + 1].loop_refit_s > 0.0 and recs[k + 1].model_n >= 1
    assert max(backlog) == k and stats.max_backlog == k
    assert stats.waits >= 2 and stats.wait_s > 0.0
    assert stats.waits == sum(r.loop_refit_s > 0.0 for r in recs)
    # The bound held for every decision: never more than k known outcomes behind the log.
    known_before = np.cumsum([0] + [r.outcome != -1 for r in recs])[:-1]
    assert np.all(known_before - np.array([r.model_n for r in recs]) <= k)
    assert all(ctrl.space.action.contains(np.array(r.action)) for r in recs)


def test_the_relative_bound_holds_a_young_model_closer_to_the_log(store):
    base = _paper(seed=11, refit_every=1)
    ctrl = GatedFitController(base.space, base.model, base.acquisition, refit_every=1, seed=11)
    stats = run(
        ProjectileCell(seed=11),
        ctrl,
        store,
        throws=20,
        table=False,
        max_staleness=3,
        staleness_fraction=0.25,
    )
    recs = store.throws(stats.run_id)
    backlog = [r.backlog for r in recs]
    # Throw j is decided with j - 1 known outcomes: a lag of at most max(1, (j - 1) // 4),
    # and at most 3; every fit is held until the loop waits, so the backlog meets the bound.
    bounds = [allowed_lag(j, 3, 0.25) for j in range(20)]
    assert bounds[:8] == [1] * 8 and bounds[8:12] == [2] * 4 and bounds[12:] == [3] * 8
    assert all(b <= bound for b, bound in zip(backlog, bounds, strict=True))
    assert max(backlog[:8]) == 1 and max(backlog[8:12]) == 2 and max(backlog[12:]) == 3
    assert stats.lag_bound == 3 and stats.waits >= 5
    assert all(ctrl.space.action.contains(np.array(r.action)) for r in recs)


@pytest.mark.parametrize("bad", [0.0, 1.5, -0.1, True, "1/32"], ids=str)
def test_bad_staleness_fraction_is_refused(store, bad):
    with pytest.raises(InvalidInput, match="staleness_fraction="):
        run(ProjectileCell(seed=0), _paper(), store, throws=1, staleness_fraction=bad)


def test_unbounded_staleness_never_waits(store):
    base = _paper(seed=10, refit_every=1)
    ctrl = GatedFitController(base.space, base.model, base.acquisition, refit_every=1, seed=10)
    ctrl.release = threading.Event()  # the first fit is held until the last throw

    def progress(stats, rec):
        if rec.seq == 12:
            ctrl.release.set()

    stats = run(
        ProjectileCell(seed=10),
        ctrl,
        store,
        throws=12,
        table=False,
        max_staleness=None,
        progress=progress,
    )
    recs = store.throws(stats.run_id)
    assert stats.waits == 0 and stats.refits == 0
    assert [r.backlog for r in recs] == list(range(12))


@pytest.mark.parametrize("bad", [-1, 1.5, True, "8"], ids=["negative", "float", "bool", "str"])
def test_bad_staleness_bound_is_refused(store, bad):
    with pytest.raises(InvalidInput, match=f"max_staleness={bad!r}"):
        run(ProjectileCell(seed=0), _paper(), store, throws=1, max_staleness=bad)


def test_sync_refits_skip_tables_a_model_would_not_use_and_are_timed(store):
    ctrl = _paper(seed=11, refit_every=1)
    stats = run(ProjectileCell(seed=11), ctrl, store, throws=6, background=False, table_size=5)
    recs = store.throws(stats.run_id)
    # A model refitted after every throw makes one decision: it is not tabulated.
    assert ctrl.table is None and stats.time_s["table"] == 0.0 and stats.refits == 6
    assert all(r.loop_refit_s > 0.0 and r.loop_table_s == 0.0 for r in recs[1:])
    assert [r.backlog for r in recs] == [0] * 6  # a synchronous loop is never behind
    assert all(r.commit_s is not None and r.commit_s > 0.0 for r in recs)
    assert all(r.robot_s is not None and r.robot_s >= 0.0 and r.detect_s is None for r in recs)
    per = stats.per_throw_s()
    assert set(per) == {"decision", "robot", "detect", "commit", "refit", "table"}
    assert per["refit"] > 0.0 and "refit" in stats.split_line()
    # A model that will make many decisions is tabulated.
    ctrl = _paper(seed=12, refit_every=60)
    ctrl.observe(0.0, [0.08, 0.07, 0.06], 1)
    run(ProjectileCell(seed=12), ctrl, store, throws=1, background=False, table_size=5)
    assert ctrl.table is not None and ctrl.table.model is ctrl.model


@pytest.mark.parametrize(("preset", "tabulated"), [("gp-ts", False), ("gp-ucb", True)])
def test_the_loop_tabulates_only_what_its_throws_would_look_up(store, preset, tabulated):
    # The loop throws `act` alone: Thompson sampling draws afresh at every throw, so a table
    # (the greedy choice only) would serve none of them and is not built; UCB's is.
    from bothrow.table import serves_exploration

    ctrl = Controller.preset(preset, seed=13, refit_every=60, max_inducing=16)
    assert serves_exploration(ctrl) is tabulated
    rng = np.random.default_rng(13)
    for _ in range(8):
        ctrl.observe(float(rng.uniform(-0.2, 0.2)), ctrl.space.action.sample(rng), 1)
    ctrl.observe(0.0, [0.08, 0.07, 0.06], 0)
    stats = run(ProjectileCell(seed=13), ctrl, store, throws=1, background=False, table_size=5)
    assert stats.refits == 1 and ctrl.model.is_fitted
    assert (ctrl.table is not None) is tabulated


class DetectingCell:
    """A projectile cell that reports how long its (simulated) camera took to decide."""

    def __init__(self, cell):
        self.cell = cell

    def next_object(self):
        return self.cell.next_object()

    def throw(self, s, a):
        r = self.cell.throw(s, a)
        return Outcome(r.code, r.reason, {**r.details, "detect_s": 0.0})


def test_detection_time_reported_by_the_cell_is_split_from_the_robot(store):
    stats = run(DetectingCell(ProjectileCell(seed=13)), _paper(refit_every=0), store, throws=3)
    recs = store.throws(stats.run_id)
    assert all(r.detect_s == 0.0 and r.robot_s >= 0.0 for r in recs)


class BreaksAt:
    """A cell on which every throw succeeds until throw ``at``, and every one misses after it."""

    def __init__(self, at):
        self.at, self.n, self.rng = at, 0, np.random.default_rng(0)

    def next_object(self):
        return float(self.rng.uniform(-0.2, 0.2))

    def throw(self, s, a):
        self.n += 1
        return Outcome(1 if self.n < self.at else 0, "")


def test_a_detected_change_is_logged_and_the_model_trains_from_it(store):
    from bothrow.drift import BernoulliCusum

    ctrl = _paper(seed=12, refit_every=5)
    lines = []
    stats = run(
        BreaksAt(31),
        ctrl,
        store,
        throws=45,
        background=False,
        table=False,
        detector=BernoulliCusum(warmup=10, threshold=4.0),
        adapt="window",
        progress=lambda st, rec: lines.append(st.line()),
    )
    assert stats.detections, "the change went undetected"
    first = stats.detections[0]
    assert 31 <= first.change_seq <= first.seq <= 40
    (logged, *_) = store.detections(stats.run_id)
    assert logged["seq"] == first.seq and logged["adaptation"] == "window"
    assert logged["evidence"]["misses"] == first.misses == first.throws
    # The training window starts at the estimated change (every outcome here is known).
    last = stats.detections[-1]
    assert ctrl.window_start == last.change_seq - 1
    X, y = ctrl.training_data()
    assert X.shape[0] == ctrl.n_observations - ctrl.window_start and float(y.max()) == 0.0
    assert any("changes 1 (last at throw" in line for line in lines)
    recs = store.throws(stats.run_id)
    assert all(ctrl.space.action.contains(np.array(r.action)) for r in recs)


def test_no_change_is_tested_when_adapt_is_none(store):
    ctrl = _paper(seed=13, refit_every=5)
    stats = run(BreaksAt(16), ctrl, store, throws=30, background=False, table=False, adapt=None)
    assert stats.detections == [] and store.detections(stats.run_id) == []
    assert "changes" not in stats.line()


def test_adapt_none_only_logs_its_detections_and_throws_as_no_test_does(tmp_path):
    from bothrow.drift import BernoulliCusum

    runs = {}
    for adapt in (None, "none"):
        with Store(str(tmp_path / f"{adapt}.db")) as s:
            stats = run(
                BreaksAt(16),
                _paper(seed=14, refit_every=5),
                s,
                throws=40,
                background=False,
                table=False,
                detector=BernoulliCusum(warmup=5, threshold=3.0),
                adapt=adapt,
            )
            runs[adapt] = (
                stats.detections,
                [(r.action, r.outcome) for r in s.throws(stats.run_id)],
            )
    # The test alarmed (and logged) without moving the refit schedule: the same throws.
    assert runs["none"][0] and not runs[None][0]
    assert runs["none"][1] == runs[None][1]


def test_bad_adaptation_is_refused(store):
    with pytest.raises(InvalidInput, match="adapt='forget'"):
        run(ProjectileCell(seed=0), _paper(), store, throws=1, adapt="forget")


@pytest.mark.parametrize("catch_up", [None, False], ids=["default", "off"])
def test_decisions_behind_a_held_refit_fold_in_the_outcomes_they_lack(store, catch_up):
    base = Controller.preset("gp", seed=5, refit_every=1, max_inducing=32)
    ctrl = GatedFitController(base.space, base.model, base.acquisition, refit_every=1, seed=5)
    stats = run(
        ProjectileCell(seed=5),
        ctrl,
        store,
        throws=12,
        table=False,
        max_staleness=4,
        staleness_fraction=None,
        catch_up=catch_up,
    )
    recs = store.throws(stats.run_id)
    # A decision is caught up exactly when its model (before the first fit: the prior) is
    # behind the log.
    behind = sum(r.backlog > 0 for r in recs)
    assert behind >= 4
    assert stats.caught_up == (behind if catch_up is None else 0)
    assert stats.catch_up is (catch_up is None)
    assert ctrl.catch_up is False  # the caller's setting is back after the loop
    assert all(ctrl.space.action.contains(np.array(r.action)) for r in recs)
    if catch_up is None:
        assert "caught up" in stats.line()


@pytest.mark.parametrize(
    ("preset", "options", "base_fits"),
    [("gp", {}, 1), ("gp-phys", {"particles": 64, "policy": "greedy"}, 0)],
)
def test_resuming_a_transfer_refits_the_base_only_for_a_model_whose_restart_uses_it(
    tmp_path, preset, options, base_fits
):
    cell = ProjectileCell(seed=2)
    ctrl = Controller.preset(preset, seed=0, refit_every=0, **options)
    rng = np.random.default_rng(3)
    with Store(tmp_path / "r.db", space=ctrl.space) as st:
        run_id = st.start_run({"preset": preset})
        for seq in range(1, 13):
            s = float(cell.space.context.sample(rng)[0])
            a = tuple(float(v) for v in cell.space.action.sample(rng))
            r = cell.throw(s, a)
            st.record(ThrowRecord(run_id, seq, 100.0 + seq, 100.5 + seq, (s,), a, r.code))
            ctrl.observe(s, a, r)
        st.record_detection(run_id, 12, 7, "transfer", {"statistic": 9.5})
        fits = []
        fit_model = ctrl.fit_model
        ctrl.fit_model = lambda X, y, seed, n=None: fits.append(n) or fit_model(X, y, seed, n)
        assert resume_adaptation(ctrl, st, run_id)
    assert fits == [6] * base_fits  # on the 6 throws before the change, or not at all
    ctrl.refit()
    assert ctrl.model.train_inputs[0].shape[0] == 6  # either way, trained from the change on
