"""Uncertainty maps along the conveyor width: where the controller is sure and where it is not.

For a fitted :class:`~bothrow.controller.Controller` (any :class:`~bothrow.models.SuccessModel`),
:func:`uncertainty_map` evaluates, on a fine grid of contexts across the belt:

- the greedy action ``a*(s)`` (one batched optimisation, :meth:`Controller.best_many`);
- the mean success probability at ``a*(s)`` and, for a model with posterior uncertainty (the GP),
  its equal-tailed credible band (5-95% by default) and the latent standard deviation;
- heat maps over the context and each action dimension, the other action dimensions held at
  their greedy values, of the probability and of the band's width;
- when a ``truth`` is given (a simulator's success probability), the true probability at the
  same points and calibration numbers: mean absolute error and the band's coverage.

:func:`distance_map` is the paper's Fig. 5: the probability at the greedy action against the
distance from the bucket's near wall. :func:`save_map` writes a map as CSV + JSON, and
:func:`plot_map`, :func:`plot_heat` and :func:`plot_distance` draw it (matplotlib, imported
only when drawing).

The package has one module per concern: :mod:`bothrow.maps.compute` (the maps themselves),
:mod:`bothrow.maps.files` (CSV and JSON) and :mod:`bothrow.maps.plot` (figures); every public
name is importable from ``bothrow.maps``.

Example:
    >>> import numpy as np
    >>> from bothrow import Controller
    >>> ctrl = Controller.preset("paper", seed=0)
    >>> rng = np.random.default_rng(0)
    >>> for _ in range(40):
    ...     s = rng.uniform(-0.2, 0.2)
    ...     a = ctrl.space.action.sample(rng)
    ...     _ = ctrl.observe(s, a, int(a[1] > 0.07))
    >>> m = uncertainty_map(ctrl, n_contexts=11, n_action=5, n_heat_contexts=3)
    >>> m.probability.shape, m.has_uncertainty
    ((11,), False)
"""

from bothrow.maps.compute import (
    UNSURE_WIDTH,
    DistanceMap,
    Evaluation,
    HeatMap,
    Truth,
    UncertaintyMap,
    band_name,
    calibration,
    distance_map,
    evaluate,
    uncertainty_map,
)
from bothrow.maps.files import save_map
from bothrow.maps.plot import plot_distance, plot_heat, plot_map

__all__ = [
    "DistanceMap",
    "Evaluation",
    "UNSURE_WIDTH",
    "HeatMap",
    "Truth",
    "UncertaintyMap",
    "band_name",
    "calibration",
    "distance_map",
    "evaluate",
    "plot_distance",
    "plot_heat",
    "plot_map",
    "save_map",
    "uncertainty_map",
]
