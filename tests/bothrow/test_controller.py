import numpy as np
import pytest
import torch

from bothrow import Controller, InvalidInput, Outcome
from bothrow.errors import FitWarning
from sims import ProjectileCell


def _run(ctrl, cell, n, after=None):
    """``n`` throws at the cell's objects; ``after(i)`` runs after throw ``i``; the actions."""
    actions = []
    for i in range(n):
        s = cell.next_object()
        a = ctrl.act(s)
        actions.append(a)
        ctrl.observe(s, a, cell.throw(s, a))
        if after is not None:
            after(i)
    return np.array(actions)


def test_random_before_first_fit_and_in_bounds():
    ctrl = Controller.preset("paper", seed=0, refit_every=0)
    acts = np.array([ctrl.act(0.0) for _ in range(50)])
    ctrl.space.action.validate_batch(acts)
    assert acts.std(axis=0).min() > 0.005  # uniform random, not a fixed default
    with pytest.raises(InvalidInput, match="no fitted model"):
        ctrl.success_probability(0.0, acts[0])


def test_paper_preset_learns_on_projectile():
    cell = ProjectileCell(seed=0)
    ctrl = Controller.preset("paper", seed=0, refit_every=50)
    _run(ctrl, cell, 200)
    assert ctrl.refit_count == 4
    S = np.linspace(-0.2, 0.2, 40)
    A = ctrl.best_many(S)
    ctrl.space.action.validate_batch(A)
    assert cell.success_probability(S, A).mean() > 0.3  # random actions: ~0.19
    p = ctrl.success_probability(S, A)
    assert p.shape == (40,) and np.all((0 <= p) & (p <= 1))


def test_determinism_by_seed():
    def actions(seed):
        cell = ProjectileCell(seed=1)
        ctrl = Controller.preset("paper", seed=seed, refit_every=25)
        _run(ctrl, cell, 60)
        return ctrl.best(0.05), ctrl.act_many([0.0, 0.1])

    a1, b1 = actions(5)
    a2, b2 = actions(5)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(b1, b2)


def test_scoring_with_its_own_generator_leaves_the_trajectory_alone():
    def trajectory(score_every):
        ctrl = Controller.preset("paper", seed=3, refit_every=10)
        score_rng = np.random.default_rng(5)

        def score(i):
            if score_every and i % score_every == 0:
                ctrl.best_many([-0.1, 0.0, 0.1], rng=score_rng)
                ctrl.best(0.05, rng=score_rng)

        return _run(ctrl, ProjectileCell(seed=2), 40, score)

    np.testing.assert_array_equal(trajectory(0), trajectory(3))
    np.testing.assert_array_equal(trajectory(0), trajectory(7))


def test_scoring_with_the_controllers_generator_changes_the_trajectory():
    # The counterpart of the test above: without a generator of its own, best_many advances the
    # controller's random state (which is why studies pass one).
    plain = _run(Controller.preset("paper", seed=3, refit_every=10), ProjectileCell(seed=2), 30)
    ctrl = Controller.preset("paper", seed=3, refit_every=10)
    scored = _run(ctrl, ProjectileCell(seed=2), 30, lambda i: ctrl.best_many([-0.1, 0.0, 0.1]))
    assert not np.array_equal(plain, scored)


def test_unknown_outcomes_are_counted_not_trained_on():
    ctrl = Controller.preset("paper", seed=0, refit_every=0)
    ctrl.observe(0.0, [0.08, 0.07, 0.06], Outcome.UNKNOWN)
    ctrl.observe(0.0, [0.08, 0.07, 0.06], 1)
    assert ctrl.n_observations == 1 and ctrl.n_unknown == 1


@pytest.mark.parametrize(
    "context, action, outcome, needle",
    [
        (0.5, [0.08, 0.07, 0.06], 1, "s=0.5"),
        (0.0, [0.08, 0.2, 0.06], 1, "y=0.2"),
        (0.0, [0.08, 0.07, 0.06], 2, "not a label"),
        (float("nan"), [0.08, 0.07, 0.06], 0, "not finite"),
    ],
    ids=["context", "action", "label", "nan"],
)
def test_observe_rejects_bad_input_and_records_nothing(context, action, outcome, needle):
    ctrl = Controller.preset("paper", seed=0, refit_every=0)
    with pytest.raises(InvalidInput, match=needle):
        ctrl.observe(context, action, outcome)
    assert ctrl.n_observations == 0


def test_failed_refit_keeps_last_good_model():
    cell = ProjectileCell(seed=0)
    ctrl = Controller.preset("paper", seed=0, refit_every=0)
    _run(ctrl, cell, 30)
    assert ctrl.refit()
    good = ctrl.model

    def broken(X, y, seed):
        raise FloatingPointError("loss is nan")

    ctrl.fit_model = broken  # type: ignore[method-assign]
    with pytest.warns(FitWarning, match="keeping the last good model"):
        assert not ctrl.refit()
    assert ctrl.model is good and ctrl.failed_refits == 1
    a = ctrl.best(0.0)  # still decides
    ctrl.space.action.validate(a)


