"""How an action is chosen for a given context: each optimised over the action, context fixed."""

from bothrow.acquisition.bald import BALD, ProbitBALD, bald_information
from bothrow.acquisition.base import (
    Acquisition,
    ProbabilityOfSuccess,
    optimize_action,
    optimize_actions,
)
from bothrow.acquisition.ei import (
    ExpectedImprovement,
    ProbabilityEI,
    expected_probability_improvement,
)
from bothrow.acquisition.greedy import EpsilonGreedy, Greedy
from bothrow.acquisition.ids import InformationDirected, InformationRatio
from bothrow.acquisition.thompson import PathSample, ThompsonOrGreedy, ThompsonSampling
from bothrow.acquisition.ucb import LatentUCB, LowerConfidenceBound, UpperConfidenceBound

__all__ = [
    "BALD",
    "Acquisition",
    "EpsilonGreedy",
    "ExpectedImprovement",
    "Greedy",
    "InformationDirected",
    "InformationRatio",
    "LatentUCB",
    "LowerConfidenceBound",
    "PathSample",
    "ProbabilityEI",
    "ProbabilityOfSuccess",
    "ProbitBALD",
    "ThompsonOrGreedy",
    "ThompsonSampling",
    "UpperConfidenceBound",
    "bald_information",
    "expected_probability_improvement",
    "optimize_action",
    "optimize_actions",
]
