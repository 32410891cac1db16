"""Built-in controller presets (see :meth:`bothrow.Controller.preset`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from bothrow.acquisition.greedy import EpsilonGreedy, Greedy
from bothrow.controller import Controller, register_preset
from bothrow.models.mlp import MLPModel
from bothrow.space import Space

__all__: list[str] = []


@register_preset("paper")
def _paper(
    space: Space,
    seed: int | np.random.Generator | None,
    refit_every: int,
    epsilon: float = 0.1,
    hidden: tuple[int, ...] = (70, 80),
    **kwargs: Any,
) -> Controller:
    """The paper's method: MLP (70, 80), epsilon-greedy, L-BFGS-B greedy from 20 random starts."""
    greedy = Greedy(num_restarts=20, raw_samples=None)
    return Controller(
        space,
        MLPModel(space.dim, hidden=hidden, **kwargs),
        EpsilonGreedy(epsilon, greedy),
        refit_every=refit_every,
        seed=seed,
        greedy=greedy,
        name="paper",
    )
