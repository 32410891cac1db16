from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import Tensor

from bothrow import Controller
from bothrow.acquisition import IDSPolicy, InformationRatio
from bothrow.errors import InvalidInput
from bothrow.models import GPClassifier
from bothrow.models.base import normal_cdf
from bothrow.objectives import Throughput

T64 = torch.float64


class TwoWorlds:
    """``K`` draws ``f_k = mu + sd z_k`` of the fixed posterior with chosen ``z`` (``d_a = 1``).

    ``mu = 2 - 20 (a - 0.5)^2`` at ``s = 0.5``, ``sd = 0.2 + a``: draw ``k`` peaks at
    ``a = 0.5 + z_k / 40``.
    """

    name = "two-worlds"
    dim = 2

    def __init__(self, z: list[float]) -> None:
        self.z = torch.tensor(z, dtype=T64)

    def latent(self, X: Tensor) -> tuple[Tensor, Tensor]:
        s, a = X[..., 0], X[..., 1]
        return 2.0 - 20.0 * (a - 0.3 - 0.4 * s) ** 2, 0.2 + a

    def sample_paths(self, generator, n, num_features=512):
        assert n == len(self.z)

        def paths(X: Tensor, which: Tensor | None = None) -> Tensor:
            mu, sd = self.latent(X)
            if which is None:
                return mu.unsqueeze(-1) + sd.unsqueeze(-1) * self.z
            return mu + sd * self.z[which]

        return paths


def test_information_ratio_by_hand():
    model = TwoWorlds([-1.0, 1.0])
    paths = model.sample_paths(None, 2)
    contexts = torch.tensor([[0.5]], dtype=T64)
    best = torch.tensor([[0.999, 0.9999]], dtype=T64)
    acqf = InformationRatio(
        model, paths, contexts, best, torch.zeros(1, 2, 1, dtype=T64), info="variance"
    )
    X = torch.tensor([[[0.5, 0.45]]], dtype=T64)
    # f = 2 - 20 * 0.05^2 = 1.95 -/+ 0.65 for the two draws.
    p = normal_cdf(torch.tensor([1.95 - 0.65, 1.95 + 0.65], dtype=T64))
    regret = float((best[0] - p).mean())
    spread = float(p.std(correction=0))
    assert float(acqf(X)) == pytest.approx(-regret / spread, rel=1e-6)


def test_agreeing_draws_throw_their_common_best():
    acq = IDSPolicy(draws=2, num_restarts=4, raw_samples=64)
    a = acq.choose(
        TwoWorlds([0.0, 0.0]), torch.tensor([0.5], dtype=T64), 1, np.random.default_rng(0)
    )
    assert float(a) == pytest.approx(0.5, abs=2e-3)


def test_disagreeing_draws_throw_between_their_bests_not_at_one():
    # The draws peak at 0.475 and 0.525; a throw between them risks least for what it tells.
    acq = IDSPolicy(draws=2, num_restarts=4, raw_samples=64)
    picks = [
        float(acq.choose(TwoWorlds([-1.0, 1.0]), torch.tensor([0.5]), 1, np.random.default_rng(i)))
        for i in range(3)
    ]
    # (It sits nearer the draw with more to lose: at 0.478 here.)
    assert all(0.476 < p < 0.524 for p in picks)


def test_ids_refuses_other_objectives_few_draws_and_models_without_draws(fixed_model):
    with pytest.raises(InvalidInput, match="draws=1"):
        IDSPolicy(draws=1)
    with pytest.raises(InvalidInput, match="throughput"):
        IDSPolicy().set_objective(Throughput())
    with pytest.raises(InvalidInput, match="draws posterior functions"):
        IDSPolicy().function(fixed_model, torch.zeros(1, 1), np.random.default_rng(0))


def _fitted_gp() -> GPClassifier:
    gen = torch.Generator().manual_seed(0)
    X = torch.rand(40, 3, dtype=T64, generator=gen)
    y = (X[:, 1] + 0.3 * X[:, 0] > 0.6).to(T64)
    return GPClassifier(3, max_inducing=32).fitted(X, y)


def test_batched_paths_agree_with_each_draw_and_with_one_path():
    from bothrow.models.physics import PhysicsGP
    from bothrow.space import paper_space

    X = torch.rand(30, 4, dtype=T64, generator=torch.Generator().manual_seed(1))
    for model, Xm in ((_fitted_gp(), X[:, :3]), (PhysicsGP(paper_space()), X)):
        paths = model.sample_paths(torch.Generator().manual_seed(5), 4, 64)
        every = paths(Xm)
        assert every.shape == (30, 4)
        which = torch.arange(30) % 4
        torch.testing.assert_close(paths(Xm, which), every[torch.arange(30), which])
        one = model.sample_path(torch.Generator().manual_seed(5), 64)(Xm)
        again = model.sample_paths(torch.Generator().manual_seed(5), 1, 64)(Xm)[:, 0]
        torch.testing.assert_close(one, again)
        assert not torch.allclose(every[:, 0], every[:, 1])


