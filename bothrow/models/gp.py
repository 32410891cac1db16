r"""The contextual GP classifier: a variational GP over (context, action) with a probit link.

The latent function ``f(s, a)`` has a Gaussian-process prior with a constant mean and an ARD
Matern-5/2 kernel with an output scale over the joint unit cube (the joint-kernel construction
of contextual GP bandits, Krause & Ong 2011); an outcome is ``r ~ Bernoulli(Phi(f))``. The
posterior is the whitened sparse variational approximation of Hensman et al. (2015): ``M``
inducing points ``Z`` carry ``q(u) = N(m, S)``, and the ELBO

.. math:: \sum_i E_{q(f_i)}[\log p(r_i | f_i)] - KL(q(u) \| p(u))

is maximised with L-BFGS-B over the kernel's hyper-parameters and ``(m, S)`` together
(botorch's ``fit_gpytorch_mll_scipy``, iterations capped).

Cost control, because the sequential protocol refits after every throw:

* up to ``max_inducing`` throws the inducing points *are* the throws (the approximation is then
  exact up to the variational family); beyond that, a farthest-point subset of the throws of
  that size, re-chosen each time the data double, so a fit is linear in the number of throws;
* every fit is warm-started: hyper-parameters are copied and ``q(u)`` is initialised to the
  previous posterior's marginal at the new inducing points (exact when the new points contain
  the old ones), so a refit needs only a few iterations;
* with ``batch_size`` set (1,024 by default) and a training set of more than that many throws,
  a warm-started refit estimates the ELBO's data term on a minibatch of ``batch_size`` of them
  (Hensman et al. 2013): the outcomes added since the model it starts from (up to half the
  batch) and a seeded uniform sample of the others, each weighted by its stratum's size over
  its share of the batch, so the estimate is unbiased and a refit's cost stops growing with
  the training set. A fresh
  minibatch is drawn every ``warm_maxiter`` steps (a refit after ``k`` new throws runs ``k``
  such rounds), so over a run every throw is trained on. A fit from the prior uses every
  throw. The minibatch posterior is an estimate of the exact one; with ``exact_steps``, the
  minibatch rounds are followed by natural-gradient steps of ``q(u)`` on every throw with the
  hyper-parameters held (no gradient through the kernel, so a few times cheaper than an
  evaluation of the full ELBO's gradient), which bring the posterior back to the one the
  hyper-parameters imply for the whole training set (docs/online.md, "A year of throws",
  measures how far each is from a refit on every throw).

The success probability averages the probit over the latent marginal:
``P(r = 1) = Phi(mu / sqrt(1 + sigma^2))``.
"""

from __future__ import annotations

import copy
import logging
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from statistics import NormalDist
from typing import Any

import gpytorch
import numpy as np
import torch
from botorch.acquisition.objective import PosteriorTransform
from botorch.exceptions.warnings import OptimizationWarning
from botorch.models.approximate_gp import ApproximateGPyTorchModel
from botorch.optim.closures import ForwardBackwardClosure
from botorch.optim.fit import fit_gpytorch_mll_scipy
from botorch.posteriors import GPyTorchPosterior
from gpytorch.distributions import MultivariateNormal
from gpytorch.kernels import MaternKernel, RBFKernel, ScaleKernel
from gpytorch.likelihoods import BernoulliLikelihood
from gpytorch.means import ConstantMean
from gpytorch.mlls import VariationalELBO
from gpytorch.models import ApproximateGP
from gpytorch.priors import GammaPrior, NormalPrior
from gpytorch.variational import CholeskyVariationalDistribution, VariationalStrategy
from linear_operator import to_linear_operator
from torch import Tensor
from torch.autograd.function import once_differentiable

from bothrow.errors import InvalidInput
from bothrow.models.base import (
    MIN_VARIANCE,
    NormalMarginals,
    SuccessModel,
    _latent_only,
    as_tensor,
    normal_cdf,
    probit_probability,
)

#: ``log(1 / sqrt(2 pi))``.
_LOG_PHI_CONST = -0.5 * math.log(2.0 * math.pi)

__all__ = ["GPClassifier", "GPPriors", "TransferGP", "farthest_point_subset"]

log = logging.getLogger(__name__)

#: Gamma(concentration, rate) prior on each lengthscale in the unit cube (mode 1/3, mean 1/2).
LENGTHSCALE_PRIOR = (3.0, 6.0)
#: Throws in the minibatch of a warm refit on a larger training set (``batch_size``; 0: every
#: throw). 1,024 makes a steady refit at the 4,096-throw window about 2x cheaper (under 1 s on a
#: 2-core machine) and leaves every fit on up to 1,024 throws as it was, bit for bit.
DEFAULT_BATCH_SIZE = 1024
#: Natural-gradient steps of ``q(u)`` on every throw after a minibatch refit (``exact_steps``).
#: Without them the minibatch lowered the greedy ESR of scaled-down learning runs; with two, its
#: posterior is within 0.004 of a refit on every throw on average, and the runs lost no ESR
#: (docs/online.md, "A year of throws").
DEFAULT_EXACT_STEPS = 2


@dataclass(frozen=True)
class GPPriors:
    """The hyper-priors of a latent GP and where its fit starts: one place for all of them.

    Args:
        lengthscale: Gamma(concentration, rate) on each lengthscale in the unit cube.
        outputscale: Gamma(concentration, rate) on the kernel's output scale.
        mean: Normal(loc, scale) on the constant mean.
        init_lengthscale: Every lengthscale at the start of a fit from the prior.
        init_outputscale: Output scale at the start of a fit from the prior.
    """

    lengthscale: tuple[float, float] = LENGTHSCALE_PRIOR
    outputscale: tuple[float, float] = (2.0, 0.5)
    mean: tuple[float, float] = (-1.0, 1.0)
    init_lengthscale: float = 0.3
    init_outputscale: float = 4.0

    def log_prior(self, lengthscale: Tensor, outputscale: Tensor, constant: Tensor) -> Tensor:
        """Log density of the hyper-parameters, up to additive constants."""
        a, b = self.lengthscale
        oa, ob = self.outputscale
        loc, scale = self.mean
        return (
            ((a - 1.0) * torch.log(lengthscale) - b * lengthscale).sum()
            + ((oa - 1.0) * torch.log(outputscale) - ob * outputscale).sum()
            - 0.5 * (((constant - loc) / scale) ** 2).sum()
        )


#: The classifier's priors. The prior on the constant keeps a run that starts with failures
#: from driving it to -infinity (where the probit saturates, gradients vanish and the fit
#: stalls); the output scale starts wide because the latent must span both classes.
CLASSIFIER_PRIORS = GPPriors()


def farthest_point_subset(X: Tensor, m: int) -> Tensor:
    """Indices of ``m`` rows of ``X`` (``n x d``) chosen by greedy farthest-point traversal.

    Deterministic: starts from the row closest to the centroid and repeatedly adds the row
    farthest from those chosen, so the subset covers where the data are.

    Args:
        X: Points, shape ``n x d``.
        m: Subset size, at most ``n``.

    Returns:
        Row indices, shape ``m`` (``long``).
    """
    n = X.shape[0]
    if m >= n:
        return torch.arange(n)
    first = int(((X - X.mean(0)) ** 2).sum(-1).argmin())
    chosen = [first]
    dist = ((X - X[first]) ** 2).sum(-1)
    for _ in range(m - 1):
        i = int(dist.argmax())
        chosen.append(i)
        dist = torch.minimum(dist, ((X - X[i]) ** 2).sum(-1))
    return torch.as_tensor(chosen, dtype=torch.long)


