import dataclasses
import logging
import math

import numpy as np
import pytest
import torch
from scipy.stats import norm

from bothrow import Controller, InvalidInput, Outcome, paper_space
from bothrow.models.physics import LandingPosterior, PhysicsGP
from bothrow.physics import landing, paper_cell

T64 = torch.float64
THETA = torch.tensor([[0.26, 0.41, 0.085, 0.012, 3.8, 42.0]], dtype=T64)


def _joint(space, S, A):
    return torch.as_tensor(space.joint_unit(np.asarray(S).reshape(-1, 1), np.asarray(A)))


def _reference(desc, S, A, theta, nodes=4001):
    """P(short), P(long) by brute force: a fine uniform grid of delays, Gaussian scatter."""
    near, far, lat, spread, v, a = theta[0].tolist()
    delays = np.linspace(lat - spread / 2, lat + spread / 2, nodes)
    x = landing(
        desc,
        *(torch.as_tensor(c)[:, None] for c in (S, A[:, 0], A[:, 1], A[:, 2])),
        torch.as_tensor(delays)[None, :],
        torch.tensor(v, dtype=T64),
        torch.tensor(a, dtype=T64),
    ).numpy()
    sd = desc.landing_noise
    short = norm.cdf((near + desc.object_radius - x) / sd).mean(-1)
    long = norm.cdf((x - far + desc.object_radius) / sd).mean(-1)
    return short, long


@pytest.mark.parametrize("nodes", [2, 16])
def test_class_probabilities_against_brute_force(nodes):
    space = paper_space()
    desc = paper_cell()
    post = LandingPosterior(desc, space, delay_nodes=nodes)
    rng = np.random.default_rng(0)
    S = rng.uniform(-0.2, 0.2, 300)
    A = space.action.sample(rng, 300)
    short, long = post.class_probabilities(_joint(space, S, A), THETA)
    ref_s, ref_l = _reference(desc, S, A, THETA)
    # Two segments miss the kink where the move ends inside the release window (rare).
    tol = 0.1 if nodes == 2 else 2e-3
    np.testing.assert_allclose(short[:, 0].numpy(), ref_s, atol=tol)
    np.testing.assert_allclose(long[:, 0].numpy(), ref_l, atol=tol)
    assert float(np.mean(np.abs(short[:, 0].numpy() - ref_s))) < tol / 20


def test_antiderivative_of_the_normal_cdf_holds_in_the_far_tails():
    # G(u) = u Phi(u) + phi(u): G(u) -> 0 below, G(u) - u -> 0 above, G' = Phi everywhere.
    from bothrow.models.physics import _antiderivative_cdf, _tail_cdf

    u = torch.tensor([-1e4, -200.0, -40.0, -13.0, -5.0, 0.0, 2.5, 11.0, 40.0, 1e4], dtype=T64)
    exact = u.numpy() * norm.cdf(u.numpy()) + norm.pdf(u.numpy())
    for dtype, rtol in ((torch.float32, 1e-5), (T64, 1e-12)):
        g = _antiderivative_cdf(u.to(dtype)).double().numpy()
        np.testing.assert_allclose(g, exact, rtol=rtol, atol=1e-30)
        np.testing.assert_allclose(_tail_cdf(u.to(dtype)).double().numpy(), norm.cdf(u), atol=1e-30)
    # Far from both walls a miss is certain and its side too (up to float32's rounding of u).
    space = paper_space()
    post = LandingPosterior(paper_cell(), space)
    far = THETA.clone()
    far[0, :2] = torch.tensor([5.0, 6.0])  # the bucket far beyond any throw: every throw short
    A = space.action.sample(np.random.default_rng(1), 50)
    short, long = post.class_probabilities(_joint(space, np.zeros(50), A), far)
    assert torch.all(short > 0.999) and torch.all(long < 1e-4)