def test_ids_is_a_physics_preset_policy_and_throws_inside_the_box():
    ctrl = Controller.preset("gp-phys:policy=ids,draws=4", seed=0)
    assert isinstance(ctrl.acquisition, IDSPolicy)
    assert ctrl.acquisition.draws == 4 and ctrl.acquisition.maxiter == 0
    a1 = ctrl.act(0.05, rng=np.random.default_rng(3))
    a2 = ctrl.act(0.05, rng=np.random.default_rng(3))
    np.testing.assert_array_equal(a1, a2)
    assert ctrl.space.action.contains(a1)


class SidedWorlds(TwoWorlds):
    """:class:`TwoWorlds` whose draws also say which share of their misses land short."""

    def __init__(self, z: list[float], share: list[float]) -> None:
        super().__init__(z)
        self.share = torch.tensor(share, dtype=T64)

    def sample_paths(self, generator, n, num_features=512):
        paths = super().sample_paths(generator, n, num_features)

        def classes(X: Tensor) -> tuple[Tensor, Tensor]:
            f = paths(X)
            return f, self.share.expand_as(f)

        paths.classes = classes
        return paths


def test_side_information_by_hand():
    model = SidedWorlds([-1.0, 1.0], [0.9, 0.2])
    paths = model.sample_paths(None, 2)
    contexts = torch.tensor([[0.5]], dtype=T64)
    best = torch.tensor([[0.999, 0.9999]], dtype=T64)
    acqf = InformationRatio(
        model, paths, contexts, best, torch.zeros(1, 2, 1, dtype=T64), True, "variance"
    )
    X = torch.tensor([[[0.5, 0.45]]], dtype=T64)
    p = normal_cdf(torch.tensor([1.95 - 0.65, 1.95 + 0.65], dtype=T64))
    short = (1 - p) * torch.tensor([0.9, 0.2], dtype=T64)
    long = 1 - p - short
    info = 0.5 * sum(float(c.var(correction=0)) for c in (p, short, long))
    regret = float((best[0] - p).mean())
    assert float(acqf(X)) == pytest.approx(-regret / info**0.5, rel=1e-6)
    # Misses that land on the same side under both draws tell nothing more than hit or miss.
    same = SidedWorlds([-1.0, 1.0], [1.0, 1.0])
    plain = InformationRatio(model, paths, contexts, best, torch.zeros(1, 2, 1, dtype=T64))
    sided = InformationRatio(
        same, same.sample_paths(None, 2), contexts, best, torch.zeros(1, 2, 1, dtype=T64), True
    )
    assert float(sided(X)) == pytest.approx(float(plain(X)), rel=1e-9)


def test_draws_that_agree_on_success_but_not_on_the_side_are_informative_with_sides():
    model = SidedWorlds([0.5, 0.5], [1.0, 0.0])
    contexts = torch.tensor([[0.5]], dtype=T64)
    best = torch.tensor([[0.999, 0.999]], dtype=T64)
    X = torch.tensor([[[0.5, 0.45]]], dtype=T64)
    args = (model, model.sample_paths(None, 2), contexts, best, torch.zeros(1, 2, 1, dtype=T64))
    # Without sides the two draws are one hypothesis (no information: a huge ratio) ...
    assert float(InformationRatio(*args)(X)) < -1e3
    # ... with sides a miss would say which draw holds (short under one, long under the other).
    assert float(InformationRatio(*args, sides=True)(X)) > -10.0


def test_side_information_needs_paths_that_say_where_a_miss_lands_and_a_yes_or_no():
    model = TwoWorlds([-1.0, 1.0])
    args = (model, model.sample_paths(None, 2), torch.zeros(1, 1, dtype=T64))
    with pytest.raises(InvalidInput, match="where a miss lands"):
        InformationRatio(*args, torch.ones(1, 2), torch.zeros(1, 2, 1), sides=True)
    with pytest.raises(InvalidInput, match="side_info='maybe'"):
        IDSPolicy(side_info="maybe")
    assert IDSPolicy(side_info="false").side_info is False
    assert IDSPolicy(side_info=0).side_info is False and IDSPolicy().side_info is True


