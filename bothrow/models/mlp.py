"""The paper's baseline: a multilayer perceptron classifier trained with Adam.

A faithful re-implementation in torch of scikit-learn's ``MLPClassifier`` defaults as the paper
used them: ReLU hidden layers (70, 80), a logistic output, Glorot-uniform initialisation, Adam
(learning rate 1e-3, betas 0.9/0.999, eps 1e-8), L2 penalty ``alpha = 1e-4`` on the weights
(``alpha / 2 * ||W||^2 / batch``), mini-batches of ``min(200, n)`` shuffled every epoch, at
most 200 epochs, stopping when the epoch loss has not improved by ``tol = 1e-4`` for 10
epochs, and a fresh initialisation at every fit (``warm_start=False``). The one deliberate
difference: inputs are the unit-cube coordinates, not raw SI values.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from botorch.models.deterministic import DeterministicModel
from torch import Tensor, nn

from bothrow.models.base import SuccessModel, as_tensor

__all__ = ["MLPModel"]


class MLPModel(DeterministicModel, SuccessModel):
    """A ReLU MLP classifier; its botorch posterior is the (deterministic) logit.

    Args:
        dim: Input dimension ``d_s + d_a``.
        hidden: Hidden layer widths; the paper's choice is ``(70, 80)``.
        learning_rate: Adam step size.
        alpha: L2 penalty on the weights.
        max_epochs: Epoch limit per fit.
        tol: Loss improvement that counts as progress.
        n_iter_no_change: Epochs without progress before stopping.
        batch_size: Mini-batch size cap (``min(batch_size, n)`` is used).

    Example:
        >>> import torch
        >>> X = torch.rand(200, 2, dtype=torch.float64)
        >>> y = (X[:, 0] > 0.5).double()
        >>> model = MLPModel(dim=2, hidden=(16,)).fitted(X, y, seed=0)
        >>> bool(model.probability(torch.tensor([[0.9, 0.5]])) > 0.5)
        True
    """

    name = "mlp"
    has_uncertainty = False

    def __init__(
        self,
        dim: int,
        hidden: Sequence[int] = (70, 80),
        learning_rate: float = 1e-3,
        alpha: float = 1e-4,
        max_epochs: int = 200,
        tol: float = 1e-4,
        n_iter_no_change: int = 10,
        batch_size: int = 200,
    ) -> None:
        super().__init__()
        self.dim = int(dim)
        self.hidden = tuple(int(h) for h in hidden)
        self.learning_rate = learning_rate
        self.alpha = alpha
        self.max_epochs = max_epochs
        self.tol = tol
        self.n_iter_no_change = n_iter_no_change
        self.batch_size = batch_size
        self._num_outputs = 1
        widths = (self.dim, *self.hidden, 1)
        layers: list[nn.Module] = []
        for i, (fan_in, fan_out) in enumerate(zip(widths[:-1], widths[1:], strict=True)):
            layers.append(nn.Linear(fan_in, fan_out, dtype=torch.float64))
            if i < len(widths) - 2:
                layers.append(nn.ReLU())
        self.net = nn.Sequential(*layers)
        self._fitted = False
        self.epochs_run = 0

    @property
    def is_fitted(self) -> bool:
        """Whether the network has been trained."""
        return self._fitted

    def forward(self, X: Tensor) -> Tensor:
        """Logit of the success probability, shape ``batch x 1``."""
        return self.net(X)

    def _linears(self) -> list[nn.Linear]:
        return [m for m in self.net if isinstance(m, nn.Linear)]

    def _initialise(self, generator: torch.Generator) -> None:
        # scikit-learn's Glorot-uniform rule with its factor 6 for non-logistic activations,
        # applied to weights and intercepts alike.
        for lin in self._linears():
            bound = math.sqrt(6.0 / (lin.in_features + lin.out_features))
            with torch.no_grad():
                lin.weight.copy_(
                    torch.rand(lin.weight.shape, generator=generator, dtype=torch.float64)
                    * 2
                    * bound
                    - bound
                )
                lin.bias.copy_(
                    torch.rand(lin.bias.shape, generator=generator, dtype=torch.float64) * 2 * bound
                    - bound
                )

    def fitted(self, X: Tensor, y: Tensor, seed: int = 0, side: Tensor | None = None) -> MLPModel:
        """Train a fresh network on ``X`` (``n x d``) and ``y`` (``n``); ``self`` is unchanged.

        A miss is a failure whatever its ``side`` (unused).
        """
        del side
        with torch.enable_grad():
            return self._train(X, y, seed)

    def _train(self, X: Tensor, y: Tensor, seed: int) -> MLPModel:
        X, y = as_tensor(X), as_tensor(y).reshape(-1)
        if X.ndim != 2 or X.shape[1] != self.dim or X.shape[0] != y.shape[0] or X.shape[0] == 0:
            raise ValueError(f"MLP fit needs X of shape (n, {self.dim}) and y of shape (n,)")
        model = MLPModel(
            self.dim,
            self.hidden,
            self.learning_rate,
            self.alpha,
            self.max_epochs,
            self.tol,
            self.n_iter_no_change,
            self.batch_size,
        )
        gen = torch.Generator().manual_seed(int(seed))
        model._initialise(gen)
        opt = torch.optim.Adam(
            model.net.parameters(), lr=self.learning_rate, betas=(0.9, 0.999), eps=1e-8, fused=True
        )
        n = X.shape[0]
        batch = min(self.batch_size, n)
        weights = [lin.weight for lin in model._linears()]
        loss_fn = nn.BCEWithLogitsLoss(reduction="sum")
        best, stale = math.inf, 0
        for epoch in range(self.max_epochs):
            perm = torch.randperm(n, generator=gen)
            total = torch.zeros((), dtype=torch.float64)
            for start in range(0, n, batch):
                idx = perm[start : start + batch]
                m = idx.shape[0]
                opt.zero_grad()
                loss = loss_fn(model.net(X[idx]).squeeze(-1), y[idx])
                (loss / m).backward()
                with torch.no_grad():
                    # The L2 term alpha / 2 * ||W||^2 / m, its gradient added by hand (cheaper
                    # than through autograd), and its value kept for the stopping rule.
                    penalty = torch.zeros((), dtype=torch.float64)
                    for w in weights:
                        w.grad.add_(w, alpha=self.alpha / m)  # type: ignore[union-attr]
                        penalty += (w * w).sum()
                    total += loss.detach() + 0.5 * self.alpha * penalty
                opt.step()
            epoch_loss = float(total) / n
            if not math.isfinite(epoch_loss):
                raise FloatingPointError(f"MLP loss is {epoch_loss} at epoch {epoch}")
            stale = stale + 1 if epoch_loss > best - self.tol else 0
            best = min(best, epoch_loss)
            model.epochs_run = epoch + 1
            if stale > self.n_iter_no_change:
                break
        model._fitted = True
        model.eval()
        return model

    def probability(self, X: Tensor) -> Tensor:
        """Mean success probability (the sigmoid of the logit), shape ``batch``."""
        return torch.sigmoid(self.net(as_tensor(X)).squeeze(-1))

    def latent(self, X: Tensor) -> tuple[Tensor, Tensor]:
        """The logit and a zero standard deviation (the MLP carries no uncertainty)."""
        f = self.net(as_tensor(X)).squeeze(-1)
        return f, torch.zeros_like(f)