def test_ordinal_likelihood_by_hand():
    # One throw, spread 0: the landing x is one number; P(short) = Phi((near + r - x) / sd).
    space = paper_space()
    desc = dataclasses.replace(paper_cell(), outlier_rate=0.1)
    theta = THETA.clone()
    theta[0, 3] = 0.0
    S, A = np.array([0.05]), np.array([[0.08, 0.07, 0.06]])
    X = _joint(space, S, A)
    x = float(
        landing(
            desc,
            *(torch.tensor(v, dtype=T64) for v in (0.05, 0.08, 0.07, 0.06)),
            theta[0, 2],
            theta[0, 4],
            theta[0, 5],
        )
    )
    sd, r = desc.landing_noise, desc.object_radius
    p_short = norm.cdf((0.26 + r - x) / sd)
    p_long = norm.cdf((x - 0.41 + r) / sd)
    p_in = 1 - p_short - p_long
    eps = 0.1
    for sides, y, side, expected in [
        (True, 1.0, 0.0, (1 - eps) * p_in + eps / 3),
        (True, 0.0, -1.0, (1 - eps) * p_short + eps / 3),
        (True, 0.0, 1.0, (1 - eps) * p_long + eps / 3),
        (True, 0.0, 0.0, (1 - eps) * (p_short + p_long) + 2 * eps / 3),
        (False, 1.0, 0.0, (1 - eps) * p_in + eps / 2),
        (False, 0.0, 0.0, (1 - eps) * (p_short + p_long) + eps / 2),
    ]:
        post = LandingPosterior(desc, space, sides=sides)
        ll = post._outcome_loglik(X, torch.tensor([y], dtype=T64), torch.tensor([side]), theta)
        assert float(ll[0, 0]) == pytest.approx(math.log(expected), rel=1e-6, abs=1e-9)


def _own_family_data(n, seed, sides):
    from sims.projectile import ProjectileCell, ProjectileConfig

    desc = paper_cell()
    config = ProjectileConfig.drawn(desc, np.random.default_rng([seed, 3]))
    cell = ProjectileCell(seed=seed, config=config)
    rng = np.random.default_rng(seed)
    space = cell.space
    S = space.context.sample(rng, n)[:, 0]
    A = space.action.sample(rng, n)
    out = [cell.throw(s, a) for s, a in zip(S, A, strict=True)]
    y = torch.tensor([float(o.code) for o in out], dtype=T64)
    side = torch.tensor([float(o.side) if sides else 0.0 for o in out], dtype=T64)
    m = config.move
    truth = {
        "bucket_near": config.bucket_near,
        "bucket_far": config.bucket_far,
        "release_latency": 0.5 * (m.delay_low + m.delay_high),
    }
    return _joint(space, S, A), y, side, truth


@pytest.mark.parametrize(("sides", "n"), [(True, 60), (False, 150)])
def test_theta_is_recovered_on_a_cell_of_the_models_family(sides, n):
    X, y, side, truth = _own_family_data(n, seed=4, sides=sides)
    post = LandingPosterior(paper_cell(), paper_space(), sides=sides, seed=0)
    rng = np.random.default_rng(0)
    for k in range(10, n + 1, 10):  # sequential updates, as the controller refits
        post = post.updated(X[:k], y[:k], side[:k], rng)
    est = post.summary()
    assert est["bucket_near"][0] == pytest.approx(truth["bucket_near"], abs=0.012)
    assert est["bucket_far"][0] == pytest.approx(truth["bucket_far"], abs=0.012)
    assert est["release_latency"][0] == pytest.approx(truth["release_latency"], abs=0.008)
    prior_sd = 0.1 / math.sqrt(12)
    assert est["bucket_near"][1] < prior_sd / 2


def test_updates_are_exact_whether_incremental_or_not():
    X, y, side, _ = _own_family_data(20, seed=1, sides=True)
    post = LandingPosterior(paper_cell(), paper_space(), sides=True, moves=0, seed=0)
    rng = np.random.default_rng(0)
    a = post.updated(X[:10], y[:10], side[:10], rng)
    # Incremental from 10 to 20 throws, and a refit on data that do not extend the old.
    b = a.updated(X, y, side, rng)
    c = post.updated(X, y, side, rng)
    if not (b.info["resampled"] or c.info["resampled"] or a.info["resampled"]):
        torch.testing.assert_close(b.loglik, c.loglik)
        torch.testing.assert_close(b.logw, c.logw)
    # The old posterior is unchanged (models are immutable).
    assert a._data[0].shape[0] == 10


