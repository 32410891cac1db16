"""Success-probability models over the joint unit cube, all botorch ``Model`` objects."""

from bothrow.models.base import SuccessModel
from bothrow.models.cycle import CycleTimeModel
from bothrow.models.gp import GPClassifier
from bothrow.models.mlp import MLPModel

__all__ = ["CycleTimeModel", "GPClassifier", "MLPModel", "SuccessModel"]
