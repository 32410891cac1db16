r"""The cycle-time model: how long a throw keeps the robot busy, learned from the log.

A throw's cycle time ``T(s, a)`` runs from the trigger to the robot ready for the next pick. The
motion law (:func:`bothrow.physics.cycle_time`) gives its form, but its numbers (speed and
acceleration limits, latencies, and on a real controller the zones, the settle time and the
program's own overhead) are known only to a data sheet's tolerance, while every throw *measures*
``T``: the robot reports it with its result, so the log holds one exact sample per throw. The
model therefore learns ``T`` from the log: an exact GP regression (botorch's ``SingleTaskGP``
with its default ARD RBF kernel and dimension-scaled lengthscale prior, standardised outcome) of
``log T`` over the joint unit cube, whose mean gives
``T_hat = exp(mu)`` and whose standard deviation says where ``T`` has not been measured.

``log T`` because cycle times are positive and a ratio between two moves matters, not their
difference; the measurements are nearly noise-free (only the release jitter of a drop), so a
few dozen throws pin the surface down.

Cost control, because the controller refits after every throw: the GP keeps at most
``max_points`` throws (the latest half of them, and an even stride through the earlier ones),
and its hyper-parameters are re-optimised only when the data have grown by ``refit_growth``
since the last optimisation (otherwise the previous hyper-parameters are conditioned on the new
data, one Cholesky factorisation).
"""

from __future__ import annotations

import logging
import warnings
from typing import Any

import numpy as np
import torch
from botorch.exceptions.warnings import OptimizationWarning
from botorch.fit import fit_gpytorch_mll
from botorch.models import SingleTaskGP
from botorch.models.transforms.outcome import Standardize
from botorch.optim.fit import fit_gpytorch_mll_scipy
from gpytorch.mlls import ExactMarginalLogLikelihood
from torch import Tensor

from bothrow.errors import InvalidInput
from bothrow.models.base import as_tensor

__all__ = ["CycleTimeModel"]

log = logging.getLogger(__name__)