def test_physics_paths_classes_match_the_paths_and_the_cells_miss_sides():
    from bothrow.models.physics import PhysicsGP
    from bothrow.space import paper_space

    model = PhysicsGP(paper_space(), sides=True)
    X = torch.rand(30, 4, dtype=T64, generator=torch.Generator().manual_seed(2))
    paths = model.sample_paths(torch.Generator().manual_seed(5), 4, 64)
    f, share = paths.classes(X)
    torch.testing.assert_close(f, paths(X))
    assert share.shape == (30, 4) and bool(((share >= 0) & (share <= 1)).all())
    # The share is each drawn cell's P(short) / P(miss): the least delayed, lowest, nearest
    # throw falls short of the bucket under every cell; the farthest reach misses long under some.
    low = torch.tensor([[0.5, 0.0, 0.0, 0.0]], dtype=T64)
    far = torch.tensor([[0.5, 0.0, 1.0, 1.0]], dtype=T64)
    assert bool((paths.classes(low)[1] > 0.99).all())
    assert bool((paths.classes(far)[1] < 0.01).any())


def test_single_precision_paths_are_the_double_precision_paths_to_a_ten_thousandth():
    from bothrow.models.physics import PhysicsGP
    from bothrow.space import paper_space

    X = torch.rand(40, 4, dtype=T64, generator=torch.Generator().manual_seed(1))
    for model, Xm in ((_fitted_gp(), X[:, :3]), (PhysicsGP(paper_space()), X)):
        double = model.sample_paths(torch.Generator().manual_seed(5), 4, 256)
        single = model.sample_paths(torch.Generator().manual_seed(5), 4, 256, torch.float32)
        which = torch.arange(40) % 4
        for a, b in ((double(Xm), single(Xm)), (double(Xm, which), single(Xm, which))):
            assert b.dtype == T64
            assert float((a - b).abs().max()) < 3e-4
            assert not torch.equal(a, b)


def test_the_searches_starts_are_options_and_fewer_still_find_the_best():
    with pytest.raises(InvalidInput, match="draw_restarts=0"):
        IDSPolicy(draw_restarts=0)
    with pytest.raises(InvalidInput, match="ratio_restarts=-1"):
        IDSPolicy(ratio_restarts=-1)
    with pytest.raises(InvalidInput, match="ratio_restarts=1.5"):
        IDSPolicy(ratio_restarts=1.5)
    with pytest.raises(InvalidInput, match="precision='half'"):
        IDSPolicy(precision="half")
    default = IDSPolicy(num_restarts=6)
    assert (default.draw_restarts, default.ratio_restarts, default.precision) == (2, 0, "single")
    assert IDSPolicy(num_restarts=1).draw_restarts == 1
    few = IDSPolicy(draws=2, num_restarts=4, raw_samples=64, draw_restarts=1, ratio_restarts=0)
    s = torch.tensor([0.5], dtype=T64)
    a = few.choose(TwoWorlds([0.0, 0.0]), s, 1, np.random.default_rng(0))
    assert float(a) == pytest.approx(0.5, abs=2e-3)
    picks = [
        float(few.choose(TwoWorlds([-1.0, 1.0]), s, 1, np.random.default_rng(i))) for i in range(3)
    ]
    assert all(0.476 < p < 0.524 for p in picks)


def test_the_earlier_search_is_an_option_and_differs_from_the_default():
    spec = "gp-phys:precision=double,draw_restarts=4,ratio_restarts=2"
    ctrl, fast = Controller.preset(spec, seed=0), Controller.preset("gp-phys", seed=0)
    assert isinstance(ctrl.acquisition, IDSPolicy)
    assert ctrl.acquisition.precision == "double" and ctrl.acquisition.ratio_restarts == 2
    a1 = ctrl.act(0.05, rng=np.random.default_rng(3))
    np.testing.assert_array_equal(a1, ctrl.act(0.05, rng=np.random.default_rng(3)))
    assert ctrl.space.action.contains(a1)
    a2 = fast.act(0.05, rng=np.random.default_rng(3))
    assert fast.space.action.contains(a2) and not np.array_equal(a1, a2)


def test_without_the_ratios_search_a_draws_best_throw_is_thrown_as_it_is():
    with pytest.raises(InvalidInput, match="ratio_search='maybe'"):
        IDSPolicy(ratio_search="maybe")
    bare = IDSPolicy(draws=2, num_restarts=4, raw_samples=64, ratio_search=False)
    assert Controller.preset("gp-phys:ratio_search=false", seed=0).acquisition.ratio_search is False
    s = torch.tensor([0.5], dtype=T64)
    assert float(bare.choose(TwoWorlds([0.0, 0.0]), s, 1, np.random.default_rng(0))) == (
        pytest.approx(0.5, abs=2e-3)
    )
    # Disagreeing draws (best throws 0.475 and 0.525): one of the two, not a throw between.
    for i in range(3):
        p = float(bare.choose(TwoWorlds([-1.0, 1.0]), s, 1, np.random.default_rng(i)))
        assert min(abs(p - 0.475), abs(p - 0.525)) < 2e-3


