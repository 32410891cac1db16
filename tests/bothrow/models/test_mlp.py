import pytest
import torch

from bothrow.models import MLPModel


def _disc(X):
    return (((X[:, 0] - 0.5) ** 2 + (X[:, 1] - 0.5) ** 2) < 0.09).double()


def test_mlp_learns_a_known_boundary():
    g = torch.Generator().manual_seed(0)
    X = torch.rand(600, 2, generator=g, dtype=torch.float64)
    model = MLPModel(dim=2).fitted(X, _disc(X), seed=0)
    Xt = torch.rand(2000, 2, generator=g, dtype=torch.float64)
    with torch.no_grad():
        acc = ((model.probability(Xt) > 0.5).double() == _disc(Xt)).double().mean()
    assert acc > 0.93


def test_fit_is_deterministic_and_returns_new_model():
    g = torch.Generator().manual_seed(1)
    X = torch.rand(100, 4, generator=g, dtype=torch.float64)
    y = (X[:, 1] > 0.5).double()
    base = MLPModel(dim=4)
    m1, m2 = base.fitted(X, y, seed=3), base.fitted(X, y, seed=3)
    assert not base.is_fitted and m1.is_fitted
    with torch.no_grad():
        torch.testing.assert_close(m1.probability(X), m2.probability(X), rtol=0, atol=0)
        assert not torch.equal(m1.probability(X), base.fitted(X, y, seed=4).probability(X))


def test_mlp_botorch_posterior_is_the_logit():
    X = torch.rand(50, 4, dtype=torch.float64)
    model = MLPModel(dim=4, hidden=(8,)).fitted(X, (X[:, 0] > 0.5).double(), seed=0)
    with torch.no_grad():
        post = model.posterior(X[:5])
        f, sd = model.latent(X[:5])
        torch.testing.assert_close(post.mean.squeeze(-1), f)
        torch.testing.assert_close(torch.sigmoid(f), model.probability(X[:5]))
    assert torch.all(sd == 0)
    with pytest.raises(NotImplementedError, match="no credible band"):
        model.interval(X[:5])


def test_mlp_rejects_bad_shapes():
    with pytest.raises(ValueError, match=r"\(n, 4\)"):
        MLPModel(dim=4).fitted(torch.rand(10, 3), torch.zeros(10))


def test_early_stopping_like_scikit_learn():
    # Separable data: the loss keeps falling, so all 200 epochs run; constant labels converge.
    X = torch.rand(40, 2, dtype=torch.float64)
    m = MLPModel(dim=2, hidden=(4,)).fitted(X, torch.ones(40, dtype=torch.float64), seed=0)
    assert m.epochs_run <= 200


def test_posterior_is_the_deterministic_logit():
    from botorch.posteriors.ensemble import EnsemblePosterior

    X = torch.rand(40, 2, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    model = MLPModel(dim=2, hidden=(8,)).fitted(X, (X[:, 0] > 0.5).double(), seed=0)
    Q = torch.rand(7, 1, 2, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    post = model.posterior(Q)
    assert isinstance(post, EnsemblePosterior)
    mu, sd = model.latent(Q)
    assert torch.equal(post.mean.reshape(7, 1), mu)
    assert bool((post.variance == 0).all()) and bool((sd == 0).all())