class CycleTimeModel:
    """GP regression of the log cycle time over the joint unit cube (see the module docs).

    Args:
        dim: Joint input dimension ``d_s + d_a``.
        max_points: Throws the GP keeps at most.
        maxiter: L-BFGS-B iterations of a hyper-parameter optimisation.
        refit_growth: Re-optimise the hyper-parameters when the data have grown by this
            factor since the last optimisation.

    Example:
        >>> X = torch.rand(20, 4, dtype=torch.float64)
        >>> m = CycleTimeModel(4).fitted(X, 0.3 + X[:, 2], seed=0)
        >>> bool(torch.allclose(m.mean_time(X), 0.3 + X[:, 2], rtol=0.05))
        True
    """

    name = "cycle-gp"

    def __init__(
        self, dim: int, max_points: int = 256, maxiter: int = 100, refit_growth: float = 1.25
    ) -> None:
        if int(max_points) < 4:
            raise InvalidInput(f"max_points={max_points!r} must be >= 4")
        if not float(refit_growth) >= 1.0:
            raise InvalidInput(f"refit_growth={refit_growth!r} must be >= 1")
        self.dim = int(dim)
        self.max_points = int(max_points)
        self.maxiter = int(maxiter)
        self.refit_growth = float(refit_growth)
        self._gp: SingleTaskGP | None = None
        self._optimised_at = 0
        #: Number of throws the model was fitted on (before thinning to ``max_points``).
        self.n = 0

    @property
    def is_fitted(self) -> bool:
        """Whether the model has been fitted to data."""
        return self._gp is not None

    def _subset(self, n: int) -> np.ndarray:
        if n <= self.max_points:
            return np.arange(n)
        recent = self.max_points // 2
        older = np.linspace(0, n - recent - 1, self.max_points - recent).round().astype(int)
        return np.concatenate([np.unique(older), np.arange(n - recent, n)])

    def fitted(self, X: Tensor, T: Tensor, seed: int = 0) -> CycleTimeModel:
        """Return a model fitted to inputs ``X`` (``n x d``) and cycle times ``T`` (``n``, s).

        Rows whose ``T`` is NaN (a throw whose cell reported no cycle time) are left out.

        Raises:
            InvalidInput: For wrong shapes, a cycle time <= 0, or no cycle time at all.
        """
        X, T = as_tensor(X), as_tensor(T).reshape(-1)
        if X.ndim != 2 or X.shape[1] != self.dim or X.shape[0] != T.shape[0]:
            raise InvalidInput(
                f"cycle-time fit needs X of shape (n, {self.dim}) and T of shape (n,), got "
                f"{tuple(X.shape)} and {tuple(T.shape)}"
            )
        keep = ~torch.isnan(T)
        X, T = X[keep], T[keep]
        if T.numel() == 0:
            raise InvalidInput("no cycle times to fit: the cell reported none")
        if bool((T <= 0).any()) or not bool(torch.isfinite(T).all()):
            bad = T[(T <= 0) | ~torch.isfinite(T)][0]
            raise InvalidInput(f"cycle time {float(bad)!r} s must be finite and > 0")
        idx = torch.as_tensor(self._subset(T.shape[0]))
        train_X, train_Y = X[idx], torch.log(T[idx]).unsqueeze(-1)
        out = CycleTimeModel(self.dim, self.max_points, self.maxiter, self.refit_growth)
        out.n = int(T.shape[0])
        gp = SingleTaskGP(train_X, train_Y, outcome_transform=Standardize(m=1))
        old = self._gp
        grown = out.n >= self.refit_growth * max(self._optimised_at, 1)
        if old is not None and not grown:
            gp.covar_module.load_state_dict(old.covar_module.state_dict())
            gp.likelihood.load_state_dict(old.likelihood.state_dict())
            gp.mean_module.load_state_dict(old.mean_module.state_dict())
            out._optimised_at = self._optimised_at
        else:
            if old is not None:  # warm start from the last hyper-parameters
                gp.covar_module.load_state_dict(old.covar_module.state_dict())
            mll = ExactMarginalLogLikelihood(gp.likelihood, gp)
            with torch.random.fork_rng(), warnings.catch_warnings():
                torch.manual_seed(int(seed))
                warnings.simplefilter("ignore", OptimizationWarning)
                fit_gpytorch_mll(
                    mll,
                    optimizer=fit_gpytorch_mll_scipy,
                    optimizer_kwargs={"options": {"maxiter": self.maxiter}},
                )
            out._optimised_at = out.n
        gp.eval()
        gp.requires_grad_(False)  # predictions are differentiated in X only
        out._gp = gp
        out._cache()
        return out

    def _cache(self) -> None:
        """Factor the training covariance once: predictions are then two small products."""
        gp = self._gp
        assert gp is not None
        with torch.no_grad():
            X = gp.train_inputs[0]
            y = gp.train_targets
            K = gp.covar_module(X).to_dense() + gp.likelihood.noise * torch.eye(X.shape[0])
            L = torch.linalg.cholesky(K.to(torch.float64))
            resid = (y - gp.mean_module(X)).unsqueeze(-1)
            self._L = L
            self._alpha = torch.cholesky_solve(resid, L).squeeze(-1)
            tf: Any = gp.outcome_transform  # the Standardize given at construction
            self._loc, self._scale = float(tf.means.reshape(())), float(tf.stdvs.reshape(()))

    def log_time(self, X: Tensor) -> tuple[Tensor, Tensor]:
        """Posterior mean and standard deviation of ``log T`` at ``X`` (``b x d``), each ``b``.

        Differentiable in ``X``.

        Raises:
            InvalidInput: Before the first fit.
        """
        gp = self._gp
        if gp is None:
            raise InvalidInput("the cycle-time model has not been fitted yet")
        # The exact GP predictive marginals (botorch's posterior builds the joint covariance
        # of the whole batch, quadratic in its size); a test compares the two.
        X = as_tensor(X)
        Xtr = gp.train_inputs[0]
        Ks = gp.covar_module(X, Xtr).to_dense()
        mean = gp.mean_module(X) + Ks @ self._alpha
        v = torch.linalg.solve_triangular(self._L, Ks.transpose(-1, -2), upper=False)
        prior = gp.covar_module(X, diag=True)
        var = (prior - (v * v).sum(dim=-2)).clamp_min(1e-12)
        return self._loc + self._scale * mean, self._scale * var.sqrt()

    def mean_time(self, X: Tensor) -> Tensor:
        """Predicted cycle time ``exp(mu)`` at ``X`` (``b x d``), s, shape ``b``."""
        return torch.exp(self.log_time(X)[0])

    def __repr__(self) -> str:
        return f"CycleTimeModel(n={self.n}, max_points={self.max_points})"