def test_a_sliding_window_is_scored_as_the_window_itself(monkeypatch):
    from bothrow.models.physics import _dropped_rows

    X, y, side, _ = _own_family_data(60, seed=5, sides=True)
    post = LandingPosterior(paper_cell(), paper_space(), sides=True, moves=0, seed=0)
    rng = np.random.default_rng(0)
    post = post.updated(X[:30], y[:30], side[:30], rng)
    scored: list[int] = []
    score = LandingPosterior.loglik_of

    def counted(self, U, X, y, side):
        scored.append(int(X.shape[0]))
        return score(self, U, X, y, side)

    monkeypatch.setattr(LandingPosterior, "loglik_of", counted)
    # The window of 30 slides by 1, by 5 (a backlog), then by 1 again: the oldest rows out,
    # new ones in. Only those are scored, and every particle's log likelihood is that of the
    # window it has seen.
    for lo, rows in ((1, 2), (6, 10), (7, 2)):
        scored.clear()
        post = post.updated(X[lo : lo + 30], y[lo : lo + 30], side[lo : lo + 30], rng)
        assert sum(scored) == rows
        full = score(post, post.U, X[lo : lo + 30], y[lo : lo + 30], side[lo : lo + 30])
        torch.testing.assert_close(post.loglik, full, rtol=1e-9, atol=1e-7)
    old = (X[:30], y[:30], side[:30])
    assert _dropped_rows(old, (X[:40], y[:40], side[:40])) == 0  # extended
    assert _dropped_rows(old, (X[3:33], y[3:33], side[3:33])) == 3  # slid by 3
    assert _dropped_rows(old, (X[20:50], y[20:50], side[20:50])) is None  # most of it gone
    flipped = y[3:33].clone()
    flipped[0] = 1.0 - flipped[0]
    assert _dropped_rows(old, (X[3:33], flipped, side[3:33])) is None  # an outcome changed
    assert _dropped_rows(old, (X[40:60], y[40:60], side[40:60])) is None  # other throws


def _throws_of(config, n, seed):
    from sims.projectile import ProjectileCell

    cell = ProjectileCell(seed=seed, config=config)
    rng = np.random.default_rng(seed)
    S = cell.space.context.sample(rng, n)[:, 0]
    A = cell.space.action.sample(rng, n)
    out = [cell.throw(s, a) for s, a in zip(S, A, strict=True)]
    y = torch.tensor([float(o.code) for o in out], dtype=T64)
    side = torch.tensor([float(o.side) for o in out], dtype=T64)
    return _joint(cell.space, S, A), y, side


def test_a_refreshed_account_relearns_what_changed_and_keeps_the_rest():
    from dataclasses import replace

    from sims.projectile import ProjectileConfig

    config = ProjectileConfig.drawn(paper_cell(), np.random.default_rng([4, 3]))
    m = config.move
    later = replace(
        config, move=replace(m, delay_low=m.delay_low + 0.02, delay_high=m.delay_high + 0.02)
    )
    rng = np.random.default_rng(0)
    old = LandingPosterior(paper_cell(), paper_space(), sides=True, seed=0)
    X, y, side = _throws_of(config, 100, seed=1)
    for k in range(10, 101, 10):
        old = old.updated(X[:k], y[:k], side[:k], rng)
    Xn, yn, sn = _throws_of(later, 25, seed=2)
    refreshed = old.refreshed(np.random.default_rng(1))
    # Half the unknowns of a particle are kept (one group of three redrawn, or all: 1/2 on
    # average), and those the moves never change.
    assert 0.3 < float(refreshed._frozen.double().mean()) < 0.7
    start_U, start_frozen = refreshed.U.clone(), refreshed._frozen.clone()
    fresh = old.fresh()
    for k in (5, 10, 15, 20, 25):
        refreshed = refreshed.updated(Xn[:k], yn[:k], sn[:k], rng)
        fresh = fresh.updated(Xn[:k], yn[:k], sn[:k], rng)
    assert refreshed.info["resampled"] or any(p.info.get("resampled") for p in (fresh,))
    for c in range(start_U.shape[1]):  # kept values are only ever copied, never moved
        now = set(refreshed.U[refreshed._frozen[:, c], c].tolist())
        assert now <= set(start_U[start_frozen[:, c], c].tolist())
    a, b = refreshed.summary(), fresh.summary()
    latency = 0.5 * (later.move.delay_low + later.move.delay_high)
    # The new latency is found; the bucket, which did not move, is known about as well as
    # before the change, better than by a fresh account of the 25 new throws.
    before = old.summary()
    assert a["release_latency"][0] == pytest.approx(latency, abs=0.008)
    for wall in ("bucket_near", "bucket_far"):
        assert a[wall][0] == pytest.approx(getattr(config, wall), abs=0.012)
        assert a[wall][1] < b[wall][1] and a[wall][1] < 1.5 * before[wall][1]
    with pytest.raises(InvalidInput, match="not one of the unknowns"):
        old.refreshed(rng, groups=(("bucket",),))