def test_without_the_ratios_search_a_seed_of_lesser_ratio_is_thrown():
    bare = IDSPolicy(draws=2, num_restarts=4, raw_samples=64, ratio_search=False)
    s = torch.tensor([[0.5]], dtype=T64)
    seed = torch.tensor([[[0.478]]], dtype=T64)  # between the draws' bests: the least ratio
    a = bare.choose_many(TwoWorlds([-1.0, 1.0]), s, 1, np.random.default_rng(0), seeds=seed)
    assert float(a[0, 0]) == 0.478
    far = torch.tensor([[[0.9]]], dtype=T64)  # a throw both draws expect to miss
    a = bare.choose_many(TwoWorlds([-1.0, 1.0]), s, 1, np.random.default_rng(0), seeds=far)
    assert min(abs(float(a[0, 0]) - 0.475), abs(float(a[0, 0]) - 0.525)) < 2e-3


def _nats(p: np.ndarray) -> np.ndarray:
    """Entropy (nats) of class probabilities, elementwise, by hand."""
    return np.where(p > 0, -p * np.log(np.where(p > 0, p, 1.0)), 0.0)


def test_entropy_information_by_hand_binary_and_with_sides():
    contexts = torch.tensor([[0.5]], dtype=T64)
    best = torch.tensor([[0.999, 0.9999]], dtype=T64)
    optima = torch.zeros(1, 2, 1, dtype=T64)
    X = torch.tensor([[[0.5, 0.45]]], dtype=T64)
    p = normal_cdf(torch.tensor([1.95 - 0.65, 1.95 + 0.65], dtype=T64)).numpy()
    regret = float((best[0].numpy() - p).mean())
    # Binary: I = h(mean p) - mean h(p_k), halved.
    mi = sum(_nats(q.mean()) - _nats(q).mean() for q in (p, 1 - p))
    model = TwoWorlds([-1.0, 1.0])
    acqf = InformationRatio(
        model, model.sample_paths(None, 2), contexts, best, optima, info="entropy"
    )
    assert float(acqf(X)) == pytest.approx(-regret / (0.5 * mi) ** 0.5, rel=1e-6)
    # Three classes: in, short, long.
    share = np.array([0.9, 0.2])
    short = (1 - p) * share
    classes = (p, short, 1 - p - short)
    mi3 = sum(_nats(q.mean()) - _nats(q).mean() for q in classes)
    sided = SidedWorlds([-1.0, 1.0], list(share))
    acqf = InformationRatio(
        sided, sided.sample_paths(None, 2), contexts, best, optima, True, "entropy"
    )
    assert float(acqf(X)) == pytest.approx(-regret / (0.5 * mi3) ** 0.5, rel=1e-6)
    assert mi3 > mi  # a miss's side tells more


def test_entropy_information_weighs_throws_the_draws_agree_are_near_sure():
    # Two pairs of draws with the same spread of p: near one half and near one.
    contexts = torch.tensor([[0.5]], dtype=T64)
    X = torch.tensor([[[0.5, 0.45]]], dtype=T64)
    optima = torch.zeros(1, 2, 1, dtype=T64)

    class Fixed(TwoWorlds):
        def __init__(self, p: list[float]) -> None:
            super().__init__([0.0, 0.0])
            self.f = torch.special.ndtri(torch.tensor(p, dtype=T64))

        def sample_paths(self, generator, n, num_features=512):
            return lambda X, which=None: self.f.expand(*X.shape[:-1], 2)

    def info(p: list[float], form: str) -> float:
        model = Fixed(p)
        best = torch.tensor([[1.0, 1.0]], dtype=T64)
        regret = float((1.0 - torch.tensor(p, dtype=T64)).mean())
        acqf = InformationRatio(
            model, model.sample_paths(None, 2), contexts, best, optima, info=form
        )
        return (regret / -float(acqf(X))) ** 2

    middle, sure = [0.49, 0.51], [0.97, 0.99]
    assert info(middle, "variance") == pytest.approx(info(sure, "variance"), rel=1e-6)
    assert info(middle, "entropy") == pytest.approx(info(middle, "variance"), rel=0.01)
    assert info(sure, "entropy") > 10.0 * info(sure, "variance")


def test_the_information_form_is_an_option_named_in_its_error():
    assert IDSPolicy().info == "entropy" and IDSPolicy(info="variance").info == "variance"
    with pytest.raises(InvalidInput, match="info='bits'"):
        IDSPolicy(info="bits")
    model = TwoWorlds([-1.0, 1.0])
    with pytest.raises(InvalidInput, match="info='bits'"):
        InformationRatio(
            model,
            model.sample_paths(None, 2),
            torch.zeros(1, 1, dtype=T64),
            torch.ones(1, 2),
            torch.zeros(1, 2, 1),
            info="bits",
        )
    assert Controller.preset("gp-phys", seed=0).acquisition.info == "entropy"
    ctrl = Controller.preset("gp-phys:info=variance", seed=0)
    assert ctrl.acquisition.info == "variance"
