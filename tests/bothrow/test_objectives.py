"""Objectives: success (unchanged), throughput p / T and fastest-above, for every preset."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bothrow import Controller
from bothrow.errors import InvalidInput
from bothrow.objectives import FastestAbove, ObjectiveValue, Success, Throughput, make_objective
from bothrow.space import wide_space
from bothrow.types import Outcome


def test_values_by_hand():
    p = torch.tensor([0.9, 0.5, 0.99])
    log_t = torch.log(torch.tensor([0.3, 0.25, 0.6]))
    torch.testing.assert_close(Throughput().value(p, log_t), torch.tensor([3.0, 2.0, 1.65]))
    fa = FastestAbove(0.95)
    w = 0.005
    shortfall = torch.tensor(w * np.logaddexp(0.0, np.array([0.05, 0.45, -0.04]) / w))
    torch.testing.assert_close(fa.value(p, log_t), -log_t - 200.0 * shortfall.float())
    assert float(fa.value(p, log_t)[2] + log_t[2]) > -1e-3  # well above the floor: ~no cost
    assert fa.latent_floor == pytest.approx(1.6448536, abs=1e-6)
    assert Success().value(p, log_t) is p


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("gp:objective=fastest", "unknown objective 'fastest'"),
        ("gp:objective=fastest-above,floor=1.2", r"floor=1.2 is outside \(0, 1\)"),
        ("gp:objective=throughput,floor=0.9", "does not take the option"),
        ("gp:objective=fastest-above,quantile=0.7", r"quantile=0.7 is outside \(0, 0.5\)"),
        ("gp:objective=fastest-above,quantile=0", r"quantile=0 is outside \(0, 0.5\)"),
        ("gp:objective=fastest-above,quantile=low", "quantile='low' is not a number"),
        ("gp:objective=throughput,quantile=0.1", "does not take the option"),
    ],
)
def test_bad_objective_options_are_clear_errors(spec, match):
    with pytest.raises(InvalidInput, match=match):
        Controller.preset(spec, seed=0)


def test_make_objective_by_name():
    assert isinstance(make_objective(None), Success)
    assert make_objective("fastest-above", floor=0.9).floor == 0.9
    assert make_objective("fastest-above", floor=0.9).quantile is None
    assert repr(make_objective("fastest-above", quantile=0.1)) == (
        "FastestAbove(floor=0.95, quantile=0.1)"
    )
    obj = Throughput()
    assert make_objective(obj) is obj


def test_success_objective_is_the_default_bit_for_bit():
    from sims import ProjectileCell

    runs = []
    for spec in ("gp-ucb", "gp-ucb:objective=success"):
        cell = ProjectileCell(seed=3)
        ctrl = Controller.preset(spec, seed=1, refit_every=4)
        actions = []
        for _ in range(10):
            s = cell.next_object()
            a = ctrl.act(s)
            ctrl.observe(s, a, cell.throw(s, a))
            actions.append(a)
        assert getattr(ctrl.model, "cycle", None) is None  # no cycle-time model under success
        runs.append(np.stack(actions))
    np.testing.assert_array_equal(runs[0], runs[1])


def _two_ways_controller(spec: str) -> Controller:
    """A controller fed throws of the wide box where short moves and long ones both succeed.

    A move takes ``0.25 + y`` s; ``t`` past 0.3 s misses. Every choice that succeeds is equally
    sure, so only the cycle time separates them: the shortest move is the fastest.
    """
    space = wide_space()
    ctrl = Controller.preset(spec, seed=0, space=space, refit_every=0)
    rng = np.random.default_rng(0)
    for _ in range(80):
        s = float(rng.uniform(-0.2, 0.2))
        a = space.action.sample(rng)
        cycle = 0.25 + float(a[1])
        ctrl.observe(s, a, Outcome(int(a[0] <= 0.3), cycle_time=cycle))
    ctrl.refit()
    return ctrl


@pytest.mark.parametrize("objective", ["throughput", "fastest-above,floor=0.8"])
def test_objectives_choose_the_fast_way_that_succeeds(objective):
    # (80 random throws leave the classifier short of 0.95 at the box's corners.)
    ctrl = _two_ways_controller(f"gp:objective={objective}")
    S = np.linspace(-0.2, 0.2, 9)
    A = ctrl.best_many(S, rng=np.random.default_rng(1))
    assert (A[:, 1] <= 0.1).all() and (A[:, 0] <= 0.3).all()
    np.testing.assert_allclose(ctrl.cycle_time(S, A), 0.25 + A[:, 1], rtol=0.05)
    assert (ctrl.success_probability(S, A) > 0.8).all()


def test_credible_bound_puts_the_lower_bound_on_the_floor():
    # The same throws, the floor on the mean and on the 10% quantile of P(success).
    S = np.linspace(-0.2, 0.2, 9)
    floor = 0.8
    chosen = {}
    for name, extra in (("mean", ""), ("bound", ",quantile=0.1")):
        ctrl = _two_ways_controller(f"gp:objective=fastest-above,floor={floor}{extra}")
        A = ctrl.best_many(S, rng=np.random.default_rng(1))
        X = torch.as_tensor(wide_space().joint_unit(S[:, None], A))
        with torch.no_grad():
            lower, _ = ctrl.model.interval(X, level=0.8)
        chosen[name] = (lower.numpy(), ctrl.success_probability(S, A), A)
    lower, p, A = chosen["bound"]
    assert (lower >= floor - 0.01).all()  # the bound meets the floor, not only the mean
    # Still the way that lands (t <= 0.3 s), mostly the short move (an edge context, with
    # fewer throws near it, may take a longer one it is surer of).
    assert (A[:, 0] <= 0.3).all() and np.median(A[:, 1]) <= 0.1
    lower_mean, p_mean, _ = chosen["mean"]
    assert lower.mean() > lower_mean.mean() and p.mean() > p_mean.mean()


def test_credible_bound_leaves_an_exploratory_value_alone():
    from bothrow.acquisition.ucb import LatentUCB

    ctrl = _two_ways_controller("gp:objective=fastest-above")
    X = torch.as_tensor(wide_space().joint_unit([[0.0], [0.1]], [[0.1, 0.2, 0.06]] * 2))
    ucb = LatentUCB(ctrl.model, 1.0)
    values = [
        ObjectiveValue(ucb, "latent", obj, ctrl.model.cycle)(X[:, None, :])
        for obj in (FastestAbove(0.9), FastestAbove(0.9, quantile=0.1))
    ]
    torch.testing.assert_close(values[0], values[1])


def test_credible_bound_needs_a_model_with_a_band():
    ctrl = _two_ways_controller("paper:objective=fastest-above,quantile=0.1")
    with pytest.raises(InvalidInput, match="quantile=0.1 needs a model with a credible band"):
        ctrl.best(0.0)


def test_objective_value_wraps_a_latent_acquisition():
    ctrl = _two_ways_controller("gp:objective=throughput")
    from bothrow.acquisition.ucb import LatentUCB

    A = [[0.1, 0.2, 0.06], [0.1, 0.5, 0.06]]
    X = torch.as_tensor(wide_space().joint_unit([[0.0], [0.0]], A))
    ucb = LatentUCB(ctrl.model, 1.0)
    value = ObjectiveValue(ucb, "latent", Throughput(), ctrl.model.cycle)
    with torch.no_grad():
        mean, std = ctrl.model.latent(X)
        p = 0.5 * torch.erfc(-(mean + std) / 2**0.5)
        expected = p / ctrl.model.cycle.mean_time(X)
        torch.testing.assert_close(value(X[:, None, :]), expected)


@pytest.mark.parametrize(
    "spec",
    [
        "paper:objective=throughput",
        "gp-ts:objective=fastest-above",
        "gp-ei:objective=throughput",
        "gp-ei:objective=fastest-above,floor=0.9",
        "gp-bald:objective=throughput",
    ],
)
def test_every_preset_takes_an_objective_and_acts_in_bounds(spec):
    ctrl = _two_ways_controller(spec)
    for s in (-0.2, 0.0, 0.2):
        a = ctrl.act(s, rng=np.random.default_rng(2))
        assert wide_space().action.contains(a)
        assert wide_space().action.contains(ctrl.best(s, rng=np.random.default_rng(2)))


def test_without_cycle_times_an_objective_acts_as_success():
    space = wide_space()
    ctrl = Controller.preset("gp-greedy:objective=throughput", seed=0, space=space, refit_every=0)
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = space.action.sample(rng)
        ctrl.observe(0.0, a, Outcome(int(a[0] <= 0.3)))
    ctrl.refit()
    assert ctrl.model.cycle is None
    with pytest.raises(InvalidInput, match="no cycle-time model"):
        ctrl.cycle_time(0.0, [0.1, 0.2, 0.06])
    assert space.action.contains(ctrl.best(0.0))


def test_composite_acquisitions_pass_the_objective_to_their_parts():
    from bothrow.acquisition import EpsilonGreedyPolicy
    from bothrow.acquisition.thompson import ThompsonOrGreedy

    obj = Throughput()
    eps, tog = EpsilonGreedyPolicy(0.1), ThompsonOrGreedy(0.5)
    for acq in (eps, tog):
        acq.set_objective(obj)
    assert eps.inner.objective is obj and eps.scale == eps.inner.scale == "probability"
    assert tog.thompson.objective is obj and tog.greedy.objective is obj
