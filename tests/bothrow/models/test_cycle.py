"""The cycle-time model: a GP regression of log T that learns a cycle-time surface."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bothrow.errors import InvalidInput
from bothrow.models.cycle import CycleTimeModel
from bothrow.space import wide_space
from sims.motion import ThrowMove


def _throws(n, seed=0):
    """Joint unit-cube inputs of the wide box and their cycle times under the motion law."""
    space = wide_space()
    rng = np.random.default_rng(seed)
    S, A = space.context.sample(rng, n), space.action.sample(rng, n)
    T = ThrowMove().cycle_time(A[:, 1], A[:, 2], A[:, 0], 0.085)
    return torch.as_tensor(space.joint_unit(S, A)), torch.as_tensor(T)


def test_it_learns_the_motion_laws_cycle_time():
    X, T = _throws(120)
    model = CycleTimeModel(4).fitted(X, T, seed=0)
    Xt, Tt = _throws(200, seed=1)
    rel = (model.mean_time(Xt) / Tt - 1.0).abs()
    assert float(rel.median()) < 0.02 and float(rel.max()) < 0.15


def test_the_fast_predictive_equals_botorchs_posterior():
    X, T = _throws(40)
    model = CycleTimeModel(4).fitted(X, T, seed=0)
    Xt, _ = _throws(7, seed=2)
    mean, std = model.log_time(Xt)
    post = model._gp.posterior(Xt)
    torch.testing.assert_close(mean, post.mean.squeeze(-1), atol=1e-8, rtol=0)
    torch.testing.assert_close(std, post.variance.squeeze(-1).sqrt(), atol=1e-8, rtol=0)


def test_rows_without_a_cycle_time_are_left_out_and_refits_reuse_hyperparameters():
    X, T = _throws(30)
    T[::3] = float("nan")
    model = CycleTimeModel(4, refit_growth=2.0).fitted(X, T, seed=0)
    assert model.n == 20
    grown = model.fitted(*_throws(33), seed=0)
    # 33 < 2 x 20: the hyper-parameters are conditioned on, not re-optimised.
    assert grown._optimised_at == 20
    torch.testing.assert_close(
        grown._gp.covar_module.lengthscale,
        model._gp.covar_module.lengthscale,
    )
    assert model.fitted(*_throws(45), seed=0)._optimised_at == 45


def test_thinning_keeps_the_latest_throws():
    model = CycleTimeModel(4, max_points=8)
    idx = model._subset(20)
    assert len(idx) == 8 and idx[-4:].tolist() == [16, 17, 18, 19] and idx[0] == 0


@pytest.mark.parametrize(
    ("T", "match"),
    [([float("nan")] * 3, "reported none"), ([0.3, -0.1, 0.2], "must be finite and > 0")],
    ids=["none", "negative"],
)
def test_bad_cycle_times_are_clear_errors(T, match):
    X = torch.rand(3, 4, dtype=torch.float64)
    with pytest.raises(InvalidInput, match=match):
        CycleTimeModel(4).fitted(X, torch.tensor(T, dtype=torch.float64))


def test_an_unfitted_model_refuses_predictions():
    with pytest.raises(InvalidInput, match="not been fitted"):
        CycleTimeModel(4).log_time(torch.rand(2, 4, dtype=torch.float64))