def test_evidence_is_the_marginal_likelihood_under_the_prior_particles():
    X, y, side, _ = _own_family_data(12, seed=2, sides=True)
    post = LandingPosterior(paper_cell(), paper_space(), sides=True, particles=256, seed=0)
    rng = np.random.default_rng(0)
    assert post.log_evidence == 0.0
    # From the prior's (Sobol) particles in one update: the mean of their likelihoods.
    direct = float(torch.logsumexp(post.loglik_of(post.U, X, y, side), 0)) - math.log(256)
    once = post.updated(X, y, side, rng)
    assert once.log_evidence == pytest.approx(direct, rel=1e-9)
    # Step by step: the product of the increments, exact while nothing is resampled, and an
    # unbiased estimate after resampling.
    steps = post
    for k in (4, 8, 12):
        steps = steps.updated(X[:k], y[:k], side[:k], rng)
    assert steps.log_evidence == pytest.approx(direct, abs=0.5)
    # Data that do not extend the old ones are scored by the ratio of evidences: the same
    # outcomes in another order have the same evidence.
    shuffled = once.updated(X.flip(0), y.flip(0), side.flip(0), rng)
    assert shuffled.log_evidence == pytest.approx(direct, rel=1e-9)


def test_doubted_priors_hold_no_bucket_narrower_than_the_object():
    X, y, side, _ = _own_family_data(40, seed=3, sides=True)
    post = LandingPosterior(paper_cell(), paper_space(), sides=True, seed=0, doubted=True)
    ok = post.feasible(post.U)
    assert 0 < int(ok.sum()) < post.n_particles  # the widened walls can cross
    assert bool(torch.isinf(post.logw[~ok]).all()) and bool(torch.isfinite(post.logw[ok]).all())
    assert torch.exp(post.logw).sum().item() == pytest.approx(1.0)
    th = post._theta_pred
    assert bool((th[:, 1] - th[:, 0] > 2 * paper_cell().object_radius).all())
    rng = np.random.default_rng(0)
    moved = []
    for k in (10, 20, 30, 40):
        post = post.updated(X[:k], y[:k], side[:k], rng)
        moved.append(post.info["resampled"])
    assert any(moved)  # the particles were resampled and moved, and stayed cells
    alive = torch.isfinite(post.logw)
    assert bool(post.feasible(post.U)[alive].all())
    stated = LandingPosterior(paper_cell(), paper_space(), seed=0)
    assert bool(stated.feasible(stated.U).all())