def test_unknown_preset_and_bad_refit_every():
    with pytest.raises(InvalidInput, match="unknown preset 'nope'"):
        Controller.preset("nope")
    with pytest.raises(InvalidInput, match="refit_every"):
        Controller.preset("paper", refit_every=-1)


def test_mlp_has_no_interval():
    cell = ProjectileCell(seed=0)
    ctrl = Controller.preset("paper", seed=0, refit_every=20)
    _run(ctrl, cell, 20)
    with pytest.raises(NotImplementedError):
        ctrl.success_interval(0.0, [0.08, 0.07, 0.06])
    with pytest.raises(InvalidInput, match="level"):
        ctrl.success_interval(0.0, [0.08, 0.07, 0.06], level=1.5)


def test_initial_design_throws_sobol_points_then_asks_the_acquisition():
    from scipy.stats import qmc

    ctrl = Controller.preset("gp-ucb", seed=1, initial_design=8)
    acts = _run(ctrl, ProjectileCell(seed=0), 10)
    U = ctrl.space.action.to_unit(acts[:8])
    # A scrambled Sobol point set: one point in each half of every axis, four of each.
    assert all(np.sum(U[:, j] < 0.5) == 4 for j in range(3))
    assert qmc.discrepancy(U) < qmc.discrepancy(np.random.default_rng(0).random((8, 3)))
    # After the design the acquisition decides: throws 9 and 10 are not the design's next points.
    longer = Controller.preset("gp-ucb", seed=1, initial_design=10)
    design = longer.space.action.from_unit(longer._design)
    np.testing.assert_allclose(design[:8], acts[:8])
    assert not np.allclose(design[8:], acts[8:])
    # The design is the same whatever the context, and determined by the seed.
    again = Controller.preset("gp-ucb", seed=1, initial_design=8)
    np.testing.assert_array_equal(again.act(0.17), acts[0])
    with pytest.raises(InvalidInput, match="initial_design=-1"):
        Controller.preset("gp-ucb", seed=1, initial_design=-1)


def test_gp_preset_is_ucb_with_256_inducing_points():
    gp = Controller.preset("gp", seed=4)
    assert gp.acquisition.kappa == 1.0 and gp.model.max_inducing == 256
    ucb = Controller.preset("gp-ucb", seed=4, max_inducing=256)
    cell = ProjectileCell(seed=4)
    ctx = np.random.default_rng(5)
    for _ in range(6):
        s = float(cell.space.context.sample(ctx)[0])
        a, b = gp.act(s), ucb.act(s)
        np.testing.assert_array_equal(a, b)
        r = cell.throw(s, a)
        gp.observe(s, a, r)
        ucb.observe(s, b, r)
    assert Controller.preset("gp", seed=4, max_inducing=64).model.max_inducing == 64


def test_adapt_moves_the_training_window_and_validates():
    ctrl = Controller.preset("paper", seed=0, refit_every=0)
    rng = np.random.default_rng(0)
    for i in range(10):
        ctrl.observe(0.0, ctrl.space.action.sample(rng), i % 2)
    ctrl.adapt(6, "window")
    X, y = ctrl.training_data()
    assert ctrl.window_start == 6 and X.shape[0] == 4
    assert torch.equal(y, torch.tensor([0.0, 1.0, 0.0, 1.0], dtype=torch.float64))
    X8, _ = ctrl.training_data(8)
    assert X8.shape[0] == 2
    ctrl.adapt(2, "none")
    assert ctrl.window_start == 6
    with pytest.raises(InvalidInput, match="adaptation 'reset'"):
        ctrl.adapt(6, "reset")
    with pytest.raises(InvalidInput, match="start=11"):
        ctrl.adapt(11, "window")


def test_max_data_trains_on_the_most_recent_outcomes_only():
    ctrl = Controller.preset("gp", seed=0, refit_every=0, max_data=4)
    assert ctrl.max_data == 4
    assert Controller.preset("gp", seed=0).max_data == 4096
    assert Controller.preset("gp", seed=0, max_data=0).max_data is None
    rng = np.random.default_rng(1)
    for i in range(10):
        ctrl.observe(0.0, ctrl.space.action.sample(rng), Outcome(i % 2, "" if i % 2 else "short"))
    X, y = ctrl.training_data()
    assert X.shape[0] == 4 and torch.equal(y, torch.tensor([0.0, 1.0, 0.0, 1.0]).double())
    assert ctrl.training_data(6)[0].shape[0] == 4
    assert ctrl.miss_sides(6).shape == (4,)
    ctrl.adapt(8, "window")
    assert ctrl.training_data()[0].shape[0] == 2
    base = Controller.preset("paper", seed=0)
    with pytest.raises(InvalidInput, match="max_data=-1"):
        Controller(base.space, base.model, base.acquisition, max_data=-1)