class _LatentGP(ApproximateGP):
    """The gpytorch variational GP of the latent function (whitened, Cholesky ``q(u)``)."""

    def __init__(self, inducing: Tensor, kernel: str, priors: GPPriors = CLASSIFIER_PRIORS) -> None:
        m, d = inducing.shape
        dist = CholeskyVariationalDistribution(m, dtype=torch.float64)
        strategy = VariationalStrategy(self, inducing, dist, learn_inducing_locations=False)
        super().__init__(strategy)
        self.priors = priors
        self.mean_module = ConstantMean(constant_prior=NormalPrior(*priors.mean))
        base: gpytorch.kernels.Kernel
        lengthscale_prior = GammaPrior(*priors.lengthscale)
        if kernel == "matern":
            base = MaternKernel(nu=2.5, ard_num_dims=d, lengthscale_prior=lengthscale_prior)
        else:
            base = RBFKernel(ard_num_dims=d, lengthscale_prior=lengthscale_prior)
        self.covar_module = ScaleKernel(base, outputscale_prior=GammaPrior(*priors.outputscale))
        self.double()
        # q(u) starts at the whitened prior N(0, I) (gpytorch would add random noise).
        strategy.variational_params_initialized.fill_(1)
        with torch.no_grad():
            base.lengthscale = torch.full((1, d), priors.init_lengthscale, dtype=torch.float64)
            self.covar_module.outputscale = torch.tensor(
                priors.init_outputscale, dtype=torch.float64
            )
            self.mean_module.constant.fill_(priors.mean[0])

    def forward(self, X: Tensor) -> MultivariateNormal:
        """The prior at ``X``."""
        return MultivariateNormal(self.mean_module(X), self.covar_module(X))


