"""botorch's ``t_batch_mode_transform`` for ``q = 1``, typed for subclasses' ``forward``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

from botorch.acquisition import AcquisitionFunction
from botorch.utils.transforms import t_batch_mode_transform
from torch import Tensor

__all__ = ["one_point_batches"]

_A = TypeVar("_A", bound=AcquisitionFunction)


def one_point_batches(forward: Callable[[_A, Tensor], Tensor]) -> Callable[[_A, Tensor], Tensor]:
    """Decorate an acquisition function's ``forward`` to take ``b x 1 x d`` batches.

    botorch's ``t_batch_mode_transform(expected_q=1)``: a ``1 x d`` or ``d`` input gains its
    batch dimensions, a ``q`` other than 1 is refused, and the output is checked to be ``b``.
    botorch types the decorated method's ``self`` as any ``AcquisitionFunction``, which a
    subclass's ``forward`` is not; this wrapper keeps the subclass's type.
    """
    decorator = t_batch_mode_transform(expected_q=1)
    return cast(Callable[[_A, Tensor], Tensor], decorator(cast(Any, forward)))