def _random_throws(ctrl, cell, rng, n):
    """Observe ``n`` throws of random actions on ``cell`` (no refit unless the schedule says)."""
    for _ in range(n):
        s = cell.next_object()
        a = ctrl.space.action.sample(rng)
        ctrl.observe(s, a, cell.throw(s, a))


def _gp_behind(n_fit=20, n_more=5, seed=3):
    """A ``gp`` controller fitted on ``n_fit`` throws that has seen ``n_more`` more since."""
    cell = ProjectileCell(seed=seed)
    ctrl = Controller.preset("gp", seed=seed, refit_every=0, max_inducing=32)
    rng = np.random.default_rng(seed)
    _random_throws(ctrl, cell, rng, n_fit)
    ctrl.refit()
    _random_throws(ctrl, cell, rng, n_more)
    return ctrl, cell


def test_catch_up_decides_with_the_model_conditioned_on_what_it_lacks():
    ctrl, cell = _gp_behind()
    assert ctrl.model_n == 20 and ctrl.n_observations == 25
    # Off by default: decisions use the model as fitted.
    assert ctrl.decision_model() is ctrl.model
    ctrl.catch_up = True
    caught = ctrl.decision_model()
    assert caught is not ctrl.model and caught.fit_info["conditioned_on"] == 5
    assert ctrl.decision_model() is caught  # computed once per new outcome
    X, y = ctrl.training_data()
    want = ctrl.model.conditioned(X[20:], y[20:])
    g = torch.Generator().manual_seed(0)
    T = torch.rand(50, ctrl.space.dim, dtype=torch.float64, generator=g)
    assert torch.allclose(caught.probability(T), want.probability(T))
    before = ctrl.caught_up_decisions
    a = ctrl.act(0.05)
    assert ctrl.space.action.contains(a) and ctrl.caught_up_decisions == before + 1
    s = cell.next_object()
    ctrl.observe(s, a, cell.throw(s, a))
    assert ctrl.decision_model().fit_info["conditioned_on"] == 6
    # A refit covers everything again; a model installed without its snapshot is used as is.
    ctrl.refit()
    assert ctrl.decision_model() is ctrl.model
    ctrl.observe(s, a, 1)
    ctrl.install(ctrl.model)
    assert ctrl.decision_model() is ctrl.model


def test_catch_up_leaves_a_model_that_cannot_be_conditioned_alone():
    ctrl = Controller.preset("paper", seed=0, refit_every=0)
    ctrl.catch_up = True
    cell = ProjectileCell(seed=0)
    rng = np.random.default_rng(0)
    _random_throws(ctrl, cell, rng, 20)
    ctrl.refit()
    _random_throws(ctrl, cell, rng, 10)
    assert ctrl.model_n == 20 and ctrl.decision_model() is ctrl.model
    ctrl.act(0.0)
    assert ctrl.caught_up_decisions == 0


def test_catch_up_before_the_first_fit_decides_from_the_prior_conditioned_on_the_outcomes():
    ctrl = Controller.preset("gp", seed=2, refit_every=0, max_inducing=32)
    assert ctrl.model_n == 0 and not ctrl.model.is_fitted
    _random_throws(ctrl, ProjectileCell(seed=2), np.random.default_rng(2), 3)
    # Without catch-up the first throws stay random until a fit; with it, the prior GP
    # conditioned on the three outcomes decides.
    assert ctrl.decision_model() is ctrl.model
    ctrl.catch_up = True
    prior = ctrl.decision_model()
    assert prior.is_fitted and prior.fit_info["conditioned_on"] == 3
    assert not ctrl.model.is_fitted
    A = ctrl.act_many([0.0, 0.1])
    assert A.shape == (2, 3) and all(ctrl.space.action.contains(a) for a in A)


def test_catch_up_folds_in_at_most_the_most_recent_outcomes():
    from bothrow.controller import CATCH_UP_MAX

    ctrl, _ = _gp_behind(n_fit=10, n_more=CATCH_UP_MAX + 6, seed=4)
    ctrl.catch_up = True
    caught = ctrl.decision_model()
    assert caught.fit_info["conditioned_on"] == CATCH_UP_MAX
    X, y = ctrl.training_data()
    want = ctrl.model.conditioned(X[-CATCH_UP_MAX:], y[-CATCH_UP_MAX:])
    T = torch.rand(
        20, ctrl.space.dim, dtype=torch.float64, generator=torch.Generator().manual_seed(1)
    )
    assert torch.allclose(caught.probability(T), want.probability(T))
