"""How an action is chosen for a given context: each optimised over the action, context fixed."""

from bothrow.acquisition.base import (
    Acquisition,
    ProbabilityOfSuccess,
    optimize_action,
    optimize_actions,
)
from bothrow.acquisition.greedy import EpsilonGreedy, Greedy

__all__ = [
    "Acquisition",
    "EpsilonGreedy",
    "Greedy",
    "ProbabilityOfSuccess",
    "optimize_action",
    "optimize_actions",
]