@pytest.mark.parametrize(("latency", "doubted"), [((0.140, 0.150), True), (None, False)])
def test_doubted_ranges_take_over_only_when_the_outcomes_favour_them(latency, doubted, caplog):
    # A cell of the model's own family whose release latency (140-150 ms) is beyond the stated
    # range (40-120 ms): the doubted account explains it and wins; a cell drawn from the
    # stated ranges keeps them.
    from sims.projectile import ProjectileCell, ProjectileConfig

    config = ProjectileConfig.drawn(
        paper_cell(), np.random.default_rng([5, 3]), release_latency=latency
    )
    cell = ProjectileCell(seed=5, config=config)
    ctrl = Controller.preset(
        "gp-phys", seed=0, refit_every=1, particles=128, residual=False, policy="ts"
    )
    model = ctrl.model
    assert not model.doubted and model.log_doubt_odds == pytest.approx(math.log(0.05 / 0.95))
    rng = np.random.default_rng(0)
    for _ in range(40):  # a learning run: the throws go where the model expects success
        s = float(cell.space.context.sample(rng)[0])
        a = ctrl.act(s)
        ctrl.observe(s, a, cell.throw(s, a))
    model = ctrl.model
    X, y = ctrl.training_data()
    assert model.doubted is doubted
    assert (model.landing_posterior is model.doubt_posterior) is doubted
    assert model.fit_info["doubted"] is doubted
    if doubted:
        assert "doubted" in repr(model)
        # The operator is told, once, which unknowns lie beyond the file's ranges.
        beyond = model.beyond_ranges()
        assert beyond and all(not lo <= m <= hi for m, _, lo, hi in beyond.values())
        import bothrow.loop

        with caplog.at_level(logging.WARNING, logger="bothrow.loop"):
            bothrow.loop._report_ranges(None, model, 40)
            bothrow.loop._report_ranges(model, model, 41)  # already doubted: no repeat
        (record,) = caplog.records
        assert "after 40 throws" in record.getMessage()
        assert all(name in record.getMessage() for name in beyond)
        # The progress line says so while it lasts.
        stats = bothrow.loop.LoopStats(run_id=1, first_seq=1)
        assert "ranges doubted" not in stats.line()
        bothrow.loop._sync(stats, bothrow.loop.Refitter(ctrl, background=False))
        assert stats.ranges_doubted and "cell file's ranges doubted" in stats.line()
    else:
        assert model.beyond_ranges() == {}
    # The odds are the evidences' ratio at the prior odds of 1 : 19.
    bf = model.doubt_posterior.log_evidence - model.cell_posterior.log_evidence
    assert model.log_doubt_odds == pytest.approx(bf - math.log(19.0))
    # Trusting the ranges as stated keeps one account.
    plain = PhysicsGP(paper_space(), particles=128, residual=False, doubt=False, seed=0)
    assert plain.doubt_posterior is None and not plain.doubted
    assert math.isnan(plain.log_doubt_odds)
    assert not plain.fitted(X[:20], y[:20]).doubted


def test_physics_gp_predicts_before_any_throw_and_stays_in_bounds():
    ctrl = Controller.preset("gp-phys", seed=0)
    assert ctrl.model.is_fitted
    a = ctrl.act(0.1)
    assert ctrl.space.action.contains(a)
    p = ctrl.success_probability(0.1, ctrl.best(0.1))
    assert 0.0 < p < 1.0


def test_controller_passes_miss_sides_only_to_a_model_that_uses_them():
    ctrl = Controller.preset("gp-phys-sides", seed=0)
    ctrl.observe(0.0, [0.08, 0.07, 0.06], Outcome(0, "short"))
    ctrl.observe(0.1, [0.08, 0.07, 0.06], Outcome(0, "long"))
    ctrl.observe(0.1, [0.08, 0.05, 0.06], Outcome(1, "direct"))
    ctrl.observe(0.1, [0.08, 0.05, 0.06], Outcome(0, "rim-out"))
    assert ctrl.miss_sides().tolist() == [-1.0, 1.0, 0.0, 0.0]
    assert ctrl.model.cell_posterior._data[2].tolist() == [-1.0, 1.0, 0.0, 0.0]
    binary = Controller.preset("gp-phys", seed=0)
    binary.observe(0.0, [0.08, 0.07, 0.06], Outcome(0, "short"))
    assert binary.model.cell_posterior._data[2].tolist() == [0.0]


def test_fitted_leaves_the_old_model_alone_and_checks_sides():
    model = PhysicsGP(paper_space(), sides=True)
    X, y, side, _ = _own_family_data(8, seed=2, sides=True)
    before = model.cell_posterior.logw.clone()
    new = model.fitted(X, y, seed=0, side=side)
    torch.testing.assert_close(model.cell_posterior.logw, before)
    assert new is not model and new.cell_posterior is not model.cell_posterior
    with pytest.raises(InvalidInput, match="sides must be -1, 0 or 1"):
        model.fitted(X, y, side=torch.full_like(y, 2.0))
    with pytest.raises(InvalidInput, match="needs a context 's'"):
        from bothrow.space import ActionSpace, ContextSpace, Space

        PhysicsGP(Space(ContextSpace(("m",), (0,), (1,), ("kg",)), paper_space().action))
    del ActionSpace


def test_thompson_paths_draw_a_cell_and_are_deterministic():
    model = PhysicsGP(paper_space())
    X = torch.rand(50, 4, dtype=T64, generator=torch.Generator().manual_seed(0))
    f1 = model.sample_path(torch.Generator().manual_seed(3))(X)
    f2 = model.sample_path(torch.Generator().manual_seed(3))(X)
    f3 = model.sample_path(torch.Generator().manual_seed(4))(X)
    torch.testing.assert_close(f1, f2)
    assert not torch.allclose(f1, f3)
    assert bool(torch.isfinite(f1).all())


