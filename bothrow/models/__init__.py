"""Success-probability models over the joint unit cube, all botorch ``Model`` objects."""

from bothrow.models.base import SuccessModel
from bothrow.models.mlp import MLPModel

__all__ = ["MLPModel", "SuccessModel"]
