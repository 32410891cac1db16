from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from bothrow.errors import InvalidInput
from bothrow.models import GPClassifier
from bothrow.models.gp import TransferGP, _added_rows, farthest_point_subset


def _boundary_data(n: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    X = torch.rand(n, 2, generator=g, dtype=torch.float64)
    # Known boundary: success inside the disc of radius 0.3 around (0.5, 0.5).
    y = (((X - 0.5) ** 2).sum(-1) < 0.09).double()
    return X, y


@pytest.fixture(scope="module")
def fitted() -> GPClassifier:
    X, y = _boundary_data(120)
    return GPClassifier(dim=2).fitted(X, y, seed=0)


def _with_kernel(fitted: GPClassifier, kernel: str) -> GPClassifier:
    """The module's classifier (Matern), or one fitted to the same data with ``kernel``."""
    if kernel == "matern":
        return fitted
    return GPClassifier(dim=2, kernel=kernel).fitted(*_boundary_data(120), seed=0)


def test_learns_a_known_2d_boundary(fitted):
    g = torch.linspace(0.02, 0.98, 25, dtype=torch.float64)
    X = torch.cartesian_prod(g, g)
    truth = ((X - 0.5) ** 2).sum(-1) < 0.09
    p = fitted.probability(X).detach()
    accuracy = float(((p > 0.5) == truth).double().mean())
    assert accuracy > 0.9
    assert float(p[truth].mean()) > 0.6
    assert float(p[~truth].mean()) < 0.25


def test_probability_is_the_probit_of_the_latent_marginal(fitted):
    X = torch.rand(7, 2, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    mu, sd = fitted.latent(X)
    expected = torch.distributions.Normal(0.0, 1.0).cdf(mu / torch.sqrt(1 + sd**2))
    assert fitted.probability(X).tolist() == pytest.approx(expected.tolist(), abs=1e-12)


@pytest.mark.parametrize("kernel", ["matern", "rbf"])
def test_fast_latent_matches_the_botorch_posterior(fitted, kernel):
    model = _with_kernel(fitted, kernel)
    X = torch.rand(9, 2, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    mu, sd = model.latent(X)
    post = model.posterior(X)
    assert mu.tolist() == pytest.approx(post.mean.squeeze(-1).tolist(), abs=1e-6)
    assert sd.tolist() == pytest.approx(post.variance.squeeze(-1).sqrt().tolist(), abs=1e-6)


def test_latent_is_differentiable_in_x(fitted):
    X = torch.full((3, 2), 0.3, dtype=torch.float64, requires_grad=True)
    fitted.probability(X).sum().backward()
    assert X.grad is not None and bool(torch.isfinite(X.grad).all())
    assert float(X.grad.abs().sum()) > 0


def test_credible_band_brackets_and_widens_with_level(fitted):
    X = torch.rand(11, 2, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    lo50, hi50 = fitted.interval(X, 0.5)
    lo95, hi95 = fitted.interval(X, 0.95)
    mu, sd = fitted.latent(X)
    median = torch.distributions.Normal(0.0, 1.0).cdf(mu)
    assert bool((lo95 <= lo50).all() and (lo50 <= median).all() and (median <= hi50).all())
    assert bool((hi50 <= hi95).all())
    z = 1.959963984540054
    phi = torch.distributions.Normal(0.0, 1.0).cdf
    assert lo95.tolist() == pytest.approx(phi(mu - z * sd).tolist(), abs=1e-9)
    with pytest.raises(InvalidInput, match="level"):
        fitted.interval(X, 1.0)


def test_fitted_returns_a_new_model_and_leaves_self_unchanged(fitted):
    X, y = _boundary_data(121)  # the fixture's 120 throws and one more
    probe = torch.rand(5, 2, generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    before = fitted.probability(probe).detach().clone()
    refit = fitted.fitted(X, y)
    assert refit is not fitted
    assert torch.equal(fitted.probability(probe).detach(), before)
    assert refit.fit_info["steps"] <= refit.warm_maxiter


def test_a_refit_runs_warm_maxiter_steps_per_outcome_added():
    X, y = _boundary_data(48)
    assert _added_rows(X[:40], X) == 8 and _added_rows(X[:40], X[:40]) == 0
    assert _added_rows(X[:40], X[4:]) == 8  # a data window that dropped its first rows
    assert _added_rows(X[:40], _boundary_data(48, seed=3)[0]) == 48  # other data
    first = GPClassifier(dim=2, warm_maxiter=1).fitted(X[:40], y[:40])
    one, eight = first.fitted(X[:41], y[:41]), first.fitted(X, y)
    assert one.fit_info["steps"] <= 1
    assert 1 < eight.fit_info["steps"] <= 8


def test_warm_start_continues_from_the_previous_posterior():
    X, y = _boundary_data(80)
    first = GPClassifier(dim=2).fitted(X, y)
    # Refitting on the same data from its own fit: the projected warm start is the optimum.
    again = first.fitted(X, y)
    probe = torch.rand(20, 2, generator=torch.Generator().manual_seed(6), dtype=torch.float64)
    assert again.probability(probe).tolist() == pytest.approx(
        first.probability(probe).tolist(), abs=0.02
    )
    assert again.fit_info["loss"] <= first.fit_info["loss"] + 1e-6


def test_fit_is_deterministic():
    X, y = _boundary_data(60)
    a = GPClassifier(dim=2).fitted(X, y, seed=0)
    b = GPClassifier(dim=2).fitted(X, y, seed=1)
    probe = torch.rand(8, 2, generator=torch.Generator().manual_seed(7), dtype=torch.float64)
    assert torch.equal(a.probability(probe), b.probability(probe))


def test_inducing_points_are_capped():
    X, y = _boundary_data(150)
    model = GPClassifier(dim=2, max_inducing=32, maxiter=30).fitted(X, y)
    assert model.fit_info["inducing"] == 32
    assert model.model.variational_strategy.inducing_points.shape == (32, 2)
    # Below the doubling point the inducing points are kept; at 2x they are re-chosen.
    X2, y2 = _boundary_data(160, seed=1)
    kept = model.fitted(X2, y2)
    assert torch.equal(
        kept.model.variational_strategy.inducing_points,
        model.model.variational_strategy.inducing_points,
    )


def test_farthest_point_subset_spreads_out():
    X = torch.tensor([[0.0, 0.0], [0.01, 0.0], [1.0, 1.0], [0.5, 0.5], [0.0, 1.0]])
    idx = farthest_point_subset(X, 3).tolist()
    assert len(set(idx)) == 3
    assert not {0, 1} <= set(idx)


def test_unfitted_model_is_the_prior():
    model = GPClassifier(dim=3)
    assert not model.is_fitted
    mu, sd = model.latent(torch.rand(4, 3, dtype=torch.float64))
    assert mu.tolist() == pytest.approx([-1.0] * 4)
    assert sd.tolist() == pytest.approx([2.0] * 4)


@pytest.mark.parametrize(
    ("X", "y", "match"),
    [
        (torch.rand(5, 2), torch.tensor([0.0, 1.0, 1.0, -1.0, 0.0]), "labels"),
        (torch.rand(5, 3), torch.zeros(5), "shape"),
        (torch.rand(5, 2), torch.zeros(4), "shape"),
    ],
    ids=["minus-one-label", "wrong-dim", "length-mismatch"],
)
def test_bad_training_data_is_rejected(X, y, match):
    with pytest.raises(InvalidInput, match=match):
        GPClassifier(dim=2).fitted(X, y)


def test_bad_settings_are_rejected():
    with pytest.raises(InvalidInput, match="kernel"):
        GPClassifier(dim=2, kernel="linear")
    with pytest.raises(InvalidInput, match="max_inducing"):
        GPClassifier(dim=2, max_inducing=0)


def test_sample_paths_follow_the_posterior(fitted):
    X = torch.tensor([[0.5, 0.5], [0.1, 0.9]], dtype=torch.float64)
    gen = torch.Generator().manual_seed(0)
    draws = torch.stack([fitted.sample_path(gen)(X) for _ in range(600)]).detach()
    mu, sd = fitted.latent(X)
    assert draws.mean(0).tolist() == pytest.approx(mu.tolist(), abs=4 * float(sd.max()) / 24)
    assert draws.std(0).tolist() == pytest.approx(sd.tolist(), rel=0.15)
    same = fitted.sample_path(torch.Generator().manual_seed(3))(X)
    again = fitted.sample_path(torch.Generator().manual_seed(3))(X)
    assert torch.equal(same, again)


def test_rbf_kernel_also_learns():
    X, y = _boundary_data(100)
    model = GPClassifier(dim=2, kernel="rbf").fitted(X, y)
    assert float(model.probability(torch.tensor([[0.5, 0.5]], dtype=torch.float64))) > 0.6
    assert math.isfinite(model.fit_info["loss"])


def test_controller_keeps_the_last_model_when_a_fit_fails():
    from bothrow import Controller
    from bothrow.errors import FitWarning

    ctrl = Controller.preset("gp-ucb", seed=0)
    for i in range(5):
        ctrl.observe(0.01 * i, [0.08, 0.07, 0.06], i % 2)
    good = ctrl.model
    assert good.is_fitted
    ctrl._y[0] = math.nan  # corrupt the training set behind the controller's back
    with pytest.warns(FitWarning, match="keeping the last good model"):
        assert not ctrl.refit()
    assert ctrl.model is good


def _step_data(n, seed, shift=0.0):
    g = torch.Generator().manual_seed(seed)
    X = torch.rand(n, 2, generator=g, dtype=torch.float64)
    y = ((X[:, 0] - shift) > 0.5).double()
    return X, y


def test_restarted_keeps_the_hyperparameters_and_forgets_the_posterior():
    X, y = _step_data(80, 0)
    old = GPClassifier(dim=2).fitted(X, y)
    new = old.restarted()
    assert not new.is_fitted
    assert torch.allclose(
        new.model.covar_module.base_kernel.lengthscale,
        old.model.covar_module.base_kernel.lengthscale,
    )
    Xn, yn = _step_data(5, 1, shift=0.3)
    fitted = new.fitted(Xn, yn)
    assert fitted.is_fitted and fitted.fit_info["n"] == 5


def test_transfer_starts_from_the_old_mean_and_learns_the_difference():
    X, y = _step_data(120, 0)
    old = GPClassifier(dim=2).fitted(X, y)
    new = old.restarted(transfer=True)
    assert isinstance(new, TransferGP)
    Q = torch.tensor([[0.1, 0.5], [0.9, 0.5]], dtype=torch.float64)
    assert torch.allclose(new.prior_mean(Q), old.latent(Q)[0])
    # The changed cell: the boundary moved from 0.5 to 0.8.
    Xn, yn = _step_data(60, 2, shift=0.3)
    fitted = new.fitted(Xn, yn)
    assert isinstance(fitted, TransferGP) and fitted.base is old
    p = fitted.probability(
        torch.tensor([[0.65, 0.5], [0.1, 0.5], [0.95, 0.5]], dtype=torch.float64)
    )
    assert (
        float(p[0])
        < 0.5
        < float(old.probability(torch.tensor([[0.65, 0.5]], dtype=torch.float64))[0])
    )
    assert float(p[1]) < 0.2 and float(p[2]) > 0.8
    again = fitted.fitted(Xn, yn)
    assert again.base is old


# -- the botorch posterior and the gpytorch pieces the fast paths replace ------------------------


def test_posterior_at_single_points_is_the_fast_latent_exactly(fitted):
    from bothrow.models.base import NormalMarginals

    X = torch.rand(11, 1, 2, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    post = fitted.posterior(X)
    assert isinstance(post, NormalMarginals)
    assert post.mean.shape == (11, 1, 1) and post.variance.shape == (11, 1, 1)
    mu, sd = fitted.latent(X)
    # Bit for bit: the acquisition functions read this posterior where they read latent().
    assert torch.equal(post.mean.reshape(11, 1), mu)
    assert torch.equal(post.variance.clamp_min(1e-12).sqrt().reshape(11, 1), sd)


@pytest.mark.parametrize("kernel", ["matern", "rbf"])
def test_joint_posterior_matches_gpytorchs_variational_posterior(fitted, kernel):
    from botorch.models.approximate_gp import ApproximateGPyTorchModel

    model = _with_kernel(fitted, kernel)
    X = torch.rand(3, 5, 2, generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    ours = model.posterior(X)
    theirs = ApproximateGPyTorchModel.posterior(model, X)  # gpytorch's lazy path
    assert ours.mean.shape == theirs.mean.shape == (3, 5, 1)
    torch.testing.assert_close(ours.mean, theirs.mean, atol=1e-6, rtol=0)
    # gpytorch adds a jitter of 1e-6 to the predictive variances.
    torch.testing.assert_close(
        ours.distribution.covariance_matrix,
        theirs.distribution.covariance_matrix,
        atol=2e-6,
        rtol=0,
    )


def test_posterior_refuses_what_a_bernoulli_latent_has_no_use_for(fitted):
    X = torch.rand(2, 1, 2, dtype=torch.float64)
    with pytest.raises(NotImplementedError, match="observation_noise"):
        fitted.posterior(X, observation_noise=True)
    with pytest.raises(NotImplementedError, match="output_indices"):
        fitted.posterior(X, output_indices=[0])


def test_transfer_posterior_carries_the_prior_mean(fitted):
    from botorch.models.approximate_gp import ApproximateGPyTorchModel

    X, y = _boundary_data(40, seed=5)
    new = fitted.restarted(transfer=True).fitted(X, y, seed=0)
    Q = torch.rand(6, 1, 2, generator=torch.Generator().manual_seed(6), dtype=torch.float64)
    post = new.posterior(Q)
    mu, _ = new.latent(Q)
    assert torch.equal(post.mean.reshape(6, 1), mu)
    # gpytorch's posterior of the residual GP alone, plus the base's mean.
    residual = ApproximateGPyTorchModel.posterior(new, Q).mean.reshape(6, 1)
    torch.testing.assert_close(mu, residual + fitted.latent(Q)[0], atol=1e-6, rtol=0)


def test_elbo_is_gpytorchs_variational_elbo(fitted):
    from gpytorch.mlls import VariationalELBO

    from bothrow.models.gp import _elbo

    gp = fitted.model
    X, y = fitted.train_inputs[0], gp.train_targets
    params = [p for p in gp.parameters() if p.requires_grad]
    with torch.enable_grad():
        ours = _elbo(gp, X, y)
        g_ours = torch.autograd.grad(ours, params)
        gp.train()
        try:
            mll = VariationalELBO(fitted.likelihood, gp, num_data=X.shape[0])
            theirs = mll(gp(X), y)
            g_theirs = torch.autograd.grad(theirs, params)
        finally:
            gp.eval()
    # The same objective up to the priors' normalising constants, so the same gradient (but for
    # the 1e-6 jitter gpytorch adds to the latent variances).
    for a, b in zip(g_ours, g_theirs, strict=True):
        torch.testing.assert_close(a, b, atol=2e-5, rtol=1e-4)
    const = float((theirs - ours).detach())
    gp2 = GPClassifier(dim=2).fitted(X[:60], y[:60], seed=0).model
    with torch.no_grad():
        gp2.train()
        try:
            other = VariationalELBO(fitted.likelihood, gp2, num_data=60)(gp2(X[:60]), y[:60])
        finally:
            gp2.eval()
        # Normalising constants of the priors, per throw: the same at any parameters.
        assert float(other - _elbo(gp2, X[:60], y[:60])) * 60 == pytest.approx(
            const * 120, abs=1e-4
        )


def test_the_kernels_written_out_gradient_is_its_derivative():
    from bothrow.models.gp import _matern52

    gen = torch.Generator().manual_seed(3)
    X1 = torch.rand(5, 3, generator=gen, dtype=torch.float64)
    X2 = torch.cat([X1[:2], torch.rand(4, 3, generator=gen, dtype=torch.float64)])  # 2 repeats
    ls = (0.2 + torch.rand(3, generator=gen, dtype=torch.float64)).requires_grad_()
    os_ = torch.tensor(1.7, dtype=torch.float64, requires_grad=True)
    inputs = (X1.clone().requires_grad_(), X2.clone().requires_grad_(), ls, os_)
    assert torch.autograd.gradcheck(_matern52, inputs)
    # A batch of inputs against one set of points (how predictions call it).
    Xb = torch.rand(2, 4, 3, generator=gen, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, scale: _matern52(a, X2, scale, os_), (Xb, ls))
    # Without gradients it is the same matrix, as one formula.
    with torch.no_grad():
        plain = _matern52(X1, X2, ls, os_)
    torch.testing.assert_close(_matern52(X1, X2, ls, os_), plain, atol=0, rtol=0)
    assert torch.allclose(plain[[0, 1], [0, 1]], os_.detach())


def test_the_variance_quadratic_form_and_its_gradient():
    from bothrow.models.gp import _QuadDiag

    gen = torch.Generator().manual_seed(4)
    K = torch.randn(6, 9, generator=gen, dtype=torch.float64, requires_grad=True)
    R = torch.randn(6, 6, generator=gen, dtype=torch.float64, requires_grad=True)

    def quad(K: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
        return _QuadDiag.apply(K, R + R.mT)  # the form needs a symmetric matrix

    C = (R + R.mT).detach()
    torch.testing.assert_close(
        quad(K, R), torch.einsum("mi,mk,ki->i", K.detach(), C, K.detach()), atol=1e-12, rtol=0
    )
    assert torch.autograd.gradcheck(quad, (K, R))


def test_priors_live_in_one_place_and_are_the_modules_priors():
    from bothrow.models.gp import CLASSIFIER_PRIORS, _LatentGP

    gp = _LatentGP(torch.full((1, 2), 0.5, dtype=torch.float64), "matern", CLASSIFIER_PRIORS)

    def both(ls: float, os_: float, c: float) -> tuple[float, float]:
        with torch.no_grad():
            gp.covar_module.base_kernel.lengthscale = torch.full((1, 2), ls, dtype=torch.float64)
            gp.covar_module.outputscale = torch.tensor(os_, dtype=torch.float64)
            gp.mean_module.constant.fill_(c)
            module = sum(
                float(prior.log_prob(closure(mod)).sum())
                for _, mod, prior, closure, _ in gp.named_priors()
            )
            ours = float(
                gp.priors.log_prior(
                    gp.covar_module.base_kernel.lengthscale,
                    gp.covar_module.outputscale,
                    gp.mean_module.constant,
                )
            )
        return ours, module

    a, b = both(0.3, 4.0, -1.0), both(0.7, 1.5, 0.4)
    assert a[1] - a[0] == pytest.approx(b[1] - b[0], abs=1e-9)


def _tilted_moments(mu: float, sd: float, label: float) -> tuple[float, float]:
    """Mean and sd of N(f; mu, sd^2) Phi(+-f), by quadrature on a fine grid."""
    f = torch.linspace(mu - 12 * sd, mu + 12 * sd, 400_001, dtype=torch.float64)
    phi = 0.5 * torch.erfc(-f / math.sqrt(2.0))
    w = torch.exp(-0.5 * ((f - mu) / sd) ** 2) * (phi if label else 1.0 - phi)
    w = w / w.sum()
    mean = float((w * f).sum())
    return mean, float(torch.sqrt((w * (f - mean) ** 2).sum()))


@pytest.mark.parametrize("label", [0.0, 1.0], ids=["miss", "hit"])
def test_conditioned_at_an_inducing_point_is_the_exact_gaussian_projection(fitted, label):
    # At an inducing point f is carried by u alone, so one assumed-density step must leave the
    # latent's marginal there at the moments of the prior marginal times the probit.
    x = fitted._cache["Z"][:1]
    mu, sd = (float(v) for v in fitted.latent(x))
    new = fitted.conditioned(x, torch.tensor([label], dtype=torch.float64))
    mu2, sd2 = (float(v) for v in new.latent(x))
    want_mu, want_sd = _tilted_moments(mu, sd, label)
    assert mu2 == pytest.approx(want_mu, abs=2e-4)
    assert sd2 == pytest.approx(want_sd, abs=2e-4)
    assert (mu2 > mu) == bool(label)
    # The fitted model is unchanged, and the posterior and sample paths see the update too.
    assert float(fitted.latent(x)[0]) == mu
    post = new.posterior(x.unsqueeze(0))
    assert float(post.mean.reshape(-1)[0]) == pytest.approx(mu2, abs=1e-9)
    paths = new.sample_paths(torch.Generator().manual_seed(0), 400, num_features=256)
    draws = paths(x)
    assert float(draws.mean()) == pytest.approx(mu2, abs=4 * sd2 / math.sqrt(400) + 0.05)


def test_conditioned_on_new_outcomes_comes_close_to_a_refit():
    X, y = _boundary_data(60, seed=1)
    model = GPClassifier(dim=2).fitted(X, y, seed=0)
    Xn, yn = _boundary_data(20, seed=2)
    refit = model.fitted(torch.cat([X, Xn]), torch.cat([y, yn]), seed=0)
    caught = model.conditioned(Xn, yn)
    T = _boundary_data(2000, seed=3)[0]
    stale_gap = (model.probability(T) - refit.probability(T)).abs().mean()
    caught_gap = (caught.probability(T) - refit.probability(T)).abs().mean()
    assert caught_gap < 0.5 * stale_gap
    assert caught.fit_info["conditioned_on"] == 20


def test_conditioned_refuses_bad_labels_and_is_a_no_op_without_outcomes(fitted):
    x = torch.full((1, 2), 0.5, dtype=torch.float64)
    with pytest.raises(InvalidInput, match="0.5"):
        fitted.conditioned(x, torch.tensor([0.5], dtype=torch.float64))
    with pytest.raises(InvalidInput, match="as many labels"):
        fitted.conditioned(x, torch.tensor([1.0, 0.0], dtype=torch.float64))
    assert fitted.conditioned(x[:0], torch.empty(0, dtype=torch.float64)) is fitted


def test_a_minibatch_holds_the_new_throws_and_a_seeded_sample_of_the_rest():
    model = GPClassifier(dim=2, batch_size=64).fitted(*_boundary_data(40))
    rows, weights = model._minibatch(300, 5, seed=3)
    assert rows.shape == weights.shape == (64,)
    assert len(set(rows.tolist())) == 64 and 0 <= int(rows.min()) and int(rows.max()) < 300
    assert set(range(295, 300)) <= set(rows.tolist())  # the 5 new throws, weight 1 each
    assert weights[rows >= 295].tolist() == [1.0] * 5
    assert weights[rows < 295].tolist() == pytest.approx([295 / 59] * 59)
    assert float(weights.sum()) == pytest.approx(300.0)
    again, _ = model._minibatch(300, 5, seed=3)
    other, _ = model._minibatch(300, 5, seed=4)
    assert torch.equal(rows, again) and not torch.equal(rows, other)
    # Many new throws: half the batch is theirs; none new: all of it is the others'.
    rows, weights = model._minibatch(300, 200, seed=0)
    assert int((rows >= 100).sum()) == 32 and float(weights.sum()) == pytest.approx(300.0)
    rows, weights = model._minibatch(300, 0, seed=0)
    assert weights.tolist() == pytest.approx([300 / 64] * 64)
    # No minibatch from the prior, up to batch_size throws, or with batch_size 0.
    assert GPClassifier(dim=2, batch_size=64)._minibatch(300, 300, seed=0) is None
    assert model._minibatch(64, 1, seed=0) is None
    assert (
        GPClassifier(dim=2, batch_size=0).fitted(*_boundary_data(40))._minibatch(300, 1, seed=0)
        is None
    )


def test_the_minibatch_elbo_is_an_unbiased_estimate_of_the_full_one(fitted):
    from bothrow.models.gp import _elbo

    gp = fitted.model
    X, y = _boundary_data(120)
    model = GPClassifier(dim=2, batch_size=24, _gp=gp)
    with torch.no_grad():
        full = float(_elbo(gp, X, y))
        draws = []
        for seed in range(400):
            rows, weights = model._minibatch(120, 6, seed)
            draws.append(float(_elbo(gp, X[rows], y[rows], None, weights, 120)))
    draws_t = torch.tensor(draws, dtype=torch.float64)
    assert float(draws_t.std()) > 0.0  # the batches differ
    standard_error = float(draws_t.std()) / math.sqrt(len(draws))
    assert abs(float(draws_t.mean()) - full) < 4.0 * standard_error


def test_a_refit_uses_a_minibatch_only_above_batch_size():
    X, y = _boundary_data(201)
    first = GPClassifier(dim=2, batch_size=64, maxiter=60).fitted(X[:200], y[:200])
    assert first.fit_info["batch"] == 200  # a fit from the prior: every throw
    refit = first.fitted(X, y, seed=1)
    assert refit.fit_info["batch"] == 64
    other_seed = first.fitted(X, y, seed=2)
    probe = torch.rand(8, 2, generator=torch.Generator().manual_seed(9), dtype=torch.float64)
    assert not torch.equal(refit.probability(probe), other_seed.probability(probe))
    assert torch.equal(refit.probability(probe), first.fitted(X, y, seed=1).probability(probe))
    # Up to batch_size throws the refit is exactly the one without a minibatch.
    small = GPClassifier(dim=2, batch_size=64, maxiter=60).fitted(X[:50], y[:50])
    exact = GPClassifier(dim=2, batch_size=0, maxiter=60).fitted(X[:50], y[:50])
    a, b = small.fitted(X[:64], y[:64], seed=1), exact.fitted(X[:64], y[:64], seed=1)
    assert a.fit_info["batch"] == b.fit_info["batch"] == 64
    assert torch.equal(a.probability(probe), b.probability(probe))


def test_minibatch_refits_keep_learning_the_boundary():
    X, y = _boundary_data(400, seed=2)
    model = GPClassifier(dim=2, batch_size=48, maxiter=80).fitted(X[:100], y[:100])
    for n in range(120, 401, 20):
        model = model.fitted(X[:n], y[:n], seed=n)
        assert model.fit_info["batch"] == 48
    g = torch.linspace(0.02, 0.98, 25, dtype=torch.float64)
    grid = torch.cartesian_prod(g, g)
    truth = ((grid - 0.5) ** 2).sum(-1) < 0.09
    accuracy = float(((model.probability(grid) > 0.5) == truth).double().mean())
    assert accuracy > 0.9


def test_exact_q_steps_climb_to_the_variational_optimum_with_the_kernel_held():
    import copy

    from bothrow.models.gp import _elbo, _exact_q_steps, _predictive_cache

    X, y = _boundary_data(80, seed=4)
    model = GPClassifier(dim=2, maxiter=400).fitted(X, y, seed=0)
    gp = copy.deepcopy(model.model)
    dist = gp.variational_strategy._variational_distribution
    M = dist.variational_mean.shape[0]
    with torch.no_grad():
        dist.variational_mean.zero_()  # q(u) back to the prior, the kernel kept
        dist.chol_variational_covar.copy_(torch.eye(M, dtype=torch.float64))
        values = [float(_elbo(gp, X, y))]
    for _ in range(8):
        info = _exact_q_steps(gp, X, y, None, 1)
        assert info["exact_steps"] == 1 and info["exact_gain"] >= 0.0
        with torch.no_grad():
            values.append(float(_elbo(gp, X, y)))
    assert all(b >= a for a, b in zip(values, values[1:], strict=False))
    # The optimum of q(u) for the fitted kernel: the fit's own ELBO and posterior, near enough.
    with torch.no_grad():
        fitted_value = float(_elbo(model.model, X, y))
    assert values[-1] == pytest.approx(fitted_value, abs=2e-3)
    again = copy.copy(model)
    again._cache = _predictive_cache(gp)
    grid = _boundary_data(500, seed=5)[0]
    gap = (again.probability(grid) - model.probability(grid)).abs()
    assert float(gap.max()) < 0.02


def test_exact_steps_bring_a_minibatch_refit_to_the_refit_on_every_throw():
    X, y = _boundary_data(301, seed=6)
    start = {"maxiter": 200}
    base = GPClassifier(dim=2, **start).fitted(X[:300], y[:300], seed=0)
    probe = _boundary_data(2000, seed=7)[0]

    def refit(**options: int) -> GPClassifier:
        first = GPClassifier(dim=2, _gp=base.model, **start, **options)
        first.train_inputs = base.train_inputs
        return first.fitted(X, y, seed=1)

    exact = refit(batch_size=0)
    noisy = refit(batch_size=32, exact_steps=0)
    fixed = refit(batch_size=32, exact_steps=2)
    assert noisy.fit_info["batch"] == fixed.fit_info["batch"] == 32
    assert "exact_steps" not in noisy.fit_info and fixed.fit_info["exact_steps"] >= 1
    gap_noisy = float((noisy.probability(probe) - exact.probability(probe)).abs().mean())
    gap_fixed = float((fixed.probability(probe) - exact.probability(probe)).abs().mean())
    assert gap_fixed < 0.5 * gap_noisy
    # Without a minibatch (up to batch_size throws) the steps never run: the same fit.
    small = refit(batch_size=400, exact_steps=2)
    assert "exact_steps" not in small.fit_info
    assert torch.equal(small.probability(probe), exact.probability(probe))


def test_bad_exact_steps_are_rejected():
    for bad in (-1, 1.5, True):
        with pytest.raises(InvalidInput, match="exact_steps"):
            GPClassifier(dim=2, exact_steps=bad)


def test_bad_batch_sizes_are_rejected():
    for bad in (-1, 1, 2.5, True):
        with pytest.raises(InvalidInput, match="batch_size"):
            GPClassifier(dim=2, batch_size=bad)


def test_presets_take_batch_size_and_refits_keep_it():
    from bothrow import Controller
    from bothrow.models.gp import DEFAULT_BATCH_SIZE

    assert Controller.preset("gp", seed=0).model.batch_size == DEFAULT_BATCH_SIZE
    ctrl = Controller.preset("gp", seed=0, batch_size=16, maxiter=20)
    rng = np.random.default_rng(5)
    for _ in range(40):
        s = float(ctrl.space.context.sample(rng)[0])
        ctrl.observe(s, ctrl.space.action.sample(rng), int(rng.random() < 0.5))
    assert ctrl.model.batch_size == 16 and ctrl.model.fit_info["batch"] == 16
    assert Controller.preset("gp-phys", seed=0, batch_size=32).model.batch_size == 32
    assert Controller.preset("gp", seed=0, exact_steps=3).model.exact_steps == 3
    assert Controller.preset("gp-phys:exact_steps=1", seed=0).model.exact_steps == 1


def test_a_minibatch_refit_after_k_new_throws_runs_k_rounds_of_warm_maxiter_steps():
    X, y = _boundary_data(103)
    first = GPClassifier(dim=2, batch_size=32, warm_maxiter=2, maxiter=40).fitted(X[:100], y[:100])
    assert first.fit_info["rounds"] == 1  # from the prior: one round on every throw
    three = first.fitted(X, y, seed=0)
    assert three.fit_info["rounds"] == 3 and 3 <= three.fit_info["steps"] <= 6
    many = first.fitted(*_boundary_data(160), seed=0)  # 60 new: capped at maxiter, 20 rounds
    assert many.fit_info["rounds"] == 20 and many.fit_info["steps"] <= 40
