"""The derivative-free action search (``maxiter=0``) and its tolerance's scale."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import Tensor

from bothrow import Controller
from bothrow.acquisition import IDSPolicy
from bothrow.acquisition.base import LOCAL_TOLERANCE, optimize_actions
from bothrow.acquisition.ids import DrawIndexed
from bothrow.errors import InvalidInput
from bothrow.models import GPClassifier
from bothrow.models.base import normal_cdf

T64 = torch.float64


class DeepLatent:
    """A latent far inside its success region: ``8 - 40 |a - c|^2`` (``d_s = 1``, ``d_a = 2``).

    ``gain_scale`` is set per instance; ``points`` counts the evaluations.
    """

    def __init__(self, gain_scale=None) -> None:
        self.gain_scale = gain_scale
        self.points = 0
        self.centre = torch.tensor([0.35, 0.6], dtype=T64)

    def __call__(self, X: Tensor) -> Tensor:
        X = X.squeeze(-2)
        self.points += X.shape[0]
        return 8.0 - 40.0 * ((X[:, 1:] - self.centre) ** 2).sum(-1)


def _search(acqf: DeepLatent) -> Tensor:
    contexts = torch.tensor([[0.5]], dtype=T64)
    return optimize_actions(
        acqf, contexts, 2, np.random.default_rng(3), num_restarts=2, raw_samples=64, maxiter=0
    )[0]


def test_a_search_measured_on_the_probability_stops_once_the_probability_is_flat():
    on_latent, on_probability = DeepLatent(), DeepLatent(normal_cdf)
    a_latent, a_prob = _search(on_latent), _search(on_probability)
    # Both throws succeed under the latent as surely as its best throw does.
    best = normal_cdf(torch.tensor(8.0, dtype=T64))
    for acqf, a in ((on_latent, a_latent), (on_probability, a_prob)):
        value = acqf(torch.cat([torch.tensor([0.5], dtype=T64), a]).reshape(1, 1, -1))
        assert float(best - normal_cdf(value)[0]) < LOCAL_TOLERANCE
    # The latent's search climbs towards the centre for rounds that change no probability.
    assert on_probability.points < 0.7 * on_latent.points
    assert float((a_latent - on_latent.centre).norm()) < float((a_prob - on_latent.centre).norm())


def test_a_draws_search_measures_its_progress_where_the_policy_says():
    model = GPClassifier(2)
    assert DrawIndexed(model, lambda X, which: X[:, 0], 2).gain_scale is None
    on_probability = DrawIndexed(model, lambda X, which: X[:, 0], 2, gain="probability")
    z = torch.tensor([-3.0, 0.0, 2.5], dtype=T64)
    assert torch.equal(on_probability.gain_scale(z), normal_cdf(z))
    assert Controller.preset("gp-phys", seed=0).acquisition.draw_gain == "latent"
    ctrl = Controller.preset("gp-phys:draw_gain=probability", seed=0)
    assert ctrl.acquisition.draw_gain == "probability"
    with pytest.raises(InvalidInput, match="gain='mean'"):
        DrawIndexed(model, lambda X, which: X[:, 0], 2, gain="mean")
    with pytest.raises(InvalidInput, match="draw_gain='mean'"):
        IDSPolicy(draw_gain="mean")