def test_preset_specs_carry_options_and_refuse_unknown_ones(tmp_path):
    ctrl = Controller.preset("gp-phys:policy=greedy,particles=64", seed=0)
    assert ctrl.acquisition.name == "greedy"
    assert ctrl.model.cell_posterior.n_particles == 64
    cell = tmp_path / "cell.toml"
    cell.write_text(
        (
            paper_cell.__globals__["Path"](paper_cell.__code__.co_filename).parent
            / "cells"
            / "paper.toml"
        )
        .read_text()
        .replace('name = "paper"', 'name = "line 3"')
    )
    assert Controller.preset(f"gp-phys-sides:cell={cell}").model.description.name == "line 3"
    with pytest.raises(InvalidInput, match="unknown option"):
        Controller.preset("gp-phys:bogus=1")
    with pytest.raises(InvalidInput, match="not KEY=VALUE"):
        Controller.preset("gp-phys:particles")


def test_derivative_free_search_finds_the_dense_optimum():
    from bothrow.acquisition.base import ProbabilityOfSuccess, optimize_actions

    model = PhysicsGP(paper_space())
    contexts = torch.linspace(0.05, 0.95, 12, dtype=T64).reshape(-1, 1)
    acqf = ProbabilityOfSuccess(model)
    A = optimize_actions(acqf, contexts, 3, np.random.default_rng(0), 4, 512, maxiter=0)
    g = torch.linspace(0, 1, 15, dtype=T64)
    grid = torch.stack(torch.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    with torch.no_grad():
        for c, a in zip(contexts, A, strict=True):
            dense = model.probability(torch.cat([c.expand(len(grid), 1), grid], 1)).max()
            found = model.probability(torch.cat([c, a]).reshape(1, -1))[0]
            assert float(found) >= float(dense) - 0.02


def test_mixed_policy_and_residual_scale_are_preset_options():
    ctrl = Controller.preset("gp-phys-sides:policy=ts-greedy,greedy_rate=0.25", seed=0)
    assert ctrl.acquisition.greedy_rate == 0.25
    assert ctrl.acquisition.maxiter == 0 and ctrl.acquisition.greedy.maxiter == 0
    narrow = Controller.preset("gp-phys:residual_scale=1", seed=0).model
    assert narrow.priors.outputscale == (2.0, 2.0)
    assert float(narrow.model.covar_module.outputscale.detach()) == pytest.approx(0.5)
    assert Controller.preset("gp-phys", seed=0).model.priors.outputscale == (2.0, 0.5)
    with pytest.raises(InvalidInput, match="unknown option"):
        Controller.preset("gp-phys:greedy_rate=0.3")
    with pytest.raises(InvalidInput, match="residual_scale=-1"):
        Controller.preset("gp-phys:residual_scale=-1")
    assert Controller.preset("gp-phys:doubt=0", seed=0).model.doubt_posterior is None
    assert Controller.preset("gp-phys", seed=0).model.doubt_posterior.doubted


def test_posterior_is_the_physics_plus_the_residual():
    model = PhysicsGP(paper_space())
    Q = torch.rand(5, 1, 4, generator=torch.Generator().manual_seed(0), dtype=T64)
    post = model.posterior(Q)
    mu, sd = model.latent(Q)
    assert torch.equal(post.mean.reshape(5, 1), mu)
    assert torch.equal(post.variance.clamp_min(1e-12).sqrt().reshape(5, 1), sd)
    # Before a fit the residual is its prior: the physics on the probit scale plus its constant.
    physics = torch.special.ndtri(
        model.cell_posterior.probability(Q.squeeze(-2)).clamp(1e-6, 1 - 1e-6)
    )
    constant = model.model.mean_module.constant.detach()
    torch.testing.assert_close(mu.squeeze(-1), physics + constant, atol=1e-9, rtol=0)


def test_restarted_learns_a_changed_cell_afresh_and_keeps_the_residuals_hyperparameters():
    X, y, side, _ = _own_family_data(60, seed=4, sides=True)
    old = PhysicsGP(paper_space(), sides=True, seed=2).fitted(X, y, seed=0, side=side)
    new = old.restarted()
    prior = PhysicsGP(paper_space(), sides=True, seed=2)
    # The account of the cell is the cell file's prior again, particle for particle.
    for a, b in (
        (new.cell_posterior, prior.cell_posterior),
        (new.doubt_posterior, prior.doubt_posterior),
    ):
        assert torch.equal(a.U, b.U) and torch.equal(a.logw, b.logw) and a.log_evidence == 0.0
    assert not torch.equal(new.cell_posterior.U, old.cell_posterior.U)
    # The residual keeps its hyper-parameters and none of its posterior.
    assert torch.equal(new.model.covar_module.outputscale, old.model.covar_module.outputscale)
    assert torch.equal(
        new.model.covar_module.base_kernel.lengthscale,
        old.model.covar_module.base_kernel.lengthscale,
    )
    assert not new._fitted and new.restarted(transfer=True).cell_posterior.n_particles == 512
    # Fitted on the changed cell's throws alone, its account of the cell is a new model's.
    X2, y2, side2, _ = _own_family_data(60, seed=5, sides=True)
    for k in range(10, 61, 10):  # sequential refits, as the controller's after the change
        new = new.fitted(X2[:k], y2[:k], seed=k, side=side2[:k])
        prior = prior.fitted(X2[:k], y2[:k], seed=k, side=side2[:k])
    assert new.cell_posterior.summary() == prior.cell_posterior.summary()
    assert torch.equal(new.cell_posterior.logw, prior.cell_posterior.logw)
    assert old.cell_posterior.summary() != new.cell_posterior.summary()  # old is unchanged


def test_a_physics_controller_adapts_by_restarting_its_account_of_the_cell():
    from sims import ProjectileCell

    cell = ProjectileCell(seed=4)
    ctrl = Controller.preset("gp-phys", seed=0, refit_every=0, particles=64, policy="greedy")
    rng = np.random.default_rng(1)
    S, A = cell.space.context.sample(rng, 20)[:, 0], cell.space.action.sample(rng, 20)
    for s, a in zip(S, A, strict=True):
        ctrl.observe(s, a, cell.throw(s, a))
    ctrl.refit()
    old = ctrl.model
    ctrl.adapt(12, "window")
    ctrl.refit()
    new = ctrl.model
    assert isinstance(new, PhysicsGP) and new is not old
    # Trained on the 8 throws since the change alone, from the cell file's prior particles.
    assert new.train_inputs[0].shape[0] == 8 and new.cell_posterior._data[0].shape[0] == 8
    fresh = old.cell_posterior.fresh().updated(
        *(t[12:] for t in old.cell_posterior._data), np.random.default_rng(0)
    )
    assert new.cell_posterior.log_evidence == pytest.approx(fresh.log_evidence, abs=1e-9)
    assert new.cell_posterior.log_evidence != pytest.approx(old.cell_posterior.log_evidence)


def _sequential_reference(X, y, side, particles=1024):
    """The posterior by sequential updates of many particles, as the controller refits."""
    post = LandingPosterior(paper_cell(), paper_space(), sides=True, particles=particles, seed=1)
    rng = np.random.default_rng(2)
    for k in range(10, X.shape[0] + 1, 10):
        post = post.updated(X[:k], y[:k], side[:k], rng)
    return post


def test_tempered_account_is_a_power_prior_between_the_prior_and_the_posterior():
    X, y, side, truth = _own_family_data(60, seed=4, sides=True)
    post = LandingPosterior(paper_cell(), paper_space(), sides=True, particles=256, seed=0)
    rng = np.random.default_rng(0)
    # Weight 0 is the prior itself, particle for particle.
    zero = post.tempered(X, y, side, 0.0, rng)
    assert torch.equal(zero.U, post.U) and zero.log_evidence == 0.0 and zero._base is None
    # Weight 1 is the posterior on the same throws, evidence included (annealed SMC).
    full = _sequential_reference(X, y, side)
    one = post.tempered(X, y, side, 1.0, rng)
    for name in ("bucket_near", "bucket_far", "release_latency"):
        assert one.summary()[name][0] == pytest.approx(full.summary()[name][0], abs=0.006)
    assert one.log_evidence == pytest.approx(full.log_evidence, abs=1.0)
    assert one.info["steps"] > 1  # annealed in steps, not one reweighting
    # In between: what the old throws said, held less firmly.
    tenth = post.tempered(X, y, side, 0.1, rng)
    prior_sd = {"bucket_far": 0.1 / math.sqrt(12), "release_latency": 0.08 / math.sqrt(12)}
    for name, wide in prior_sd.items():
        assert one.summary()[name][1] < tenth.summary()[name][1] < wide
    with pytest.raises(InvalidInput, match="weight=1.5"):
        post.tempered(X, y, side, 1.5, rng)


def test_tempered_account_is_kept_through_updates_and_moves():
    X, y, side, _ = _own_family_data(60, seed=4, sides=True)
    post = LandingPosterior(paper_cell(), paper_space(), sides=True, particles=256, seed=0)
    rng = np.random.default_rng(0)
    # The first 30 throws at full weight, then the last 30 as data: the posterior on all 60.
    split = post.tempered(X[:30], y[:30], side[:30], 1.0, rng)
    for k in (40, 50, 60):
        split = split.updated(X[30:k], y[30:k], side[30:k], rng)
    assert split.info["resampled"] or split.ess < 256
    whole = _sequential_reference(X, y, side)
    for name in ("bucket_near", "bucket_far", "release_latency"):
        assert split.summary()[name][0] == pytest.approx(whole.summary()[name][0], abs=0.006)
    # The bookkeeping after the moves: each particle's terms are its own.
    assert split._base is not None and split._base[0].shape[0] == 30
    torch.testing.assert_close(split._base_loglik, split.loglik_of(split.U, *split._base))
    torch.testing.assert_close(split.loglik, split.loglik_of(split.U, *split._data))


def test_restarted_with_transfer_keeps_the_latest_old_throws_at_the_memory_weight():
    X, y, side, _ = _own_family_data(60, seed=4, sides=True)
    space = paper_space()
    old = PhysicsGP(space, sides=True, seed=2, particles=128, memory=0.1, memory_throws=40)
    old = old.fitted(X, y, seed=0, side=side)
    new = old.restarted(transfer=True, history=(X, y, side))
    assert old.restart_history == 40 and new.memory == old.memory == 0.1
    for account in (new.cell_posterior, new.doubt_posterior):
        assert account.base_weight == pytest.approx(0.1) and account._data is None
        torch.testing.assert_close(account._base[0], X[-40:])
        torch.testing.assert_close(account._base[2], torch.where(y > 0.5, 0.0, side)[-40:])
    assert not new._fitted and new.memory_throws == 40
    # Without history, with memory 0, or for `window`: the cell file's priors.
    forgetful = PhysicsGP(space, sides=True, seed=2, particles=128)
    assert forgetful.memory == 0.0 and forgetful.restart_history == 0
    for fresh in (
        old.restarted(transfer=True),
        old.restarted(transfer=False, history=(X, y, side)),
        forgetful.restarted(transfer=True, history=(X, y, side)),
    ):
        assert fresh.cell_posterior._base is None and fresh.cell_posterior.log_evidence == 0.0
    for bad, match in (({"memory": -0.1}, "memory=-0.1"), ({"memory_throws": 2.5}, "2.5")):
        with pytest.raises(InvalidInput, match=match):
            PhysicsGP(space, **bad)


def test_a_physics_controller_hands_the_throws_before_the_change_to_transfer():
    from sims import ProjectileCell

    cell = ProjectileCell(seed=4)
    ctrl = Controller.preset(
        "gp-phys",
        seed=0,
        refit_every=0,
        particles=64,
        policy="greedy",
        memory=0.1,
        memory_throws=10,
    )
    rng = np.random.default_rng(1)
    S, A = cell.space.context.sample(rng, 20)[:, 0], cell.space.action.sample(rng, 20)
    for s, a in zip(S, A, strict=True):
        ctrl.observe(s, a, cell.throw(s, a))
    ctrl.refit()
    X, y = ctrl.training_data()
    ctrl.adapt(15, "transfer")
    ctrl.refit()
    new = ctrl.model
    assert isinstance(new, PhysicsGP) and ctrl.window_start == 15
    # The old cell's last 10 throws before the change, kept at the memory's weight; the 5
    # since it as data.
    base = new.cell_posterior._base
    torch.testing.assert_close(base[0], X[5:15])
    torch.testing.assert_close(base[1], y[5:15])
    torch.testing.assert_close(new.cell_posterior._data[0], X[15:])
