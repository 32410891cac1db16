"""Policies: how an action is chosen for a given context, each optimised over the action.

A *policy* (:class:`Policy`) turns a fitted model and contexts into actions; each maximises a
botorch acquisition function (``function(model, contexts, rng)``) over the action with the
context held fixed. The policies' names end in ``Policy`` so that none reads like one of
botorch's acquisition functions (botorch's ``UpperConfidenceBound`` is a function of a
posterior; :class:`UCBPolicy` is the policy that maximises :class:`LatentUCB`). The names the
policies had before (``Acquisition``, ``Greedy``, ``EpsilonGreedy``, ``UpperConfidenceBound``,
``LowerConfidenceBound``, ``ThompsonSampling``, ``ExpectedImprovement``, ``BALD``,
``InformationDirected``) still import.
"""

from bothrow.acquisition.bald import BALD as BALD
from bothrow.acquisition.bald import BALDPolicy, ProbitBALD, bald_information
from bothrow.acquisition.base import Acquisition as Acquisition
from bothrow.acquisition.base import (
    Policy,
    ProbabilityOfSuccess,
    optimize_action,
    optimize_actions,
)
from bothrow.acquisition.ei import EIPolicy, ProbabilityEI, expected_probability_improvement
from bothrow.acquisition.ei import ExpectedImprovement as ExpectedImprovement
from bothrow.acquisition.greedy import EpsilonGreedy as EpsilonGreedy
from bothrow.acquisition.greedy import EpsilonGreedyPolicy, GreedyPolicy
from bothrow.acquisition.greedy import Greedy as Greedy
from bothrow.acquisition.ids import IDSPolicy, InformationRatio
from bothrow.acquisition.ids import InformationDirected as InformationDirected
from bothrow.acquisition.thompson import PathSample, ThompsonOrGreedy, ThompsonPolicy
from bothrow.acquisition.thompson import ThompsonSampling as ThompsonSampling
from bothrow.acquisition.ucb import LatentUCB, LCBPolicy, UCBPolicy
from bothrow.acquisition.ucb import LowerConfidenceBound as LowerConfidenceBound
from bothrow.acquisition.ucb import UpperConfidenceBound as UpperConfidenceBound

__all__ = [
    "BALDPolicy",
    "EIPolicy",
    "EpsilonGreedyPolicy",
    "GreedyPolicy",
    "IDSPolicy",
    "InformationRatio",
    "LCBPolicy",
    "LatentUCB",
    "PathSample",
    "Policy",
    "ProbabilityEI",
    "ProbabilityOfSuccess",
    "ProbitBALD",
    "ThompsonOrGreedy",
    "ThompsonPolicy",
    "UCBPolicy",
    "bald_information",
    "expected_probability_improvement",
    "optimize_action",
    "optimize_actions",
]
