r"""Bayesian active learning by disagreement for a probit GP (Houlsby et al. 2011).

The mutual information between the outcome at ``x`` and the latent function,

.. math::

    I(x) = h\left(\Phi\left(\frac{\mu}{\sqrt{\sigma^2 + 1}}\right)\right)
        - \frac{C}{\sqrt{\sigma^2 + C^2}} \exp\left(-\frac{\mu^2}{2 (\sigma^2 + C^2)}\right),
    \qquad C = \sqrt{\pi \ln 2 / 2},

in bits, with ``h`` the binary entropy: the first term is the predictive entropy, the second
Houlsby's closed-form approximation of the expected entropy given ``f`` (``h(Phi(f))`` is
approximated by ``exp(-f^2 / (pi ln 2))``).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from botorch.acquisition import AcquisitionFunction
from torch import Tensor

from bothrow._batch import one_point_batches
from bothrow.acquisition.base import Policy
from bothrow.models.base import SuccessModel, latent_moments

__all__ = ["BALDPolicy", "ProbitBALD", "bald_information"]

_C = math.sqrt(math.pi * math.log(2.0) / 2.0)


def _binary_entropy_bits(p: Tensor) -> Tensor:
    p = p.clamp(1e-12, 1.0 - 1e-12)
    return -(p * torch.log2(p) + (1.0 - p) * torch.log2(1.0 - p))


def bald_information(mean: Tensor, std: Tensor) -> Tensor:
    """Houlsby's closed-form BALD information (bits) for latent marginals ``N(mean, std^2)``.

    The approximation can dip a hair below zero where ``std`` is small; mutual information
    cannot, so it is clamped at zero.
    """
    var = std * std
    # Phi(mean / sqrt(1 + var)), grouped as the published BALD runs computed it (the shared
    # probit_probability rounds differently in the last bits and so would move their optimum).
    p = 0.5 * torch.erfc(-mean / torch.sqrt(2.0 * (1.0 + var)))
    expected = _C / torch.sqrt(var + _C**2) * torch.exp(-mean * mean / (2.0 * (var + _C**2)))
    return (_binary_entropy_bits(p) - expected).clamp_min(0.0)


class ProbitBALD(AcquisitionFunction):
    """BALD information at ``X`` (``b x 1 x d``), shape ``b``.

    Args:
        model: A fitted :class:`~bothrow.models.SuccessModel` with uncertainty.
    """

    def __init__(self, model: SuccessModel) -> None:
        super().__init__(model=model)

    @one_point_batches
    def forward(self, X: Tensor) -> Tensor:
        """Evaluate the information at each of the ``b`` points."""
        mean, std = latent_moments(self.model, X)
        return bald_information(mean, std)


class BALDPolicy(Policy):
    """Throw where the outcome is most informative about the success map (pure exploration).

    Args:
        num_restarts: L-BFGS-B starts.
        raw_samples: Random candidates screened for the starts.
    """

    name = "bald"
    scale = None

    def __init__(self, num_restarts: int = 8, raw_samples: int = 256) -> None:
        super().__init__(num_restarts, raw_samples)

    def function(
        self, model: SuccessModel, contexts: Tensor, rng: np.random.Generator
    ) -> AcquisitionFunction:
        """:class:`ProbitBALD` of ``model``."""
        return ProbitBALD(model)


#: :class:`BALDPolicy` under its earlier name, importable for code written against it (the
#: policy; botorch's acquisition functions have names of their own).
BALD = BALDPolicy