class GPClassifier(ApproximateGPyTorchModel, SuccessModel):
    """Probit GP classifier of ``P(success | s, a)`` with a sparse variational posterior.

    Its botorch posterior is over the latent ``f``; :meth:`probability` and :meth:`interval`
    map it through the probit. An unfitted classifier is the prior (one inducing point in the
    middle of the cube with ``q(u)`` equal to the prior).

    Args:
        dim: Input dimension ``d_s + d_a``.
        max_inducing: Inducing-point cap ``M`` (cost per fit ``O(n M^2)``).
        kernel: ``"matern"`` (Matern-5/2, default) or ``"rbf"``.
        maxiter: L-BFGS-B iteration cap of a fit from the prior.
        warm_maxiter: Iteration cap of a warm-started refit, per outcome added since the model
            it starts from (at most ``maxiter``): a refit after every throw runs up to
            ``warm_maxiter`` steps, one after ``k`` new throws up to ``k`` times as many, so
            the hyper-parameters get the same optimisation whatever the refit schedule.
        batch_size: Throws in the minibatch of a warm-started refit on more than this many
            (0: every throw, always; :data:`DEFAULT_BATCH_SIZE` by default). Up to
            ``batch_size`` throws every fit is exact in the data term, so a shorter run is not
            changed by it.
        exact_steps: After a refit on minibatches, natural-gradient steps of ``q(u)`` on every
            throw with the hyper-parameters held (:func:`_exact_q_steps`; 0: none), so the
            posterior the decisions use is fitted to the whole training set.

    Example:
        >>> import torch
        >>> g = torch.Generator().manual_seed(0)
        >>> X = torch.rand(60, 2, generator=g, dtype=torch.float64)
        >>> y = (X[:, 0] > 0.5).double()
        >>> model = GPClassifier(dim=2).fitted(X, y, seed=0)
        >>> bool(model.probability(torch.tensor([[0.9, 0.5]], dtype=torch.float64)) > 0.5)
        True
    """

    name = "gp"
    has_uncertainty = True
    #: Hyper-priors of the latent GP.
    priors: GPPriors = CLASSIFIER_PRIORS

    def __init__(
        self,
        dim: int,
        max_inducing: int = 128,
        kernel: str = "matern",
        maxiter: int = 200,
        warm_maxiter: int = 10,
        batch_size: int = DEFAULT_BATCH_SIZE,
        exact_steps: int = DEFAULT_EXACT_STEPS,
        _gp: _LatentGP | None = None,
    ) -> None:
        if int(dim) < 1:
            raise InvalidInput(f"dim={dim!r} must be >= 1")
        if int(max_inducing) < 1:
            raise InvalidInput(f"max_inducing={max_inducing!r} must be >= 1")
        if kernel not in ("matern", "rbf"):
            raise InvalidInput(f"kernel={kernel!r} is not one of 'matern', 'rbf'")
        if isinstance(batch_size, bool) or int(batch_size) != batch_size or int(batch_size) < 0:
            raise InvalidInput(f"batch_size={batch_size!r} must be an integer >= 0 (0: all throws)")
        if 0 < int(batch_size) < 2:
            raise InvalidInput(f"batch_size={batch_size!r} must be 0 or at least 2")
        if isinstance(exact_steps, bool) or int(exact_steps) != exact_steps or exact_steps < 0:
            raise InvalidInput(f"exact_steps={exact_steps!r} must be an integer >= 0")
        gp = (
            _gp
            if _gp is not None
            else _LatentGP(torch.full((1, int(dim)), 0.5, dtype=torch.float64), kernel, self.priors)
        )
        super().__init__(model=gp, likelihood=BernoulliLikelihood(), num_outputs=1)
        self.dim = int(dim)
        self.max_inducing = int(max_inducing)
        self.kernel = kernel
        self.maxiter = int(maxiter)
        self.warm_maxiter = int(warm_maxiter)
        self.batch_size = int(batch_size)
        self.exact_steps = int(exact_steps)
        self._fitted = _gp is not None
        self._n_at_selection = 0
        #: Training inputs (``n x d``), for botorch's pathwise samplers.
        self.train_inputs: tuple[Tensor, ...] = (torch.empty(0, self.dim, dtype=torch.float64),)
        #: Iterations and wall time of the last fit (diagnostics).
        self.fit_info: dict[str, Any] = {}
        self.eval()
        self._cache = _predictive_cache(gp)

    @property
    def is_fitted(self) -> bool:
        """Whether the classifier has been fitted to data."""
        return self._fitted

    # -- fitting --------------------------------------------------------------------------------

    def _inducing_for(self, X: Tensor) -> tuple[Tensor, int]:
        """Inducing points for a fit on ``X``, and the data size they were selected at."""
        n = X.shape[0]
        if n <= self.max_inducing:
            return X.clone(), n
        Z_old = self.model.variational_strategy.inducing_points
        if self._fitted and Z_old.shape[0] == self.max_inducing and n < 2 * self._n_at_selection:
            return Z_old.clone(), self._n_at_selection
        return X[farthest_point_subset(X, self.max_inducing)].clone(), n

    def fitted(
        self, X: Tensor, y: Tensor, seed: int = 0, side: Tensor | None = None
    ) -> GPClassifier:
        """Return a classifier fitted to ``X`` (``n x d``) and 0/1 ``y``, warm-started from self.

        A miss is a failure whatever its ``side`` (unused).

        Raises:
            InvalidInput: For wrong shapes or labels other than 0 and 1.
            FloatingPointError: If the fit ends with a non-finite ELBO or parameters.
        """
        X, y = self._check_data(X, y)
        del side
        # Deterministic given the data, the warm start and (for a minibatch) the seed.

        def make(gp: _LatentGP) -> GPClassifier:
            return GPClassifier(self.dim, **self.options(), _gp=gp)

        return self._fit_into(make, X, y, seed)

    def _check_data(self, X: Tensor, y: Tensor) -> tuple[Tensor, Tensor]:
        X, y = as_tensor(X), as_tensor(y).reshape(-1)
        if X.ndim != 2 or X.shape[1] != self.dim or X.shape[0] != y.shape[0] or X.shape[0] == 0:
            raise InvalidInput(
                f"GP fit needs X of shape (n, {self.dim}) and y of shape (n,), "
                f"got {tuple(X.shape)} and {tuple(y.shape)}"
            )
        bad = ~((y == 0) | (y == 1))
        if bool(bad.any()):
            raise InvalidInput(f"labels must be 0 or 1, got {float(y[bad][0])!r}")
        return X, y

    def prior_mean(self, X: Tensor) -> Tensor | None:
        """A fixed function added to the latent's constant mean at ``X`` (``batch x d``).

        None for the plain classifier; a model that knows more about the problem (the
        physics-informed classifier) returns its prediction on the probit scale here, and the
        GP learns the residual.
        """
        del X
        return None

    def _minibatch(
        self, n: int, added: int, seed: int, round_: int = 0
    ) -> tuple[Tensor, Tensor] | None:
        """Rows and weights of a warm refit's minibatch on ``n`` throws (None: every throw).

        ``added`` of the ``n`` rows, the last ones, are new since the model the refit starts
        from. The batch takes ``min(added, batch_size // 2)`` of them and fills up with the
        others, each part a uniform sample without replacement (seeded by ``seed`` and the
        fit's ``round_``); a row's weight is its part's size over the rows the batch takes
        from it, so the weighted sum of the rows' log likelihoods is an unbiased estimate of
        the sum over all ``n``.
        """
        size = self.batch_size
        if not size or not self._fitted or n <= size:
            return None
        new = min(int(added), n)
        old = n - new
        take_old = min(old, size - min(new, size // 2))
        take_new = size - take_old
        rng = np.random.default_rng([int(seed), n, int(round_)])
        rows_old = rng.choice(old, take_old, replace=False) if take_old else np.empty(0, int)
        rows_new = old + rng.choice(new, take_new, replace=False) if take_new else np.empty(0, int)
        rows = np.concatenate([np.sort(rows_old), np.sort(rows_new)])
        weights = np.concatenate(
            [np.full(take_old, old / max(take_old, 1)), np.full(take_new, new / max(take_new, 1))]
        )
        return torch.as_tensor(rows, dtype=torch.long), torch.as_tensor(weights)

    def _fit_into(
        self, make: Callable[[_LatentGP], GPClassifier], X: Tensor, y: Tensor, seed: int = 0
    ) -> GPClassifier:
        """Fit a new model, ``make(gp)`` around a new latent GP, warm-started from self.

        A warm refit on more than ``batch_size`` throws fits on a minibatch drawn with ``seed``
        (:meth:`_minibatch`).
        """
        start = time.perf_counter()
        Z, n_sel = self._inducing_for(X)
        gp = _LatentGP(Z, self.kernel, self.priors)
        prev = self.model
        # Hyper-parameters carry over (the inducing-point buffers and q(u) change shape).
        gp.mean_module.load_state_dict(prev.mean_module.state_dict())
        gp.covar_module.load_state_dict(prev.covar_module.state_dict())
        _project(prev, gp)
        new = make(gp)
        new._n_at_selection = n_sel
        new.train_inputs = (X,)
        gp.train_inputs = (X,)
        gp.train_targets = y
        maxiter = self.maxiter
        n_data = int(X.shape[0])
        # (steps, minibatch) of each round of the fit: one round on every throw, or one round
        # of warm_maxiter steps per fresh minibatch (so a refit after k new throws is k refits'
        # worth of steps, each on its own minibatch, as if it had refitted after every throw).
        plan: list[tuple[int, tuple[Tensor, Tensor] | None]] = [(maxiter, None)]
        if self._fitted:
            added = _added_rows(self.train_inputs[0], X)
            maxiter = min(self.maxiter, self.warm_maxiter * max(1, added))
            plan = [(maxiter, None)]
            if self._minibatch(n_data, added, seed) is not None:
                per = max(1, self.warm_maxiter)
                plan = [
                    (min(per, maxiter - r * per), self._minibatch(n_data, added, seed, r))
                    for r in range(max(1, math.ceil(maxiter / per)))
                ]
        mll = VariationalELBO(new.likelihood, gp, num_data=n_data)
        mll.train()
        steps = 0
        X_fit = X
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", OptimizationWarning)
            params = {k: p for k, p in mll.named_parameters() if p.requires_grad}
            for iterations, batch in plan:
                weights = None if batch is None else batch[1]
                X_fit, y_fit = (X, y) if batch is None else (X[batch[0]], y[batch[0]])
                offset = new.prior_mean(X_fit)
                offset = None if offset is None else offset.detach()
                closure = ForwardBackwardClosure(
                    partial(_negative_elbo, gp, X_fit, y_fit, offset, weights, n_data), params
                )
                result = fit_gpytorch_mll_scipy(
                    mll, closure=closure, options={"maxiter": iterations, "ftol": 1e-9}
                )
                steps += int(result.step)
        exact: dict[str, Any] = {}
        if self.exact_steps and any(batch is not None for _, batch in plan):
            offset = new.prior_mean(X)
            exact = _exact_q_steps(
                gp, X, y, None if offset is None else offset.detach(), self.exact_steps
            )
        mll.eval()
        for w in caught:
            log.debug("GP fit on %d throws: %s", X.shape[0], w.message)
        if not math.isfinite(float(result.fval)) or not all(
            bool(torch.isfinite(p).all()) for p in gp.parameters()
        ):
            raise FloatingPointError(f"GP fit on {X.shape[0]} throws ended with loss {result.fval}")
        new.eval()
        new._cache = _predictive_cache(gp)
        new.fit_info = {
            "n": int(X.shape[0]),
            "inducing": int(Z.shape[0]),
            "steps": steps,
            "batch": int(X_fit.shape[0]),
            "rounds": len(plan),
            "loss": float(result.fval),
            "seconds": time.perf_counter() - start,
        } | exact
        return new

    def options(self) -> dict[str, Any]:
        """The constructor's options of this classifier (to build another like it)."""
        return {
            "max_inducing": self.max_inducing,
            "kernel": self.kernel,
            "maxiter": self.maxiter,
            "warm_maxiter": self.warm_maxiter,
            "batch_size": self.batch_size,
            "exact_steps": self.exact_steps,
        }

    #: :meth:`restarted` with ``transfer`` takes this model's posterior as the prior mean.
    restart_transfers = True

    def restarted(self, transfer: bool = False) -> GPClassifier:
        """An unfitted classifier with this one's hyper-parameters and none of its posterior.

        What a model becomes after a detected change of the cell
        (:meth:`~bothrow.controller.Controller.adapt`): its first fit starts from the prior
        over the latent, keeping the lengthscales and output scale learnt so far.

        Args:
            transfer: Make this model's posterior mean the new one's prior mean
                (:class:`TransferGP`): the new GP learns the difference between the changed
                cell and the one this model knew, and its constant mean starts at 0.
        """
        gp = _LatentGP(
            torch.full((1, self.dim), 0.5, dtype=torch.float64),
            self.kernel,
            TRANSFER_PRIORS if transfer else self.priors,
        )
        gp.covar_module.load_state_dict(self.model.covar_module.state_dict())
        if not transfer:
            gp.mean_module.load_state_dict(self.model.mean_module.state_dict())
        new = (
            TransferGP(self.dim, self, **self.options(), _gp=gp)
            if transfer
            else GPClassifier(self.dim, **self.options(), _gp=gp)
        )
        new._fitted = False
        return new

    # -- prediction -----------------------------------------------------------------------------

    def latent(self, X: Tensor) -> tuple[Tensor, Tensor]:
        """Posterior mean and standard deviation of ``f`` at ``X`` (``batch x d``).

        Uses factors cached at the end of the fit (``alpha = L^-T m`` and
        ``B = L^-T (S - I) L^-1``), so a query costs two small matrix products and stays
        differentiable in ``X``; it equals the gpytorch posterior that :meth:`posterior` returns.
        """
        X = as_tensor(X)
        mean, var, _ = self._moments(X)
        return mean, var.clamp_min(MIN_VARIANCE).sqrt()

    def _moments(self, X: Tensor, joint: bool = False) -> tuple[Tensor, Tensor, Tensor | None]:
        """Latent mean and variance at ``X`` (``batch x d``), and the ``q x q`` covariance.

        The covariance over the last batch dimension (``X`` read as ``batch x q x d``) is
        computed when ``joint``; the variance is its diagonal, computed on its own so that a
        query of marginals costs no ``q x q`` product.
        """
        shape = X.shape[:-1]
        flat = X.reshape(-1, X.shape[-1])
        c = self._cache
        kern = _matern52 if c["matern"] else _rbf
        K = kern(flat, c["Z"], c["lengthscale"], c["outputscale"])  # b x M
        mean = c["constant"] + K @ c["alpha"]
        offset = self.prior_mean(flat)
        if offset is not None:
            mean = mean + offset
        var = c["outputscale"] + ((K @ c["B"]) * K).sum(-1)
        covar = None
        if joint:
            Kq = K.reshape(*shape, -1)  # batch x q x M
            Xq = flat.reshape(*shape, -1)
            prior = kern(Xq, Xq, c["lengthscale"], c["outputscale"])  # batch x q x q
            covar = prior + Kq @ c["B"] @ Kq.mT
        return mean.reshape(shape), var.reshape(shape), covar

    @torch.no_grad()
    def conditioned(self, X: Tensor, y: Tensor) -> GPClassifier:
        r"""This classifier with outcomes ``(X, y)`` folded in by assumed-density filtering.

        The hyper-parameters stay; each new input joins the inducing points (with the
        posterior the current ``q(u)`` implies for it, so nothing changes yet), then its
        outcome updates the whitened posterior ``q(v) = N(m, S)`` as one probit observation of
        ``f_j = c + w_j^T v``: with the predictive ``N(mu_j, s_j^2)``,
        ``z = +-mu_j / sqrt(1 + s_j^2)`` (+ for a success) and ``r = phi(z) / Phi(z)``,

        .. math::

            m \leftarrow m + \alpha S w_j, \quad S \leftarrow S - \nu (S w_j)(S w_j)^T,
            \quad \alpha = \pm \frac{r}{\sqrt{1 + s_j^2}}, \quad
            \nu = \frac{r (z + r)}{1 + s_j^2},

        the gradient and curvature of ``log Phi(+-mu_j / sqrt(1 + s_j^2))``: the exact
        Gaussian projection of the posterior after the outcome. The next refit optimises
        everything again; this is what a decision uses in between, while a refit that covers
        these outcomes is still running. Costs ``O((M + k)^3)`` for ``k`` outcomes and ``M``
        inducing points.

        Args:
            X: Inputs, ``k x d`` (unit cube).
            y: Labels, ``k`` (0/1).

        An unfitted classifier is the prior (its hyper-parameters at their starting values),
        so conditioning it gives the prior's posterior after these outcomes.

        Returns:
            A new classifier (this one unchanged) whose predictions, posterior and sample
            paths include the outcomes; its :attr:`train_inputs` stay those of the fit.
        """
        X = as_tensor(X).reshape(-1, self.dim)
        y = as_tensor(y).reshape(-1)
        if X.shape[0] != y.shape[0]:
            raise InvalidInput(f"conditioned needs as many labels as inputs, got {tuple(y.shape)}")
        bad = ~((y == 0) | (y == 1))
        if bool(bad.any()):
            raise InvalidInput(f"labels must be 0 or 1, got {float(y[bad][0])!r}")
        if X.shape[0] == 0:
            return self
        c = self._cache
        kern = _matern52 if c["matern"] else _rbf
        ls, os_ = c["lengthscale"], c["outputscale"]
        jitter = self.model.variational_strategy.jitter_val
        offset = self.prior_mean(X)
        base = c["constant"] + (0.0 if offset is None else offset.detach())
        base = base.expand(X.shape[0]) if base.ndim == 0 else base
        Z, L, m = c["Z"], c["L"], c["m"]
        S = c["Lq"] @ c["Lq"].mT
        for j in range(X.shape[0]):
            x = X[j : j + 1]
            # x joins the inducing points: L of the larger K_ZZ gains the row (w, sqrt(d)), and
            # q(v) the independent N(0, 1) coordinate the whitening gives the new point.
            w = torch.linalg.solve_triangular(L, kern(Z, x, ls, os_), upper=False).squeeze(-1)
            d = (os_ + jitter - w @ w).clamp_min(jitter)
            M = Z.shape[0]
            L_new = torch.zeros(M + 1, M + 1, dtype=L.dtype)
            L_new[:M, :M] = L
            L_new[M, :M] = w
            L_new[M, M] = torch.sqrt(d)
            S_new = torch.zeros(M + 1, M + 1, dtype=S.dtype)
            S_new[:M, :M] = S
            S_new[M, M] = 1.0
            Z, L, S = torch.cat([Z, x]), L_new, S_new
            m = torch.cat([m, m.new_zeros(1)])
            w = L[M]  # f_j = c + w^T v: the new point's row of L
            Sw = S @ w
            mu = base[j] + w @ m
            var = (w @ Sw).clamp_min(MIN_VARIANCE)
            sign = 2.0 * float(y[j]) - 1.0
            root = torch.sqrt(1.0 + var)
            z = sign * mu / root
            # phi(z) / Phi(z), stable far in the lower tail.
            r = torch.exp(_LOG_PHI_CONST - 0.5 * z * z - torch.special.log_ndtr(z))
            alpha = sign * r / root
            nu = r * (z + r) / (1.0 + var)
            m = m + alpha * Sw
            S = S - nu * torch.outer(Sw, Sw)
        S = 0.5 * (S + S.mT)
        eye = torch.eye(S.shape[0], dtype=S.dtype)
        Linv = torch.linalg.solve_triangular(L, eye, upper=False)
        B = Linv.mT @ (S - eye) @ Linv
        cache = dict(c)
        cache.update(
            Z=Z,
            L=L,
            m=m,
            Lq=torch.linalg.cholesky(S + 1e-10 * eye),
            alpha=torch.linalg.solve_triangular(L.mT, m.unsqueeze(-1), upper=True).squeeze(-1),
            B=0.5 * (B + B.mT),
        )
        new = copy.copy(self)
        new._cache = cache
        new._fitted = True  # an unfitted classifier is the prior: conditioned, it has data
        new.fit_info = {**self.fit_info, "conditioned_on": int(X.shape[0])}
        return new

    # botorch's GPyTorchModel and ApproximateGPyTorchModel order the arguments differently; this
    # follows the latter, the class this one derives from.
    def posterior(  # type: ignore[override]
        self,
        X: Tensor,
        output_indices: list[int] | None = None,
        observation_noise: bool | Tensor = False,
        posterior_transform: PosteriorTransform | None = None,
        **kwargs: Any,
    ) -> NormalMarginals | GPyTorchPosterior:
        """The posterior of the latent ``f`` at ``X`` (``batch x q x d``).

        Computed from the cached factors (as :meth:`latent`), the prior mean included (a
        physics-informed or transfer model's), so it is what every acquisition function reads:
        at ``q = 1`` the marginals (:class:`~bothrow.models.base.NormalMarginals`), exactly
        :meth:`latent`'s; for ``q > 1`` a ``GPyTorchPosterior`` of the joint posterior of the
        ``q`` points (covariance ``k_XX + K_XZ B K_ZX``). It
        equals gpytorch's variational posterior (``ApproximateGPyTorchModel.posterior``) of the
        same GP, plus the prior mean.

        Raises:
            NotImplementedError: For ``output_indices`` or ``observation_noise`` (one latent
                output, Bernoulli outcomes).
        """
        _latent_only(self, output_indices, observation_noise)
        X = as_tensor(X)
        if X.ndim < 2:
            raise InvalidInput(f"posterior needs X of shape (batch, q, d), got {tuple(X.shape)}")
        mean, var, covar = self._moments(X, joint=X.shape[-2] > 1)
        posterior: NormalMarginals | GPyTorchPosterior
        if covar is None:
            posterior = NormalMarginals(mean, var)
        else:
            posterior = GPyTorchPosterior(MultivariateNormal(mean, to_linear_operator(covar)))
        if posterior_transform is None:
            return posterior
        out = posterior_transform(posterior)
        if not isinstance(out, (NormalMarginals, GPyTorchPosterior)):
            raise NotImplementedError(f"{posterior_transform!r} gives a {type(out).__name__}")
        return out

    def probability(self, X: Tensor) -> Tensor:
        """``Phi(mu / sqrt(1 + sigma^2))`` at ``X`` (``batch x d``), differentiable."""
        mu, sd = self.latent(X)
        return probit_probability(mu, sd)

    def interval(self, X: Tensor, level: float = 0.9) -> tuple[Tensor, Tensor]:
        """Equal-tailed credible band of ``P(success) = Phi(f)`` at ``X`` (``batch x d``)."""
        if not 0.0 < float(level) < 1.0:
            raise InvalidInput(f"level={level!r} is outside (0, 1)")
        z = NormalDist().inv_cdf(0.5 + float(level) / 2.0)
        mu, sd = self.latent(X)
        return normal_cdf(mu - z * sd), normal_cdf(mu + z * sd)

    def sample_path(
        self, generator: torch.Generator, num_features: int = 1024
    ) -> Callable[[Tensor], Tensor]:
        """Draw one posterior function sample ``f ~ q(f)`` as a deterministic function of ``X``.

        Matheron's rule (Wilson et al. 2020), as in botorch's ``draw_matheron_paths`` for a
        variational GP: a prior path from ``num_features`` random Fourier features of the
        fitted kernel (Matern-5/2: Student-t frequencies with 5 degrees of freedom), plus the
        kernel-weighted correction that makes it match ``u ~ q(u)`` at the inducing points.
        Written against the cached factors, so evaluating the path costs two small products
        (botorch's own path runs through gpytorch's lazy kernels, ~100x slower here).

        Args:
            generator: Source of the sample's randomness.
            num_features: Number of random Fourier features of the prior path.

        Returns:
            ``path(X)``: the sampled latent at ``X`` (``batch x d``), shape ``batch``,
            differentiable in ``X``.
        """
        paths = self.sample_paths(generator, 1, num_features)

        def path(X: Tensor) -> Tensor:
            return paths(X)[..., 0]

        return path

    def sample_paths(
        self,
        generator: torch.Generator,
        n: int,
        num_features: int = 1024,
        precision: torch.dtype = torch.float64,
    ) -> Callable[..., Tensor]:
        """Draw ``n`` posterior function samples at once (:meth:`sample_path`'s, batched).

        Args:
            generator: Source of the samples' randomness.
            n: Number of draws.
            num_features: Random Fourier features of each draw's prior path.
            precision: The dtype the residual is evaluated in (``torch.float32``: about twice
                as fast, within about 1e-4 of the draws' spread); the draws themselves, and the
                returned latents, are double precision either way.

        Returns:
            ``paths(X, which=None)``: every draw at every point of ``X`` (``batch x d``),
            shape ``batch x n``; with ``which`` (``batch`` integers) the draw ``which[i]`` at
            ``X[i]`` alone, shape ``batch``. Differentiable in ``X``. Where the prior mean's
            draws say where a miss lands (the physics-informed model), ``paths.classes(X)``
            gives every draw's latent and the share of its misses that land short, both
            ``batch x n``, in one pass.
        """
        c = self._cache
        d = self.dim
        f64 = torch.float64
        z = torch.randn(n, num_features, d, generator=generator, dtype=f64)
        if c["matern"]:
            # Student-t(5) frequencies: a normal scaled by 1/sqrt(Gamma(5/2, rate 5/2)).
            chi2 = (torch.randn(n, num_features, 5, generator=generator, dtype=f64) ** 2).sum(-1)
            z = z / torch.sqrt(chi2 / 5.0).unsqueeze(-1)
        omega = z / c["lengthscale"].reshape(1, 1, d)  # n x F x d
        phase = 2.0 * math.pi * torch.rand(n, num_features, generator=generator, dtype=f64)
        scale = torch.sqrt(2.0 * c["outputscale"] / num_features)
        theta = torch.randn(n, num_features, generator=generator, dtype=f64)
        eps = torch.randn(n, int(c["Z"].shape[0]), generator=generator, dtype=f64)
        kern = _matern52 if c["matern"] else _rbf
        Z, L = c["Z"], c["L"]
        # u - constant, u ~ q(u), for each draw: n x M.
        u = (L @ (c["m"].unsqueeze(-1) + c["Lq"] @ eps.mT)).mT
        sampled_mean = self.sample_prior_means(generator, n)
        # Each draw's prior path at the inducing points, n x M: cos(Z omega + phase) theta scale.
        prior_Z = torch.baddbmm(phase.unsqueeze(1), Z.expand(n, -1, -1), omega.mT).cos_()
        prior_Z = torch.bmm(prior_Z, (scale * theta).unsqueeze(-1)).squeeze(-1)
        weights = torch.cholesky_solve((u - prior_Z).mT, L).mT  # n x M

        p = precision
        omega_p, phase_p, theta_p = omega.to(p), phase.to(p), theta.to(p)
        Z_p, weights_p, scale_p = Z.to(p), weights.to(p), scale.to(p)
        ls_p, os_p = c["lengthscale"].to(p), c["outputscale"].to(p)

        def residual(flat: Tensor, which: Tensor | None) -> Tensor:
            """The draws' latent less the sampled prior mean at ``flat`` (``b x d``)."""
            x = flat.to(p)
            K = kern(x, Z_p, ls_p, os_p)  # b x M
            if which is None:
                f = scale_p * torch.cos(x @ omega_p.reshape(-1, d).mT + phase_p.reshape(1, -1))
                f = (f.reshape(-1, n, num_features) * theta_p).sum(-1) + K @ weights_p.mT
            else:
                w = which.reshape(-1)
                # Each draw's features on its own points (grouped), then back in order.
                order = torch.argsort(w)
                counts = torch.bincount(w, minlength=n).tolist()
                groups = x[order].split(counts)
                rff = torch.cat(
                    [
                        torch.cos(g @ omega_p[j].mT + phase_p[j]) @ theta_p[j]
                        for j, g in enumerate(groups)
                    ]
                )
                f = scale_p * torch.zeros_like(rff).index_put((order,), rff)
                f = f + (K * weights_p[w]).sum(-1)
            return f.to(flat.dtype) + c["constant"]

        def paths(X: Tensor, which: Tensor | None = None) -> Tensor:
            X = as_tensor(X)
            flat = X.reshape(-1, d)
            f = residual(flat, which)
            offset = sampled_mean(flat, which)
            if offset is not None:
                f = f + offset
            return f.reshape(*X.shape[:-1], n) if which is None else f.reshape(X.shape[:-1])

        split = getattr(sampled_mean, "split", None)
        if split is not None:

            def classes(X: Tensor) -> tuple[Tensor, Tensor]:
                X = as_tensor(X)
                flat = X.reshape(-1, d)
                offset, share = split(flat)
                f = residual(flat, None) + offset
                return f.reshape(*X.shape[:-1], n), share.reshape(*X.shape[:-1], n)

            # Where a miss lands, for models that know it (the ordinal information of a throw).
            setattr(paths, "classes", classes)  # noqa: B010
        return paths

    def sample_prior_means(
        self, generator: torch.Generator, n: int
    ) -> Callable[..., Tensor | None]:
        """``n`` draws of :meth:`prior_mean` (:meth:`sample_paths`), as ``mean(X, which)``.

        The plain classifier's prior mean is fixed (None), so the draws are all the same; a
        model whose prior mean is uncertain (the physics with unknown parameters) draws them.
        """
        del generator, n

        def mean(X: Tensor, which: Tensor | None = None) -> Tensor | None:
            p = self.prior_mean(X)
            return p if p is None or which is not None else p.unsqueeze(-1)

        return mean

    def __repr__(self) -> str:
        n = self.train_inputs[0].shape[0]
        return f"GPClassifier(dim={self.dim}, n={n}, fitted={self._fitted})"


#: Priors of a :class:`TransferGP`'s residual: its constant starts at 0 (no change), and the
#: output scale keeps its wide prior, as a change may turn successes into misses.
TRANSFER_PRIORS = GPPriors(mean=(0.0, 1.0))


class TransferGP(GPClassifier):
    """A GP classifier whose prior mean is another fitted model's posterior mean.

    After a change of the cell the old model still knows most of the problem (where the bucket
    is, how the throw scales with the context); the new GP is fitted on the changed cell's
    throws only and learns the residual, the difference between the two cells, on the probit
    scale. A Thompson sample (:meth:`sample_path`) draws the residual and keeps the base's mean.

    Args:
        dim: Input dimension.
        base: The fitted model whose posterior mean is the prior mean (frozen).
        **options: The options of :class:`GPClassifier` (``max_inducing``, ``kernel``,
            ``maxiter``, ``warm_maxiter``).
    """

    priors = TRANSFER_PRIORS

    def __init__(self, dim: int, base: SuccessModel, **options: Any) -> None:
        super().__init__(dim, **options)
        self.base = base

    def prior_mean(self, X: Tensor) -> Tensor:
        """The base model's posterior mean of the latent at ``X`` (``batch x d``)."""
        return self.base.latent(X)[0]

    def fitted(self, X: Tensor, y: Tensor, seed: int = 0, side: Tensor | None = None) -> TransferGP:
        """Fit the residual to ``X``, ``y`` (see :meth:`GPClassifier.fitted`); the base stays."""
        X, y = self._check_data(X, y)
        del side

        def make(gp: _LatentGP) -> GPClassifier:
            return TransferGP(self.dim, self.base, **self.options(), _gp=gp)

        new = self._fit_into(make, X, y, seed)
        assert isinstance(new, TransferGP)
        return new


def _added_rows(old: Tensor, new: Tensor) -> int:
    """Rows of ``new`` after the last row of ``old`` (all of them when it is not in ``new``).

    The training data only grows at its end (a window drops rows at its start), so these are
    the outcomes added since the model fitted on ``old``.
    """
    if old.shape[0] == 0 or old.shape[1] != new.shape[1]:
        return int(new.shape[0])
    hits = torch.nonzero((new == old[-1]).all(-1)).flatten()
    return int(new.shape[0]) if hits.numel() == 0 else int(new.shape[0]) - 1 - int(hits[-1])


@torch.no_grad()
def _project(prev: _LatentGP, new: _LatentGP) -> None:
    """Set ``new``'s whitened ``q(u)`` to ``prev``'s posterior at ``new``'s inducing points.

    Both must share hyper-parameters. With ``L L^T = K_ZZ``: ``m = L^-1 (mu - c)`` and
    ``S = L^-1 Sigma L^-T``.
    """
    prev.eval()
    new.eval()
    strategy = new.variational_strategy
    Z = strategy.inducing_points
    q = prev(Z)
    mu = q.mean
    sigma = q.covariance_matrix
    K = new.covar_module(Z).to_dense()
    eye = torch.eye(Z.shape[0], dtype=Z.dtype)
    L = torch.linalg.cholesky(K + strategy.jitter_val * eye)
    c = new.mean_module(Z)
    m_w = torch.linalg.solve_triangular(L, (mu - c).unsqueeze(-1), upper=False).squeeze(-1)
    A = torch.linalg.solve_triangular(L, sigma, upper=False)
    S_w = torch.linalg.solve_triangular(L, A.mT, upper=False)
    S_w = 0.5 * (S_w + S_w.mT)
    chol, info = torch.linalg.cholesky_ex(S_w + 1e-8 * eye)
    if int(info) != 0:
        # Numerically indefinite projection: fall back to a diagonal approximation.
        chol = torch.diag(S_w.diagonal().clamp_min(1e-6).sqrt())
    dist = strategy._variational_distribution
    dist.variational_mean.copy_(m_w)
    dist.chol_variational_covar.copy_(chol)


_GH_X, _GH_W = (
    torch.as_tensor(a, dtype=torch.float64) for a in np.polynomial.hermite.hermgauss(20)
)


def _matern52_parts(r2: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Matern-5/2 factors at squared distances ``r2``.

    Returns ``1 + sqrt5 r + 5/3 r^2``, ``1 + sqrt5 r`` and ``exp(-sqrt5 r)``; the unit-scale
    kernel is the first times the last.
    """
    r = r2.clamp_min(1e-30).sqrt()
    s5r = math.sqrt(5.0) * r
    poly = 1.0 + s5r
    return poly + (5.0 / 3.0) * r2.clamp_min(0.0), poly, torch.exp(-s5r)


def _sq_dist(A: Tensor, B: Tensor) -> Tensor:
    """Squared distances between the rows of ``A`` and of ``B`` (as one product)."""
    return (A * A).sum(-1, keepdim=True) - 2.0 * A @ B.mT + (B * B).sum(-1).unsqueeze(-2)


def _sum_to(g: Tensor, shape: torch.Size) -> Tensor:
    """``g`` summed over the leading dimensions that broadcasting added to ``shape``."""
    while g.ndim > len(shape):
        g = g.sum(0)
    return g


class _Matern52(torch.autograd.Function):
    """``outputscale * k(A, B)`` for inputs already divided by the lengthscales.

    The kernel's gradient is written out, ``dk/d(r^2) = -(5/6) (1 + sqrt5 r) exp(-sqrt5 r)``:
    one pass over the ``n1 x n2`` matrix where autograd would take one per operation.
    """

    @staticmethod
    def forward(ctx: Any, A: Tensor, B: Tensor, outputscale: Tensor) -> Tensor:
        full, poly, e = _matern52_parts(_sq_dist(A, B))
        ctx.save_for_backward(A, B, outputscale, full, poly, e)
        return outputscale * full * e

    @staticmethod
    @once_differentiable
    def backward(ctx: Any, g: Tensor) -> tuple[Tensor | None, ...]:
        A, B, outputscale, full, poly, e = ctx.saved_tensors
        G = g * poly * e * (-(5.0 / 6.0) * outputscale)  # d loss / d r^2
        gA = gB = g_os = None
        if ctx.needs_input_grad[0]:
            gA = _sum_to(2.0 * (G.sum(-1, keepdim=True) * A - G @ B), A.shape)
        if ctx.needs_input_grad[1]:
            gB = _sum_to(2.0 * (G.sum(-2).unsqueeze(-1) * B - G.mT @ A), B.shape)
        if ctx.needs_input_grad[2]:
            g_os = (g * full * e).sum().reshape(outputscale.shape)
        return gA, gB, g_os


def _matern52(X1: Tensor, X2: Tensor, lengthscale: Tensor, outputscale: Tensor) -> Tensor:
    """Scaled ARD Matern-5/2 kernel matrix ``n1 x n2`` (gpytorch's ``MaternKernel(nu=2.5)``)."""
    A = X1 / lengthscale
    B = X2 / lengthscale
    if torch.is_grad_enabled() and any(t.requires_grad for t in (A, B, outputscale)):
        return _Matern52.apply(A, B, outputscale)
    full, _, e = _matern52_parts(_sq_dist(A, B))
    return outputscale * full * e


def _rbf(X1: Tensor, X2: Tensor, lengthscale: Tensor, outputscale: Tensor) -> Tensor:
    """Scaled ARD squared-exponential kernel matrix ``n1 x n2``."""
    r2 = _sq_dist(X1 / lengthscale, X2 / lengthscale)
    return outputscale * torch.exp(-0.5 * r2.clamp_min(0.0))


def _kernel_fn(gp: _LatentGP) -> Any:
    return _matern52 if isinstance(gp.covar_module.base_kernel, MaternKernel) else _rbf


def _whitened_terms(L: Tensor, m: Tensor, Lq: Tensor) -> tuple[Tensor, Tensor]:
    """The whitened posterior ``q(v) = N(m, Lq Lq^T)`` as ``K_ZZ = L L^T``-space factors.

    ``alpha = L^-T m`` and the symmetric ``C = L^-T (Lq Lq^T - I) L^-1``, so that at inputs
    with cross-covariances ``k = K(Z, x)`` the latent mean is ``c + k^T alpha`` and the
    variance ``k(x, x) + k^T C k``: one ``M x M`` matrix for every input, where the
    whitened form solves ``L^-1 k`` for each.
    """
    eye = torch.eye(L.shape[-1], dtype=L.dtype)
    Linv = torch.linalg.solve_triangular(L, eye, upper=False)
    C = Linv.mT @ (Lq @ Lq.mT - eye) @ Linv
    return Linv.mT @ m, 0.5 * (C + C.mT)


class _QuadDiag(torch.autograd.Function):
    """``diag(K^T C K)`` for a symmetric ``C`` (``M x M``) and ``K`` (``M x n``).

    The backward reuses the forward's ``C K``: ``dK = 2 (C K) diag(g)`` and
    ``dC = K diag(g) K^T``, one ``M x M x n`` product where autograd would take two.
    """

    @staticmethod
    def forward(ctx: Any, K: Tensor, C: Tensor) -> Tensor:
        P = C @ K
        ctx.save_for_backward(K, P)
        return (K * P).sum(0)

    @staticmethod
    @once_differentiable
    def backward(ctx: Any, g: Tensor) -> tuple[Tensor | None, Tensor | None]:
        K, P = ctx.saved_tensors
        gK = 2.0 * P * g if ctx.needs_input_grad[0] else None
        gC = (K * g) @ K.mT if ctx.needs_input_grad[1] else None
        return gK, gC


def _inducing_factors(gp: _LatentGP, X: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """The factors every pass over the throws starts from.

    Returns:
        ``L`` with ``L L^T = K_ZZ`` (jittered), ``K(Z, X)`` (``M x n``), the lengthscales and
        the output scale.
    """
    strategy = gp.variational_strategy
    Z = strategy.inducing_points
    kern = _kernel_fn(gp)
    ls = gp.covar_module.base_kernel.lengthscale
    os_ = gp.covar_module.outputscale
    eye = torch.eye(Z.shape[0], dtype=Z.dtype)
    L = torch.linalg.cholesky(kern(Z, Z, ls, os_) + strategy.jitter_val * eye)
    return L, kern(Z, X, ls, os_), ls, os_


def _negative_elbo(*args: Any) -> Tensor:
    """``-_elbo(*args)``, the loss a fit minimises."""
    return -_elbo(*args)


def _elbo(
    gp: _LatentGP,
    X: Tensor,
    y: Tensor,
    offset: Tensor | None = None,
    weights: Tensor | None = None,
    n_data: int | None = None,
) -> Tensor:
    """Per-throw ELBO plus log prior of the hyper-parameters (gpytorch's ``VariationalELBO``).

    The same objective gpytorch's ``VariationalELBO`` computes for this model (whitened
    ``q(u)``, 20-point Gauss-Hermite expectation of ``log Phi``, priors divided by ``n``),
    written as a few dense products because gpytorch's lazy tensors cost milliseconds per call
    at these sizes. On a minibatch, ``weights`` (one per row of ``X``) weight the rows' log
    likelihoods and ``n_data`` is the size of the training set they stand for.
    """
    L, Kzx, ls, os_ = _inducing_factors(gp, X)
    M = L.shape[0]
    dist = gp.variational_strategy._variational_distribution
    m = dist.variational_mean
    Lq = dist.chol_variational_covar.tril()
    c = gp.mean_module.constant
    alpha, C = _whitened_terms(L, m, Lq)
    mean = c + Kzx.mT @ alpha
    if offset is not None:
        mean = mean + offset
    var = (os_ + _QuadDiag.apply(Kzx, C)).clamp_min(1e-10)
    sign = 2.0 * y - 1.0
    f = mean.unsqueeze(-1) + math.sqrt(2.0) * var.sqrt().unsqueeze(-1) * _GH_X
    per_throw = torch.special.log_ndtr(sign.unsqueeze(-1) * f) @ _GH_W
    total = per_throw.sum() if weights is None else per_throw @ weights
    loglik = total / math.sqrt(math.pi)
    kl = 0.5 * ((Lq * Lq).sum() + (m * m).sum() - M - torch.log(Lq.diagonal() ** 2).sum())
    log_prior = gp.priors.log_prior(ls, os_, c)
    return (loglik - kl + log_prior) / (X.shape[0] if n_data is None else n_data)


def _expected_loglik(mean: Tensor, var: Tensor, sign: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """``sum_i E[log Phi(sign_i f_i)]`` for ``f_i ~ N(mean_i, var_i)``, and its gradients.

    The Gauss-Hermite expectation of :func:`_elbo`; returns the sum and its derivatives in
    each ``mean_i`` and each ``var_i``.
    """
    with torch.enable_grad():
        mean = mean.detach().requires_grad_(True)
        var = var.detach().requires_grad_(True)
        f = mean.unsqueeze(-1) + math.sqrt(2.0) * var.sqrt().unsqueeze(-1) * _GH_X
        total = (torch.special.log_ndtr(sign.unsqueeze(-1) * f) @ _GH_W).sum() / math.sqrt(math.pi)
        g_mean, g_var = torch.autograd.grad(total, (mean, var))
    return total.detach(), g_mean, g_var


@torch.no_grad()
def _exact_q_steps(
    gp: _LatentGP, X: Tensor, y: Tensor, offset: Tensor | None, steps: int
) -> dict[str, Any]:
    r"""Natural-gradient steps of the whitened ``q(v) = N(m, S)`` on every throw, in place.

    The kernel's hyper-parameters and the constant are held, so each throw's latent is
    ``f_i = c + o_i + a_i^T v`` plus independent noise of variance ``k_ii - a_i^T a_i``,
    ``a_i = L^-1 K(Z, x_i)``, and the ELBO is a function of ``(m, S)`` alone. With ``g_i`` and
    ``h_i`` its data term's derivatives in the marginal mean and variance of ``f_i``, the
    natural-gradient step of size 1 (Khan & Lin 2017; Salimbeni et al. 2018) is

    .. math:: S^{-1} \leftarrow I + \sum_i (-2 h_i)\, a_i a_i^T, \qquad
        m \leftarrow m + S\,\big(\textstyle\sum_i g_i a_i - m\big),

    a Newton step with the expected curvature (``h_i <= 0``: the probit's log is concave). A
    step that lowers the ELBO is halved in the natural parameters (twice at most), else the
    steps stop. Each step costs two ``M x M x n`` products: no gradient of the kernel.

    Returns:
        ``exact_steps`` (the steps taken) and ``exact_gain`` (the ELBO's rise, per throw).
    """
    L, Kzx, _, os_ = _inducing_factors(gp, X)
    M = L.shape[0]
    eye = torch.eye(M, dtype=L.dtype)
    A = torch.linalg.solve_triangular(L, Kzx, upper=False)  # M x n
    rest = os_ - (A * A).sum(0)
    base = gp.mean_module.constant + (0.0 if offset is None else offset)
    sign = 2.0 * y - 1.0
    dist = gp.variational_strategy._variational_distribution

    def evaluate(m: Tensor, Lq: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        B = Lq.mT @ A
        var = (rest + (B * B).sum(0)).clamp_min(1e-10)
        total, g, h = _expected_loglik(base + A.mT @ m, var, sign)
        kl = 0.5 * ((Lq * Lq).sum() + (m * m).sum() - M - torch.log(Lq.diagonal() ** 2).sum())
        return total - kl, g, h

    m = dist.variational_mean.detach().clone()
    Lq = dist.chol_variational_covar.detach().tril()
    value, g, h = evaluate(m, Lq)
    first, taken = value, 0
    for _ in range(int(steps)):
        lam = eye + (A * (-2.0 * h).clamp_min(0.0)) @ A.mT
        R = torch.linalg.cholesky(0.5 * (lam + lam.mT))
        eta = lam @ m + (A @ g - m)  # the full step's lam @ m_new
        lam_old: Tensor | None = None  # the current precision, needed only to halve a step
        accepted = False
        for rho in (1.0, 0.5, 0.25):
            if rho == 1.0:
                R_r, eta_r = R, eta
            else:
                lam_old = torch.cholesky_inverse(Lq) if lam_old is None else lam_old
                lam_r = (1.0 - rho) * lam_old + rho * lam
                R_r = torch.linalg.cholesky(0.5 * (lam_r + lam_r.mT))
                eta_r = (1.0 - rho) * (lam_old @ m) + rho * eta
            m_new = torch.cholesky_solve(eta_r.unsqueeze(-1), R_r).squeeze(-1)
            S_new = torch.cholesky_inverse(R_r)
            Lq_new, info = torch.linalg.cholesky_ex(0.5 * (S_new + S_new.mT))
            if int(info) != 0:
                continue
            v_new, g_new, h_new = evaluate(m_new, Lq_new)
            if bool(torch.isfinite(v_new)) and v_new >= value:
                m, Lq, value, g, h, accepted = m_new, Lq_new, v_new, g_new, h_new, True
                break
        if not accepted:
            break
        taken += 1
    dist.variational_mean.copy_(m)
    dist.chol_variational_covar.copy_(Lq)
    return {"exact_steps": taken, "exact_gain": float(value - first) / max(int(X.shape[0]), 1)}


@torch.no_grad()
def _predictive_cache(gp: _LatentGP) -> dict[str, Any]:
    """Factors of the fitted posterior for fast queries (see :meth:`GPClassifier.latent`)."""
    strategy = gp.variational_strategy
    Z = strategy.inducing_points
    M = Z.shape[0]
    ls = gp.covar_module.base_kernel.lengthscale.detach().clone()
    os_ = gp.covar_module.outputscale.detach().clone()
    kern = _kernel_fn(gp)
    eye = torch.eye(M, dtype=Z.dtype)
    L = torch.linalg.cholesky(kern(Z, Z, ls, os_) + strategy.jitter_val * eye)
    dist = strategy._variational_distribution
    m = dist.variational_mean.detach()
    Lq = dist.chol_variational_covar.detach().tril()
    alpha, B = _whitened_terms(L, m, Lq)
    return {
        "Z": Z.detach().clone(),
        "lengthscale": ls,
        "outputscale": os_,
        "constant": gp.mean_module.constant.detach().clone(),
        "alpha": alpha,
        "B": B,
        "L": L,
        "m": m.clone(),
        "Lq": Lq.clone(),
        "matern": isinstance(gp.covar_module.base_kernel, MaternKernel),
    }
