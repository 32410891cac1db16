r"""Change detection: has the cell stopped behaving as the model predicts?

Every recorded throw carries the deciding model's predicted success probability ``p`` for the
action thrown. While the cell is the one the model learnt, an outcome is a draw of
``Bernoulli(p)``; after a change (a slower gripper release, a moved bucket) the throws the model
trusts fail more often than it says. :class:`BernoulliCusum` tests this sequentially: Page's
CUSUM of the log-likelihood ratio of each outcome under the model (``H0``) against a model
whose odds of success are ``odds_ratio`` times smaller (``H1``),

.. math::

    p_1 = \frac{\theta p}{1 - p + \theta p}, \qquad
    \ell = r \log\frac{p_1}{p} + (1 - r) \log\frac{1 - p_1}{1 - p}, \qquad
    S_k = \max(0, S_{k-1} + \ell_k),

and raises an alarm when :math:`S_k > h`. The throw after the last time ``S`` was 0 is the
estimate of the first changed throw. A miss the model was sure of weighs most (at most
:math:`\log(1/\theta)`), a success it expected weighs little, and throws the model had no view
on weigh nothing in expectation.

The test trusts no prediction beyond ``[clip, 1 - clip]``: a sparse GP can be more confident
than the cell's irreducible misses warrant, and a CUSUM fed an overconfident model alarms on a
stationary cell. Before the model has been fitted on ``warmup`` throws (since the start, or
since the last adaptation) its predictions are not tested at all.

False alarms: under ``H0`` (each outcome a draw of ``Bernoulli(p)`` at predictions in
``[clip, 1 - clip]``) :math:`e^{S}` is a martingale during an excursion of ``S`` above 0, and
an excursion can only start with a miss, at height :math:`\ell_0 = \log\frac{1-p_1}{1-p}`.
By Ville's inequality it reaches ``h`` with probability at most :math:`e^{\ell_0 - h}`, so the
expected number of false alarms over a stream of throws is at most

.. math::

    \sum_k (1 - p_k)\, e^{\ell_0(p_k) - h} = e^{-h} \sum_k (1 - p_{1,k}) \le n\, e^{-h},

which :func:`false_alarm_bound` computes for a stream of predictions: at ``h`` =
:data:`DEFAULT_THRESHOLD` = 9 at most 1.23 per 10,000 throws whatever the predictions, and
:math:`e^{-9}(1 - p_1)` a throw (0.21 per 10,000 at ``p`` = 0.95) on a model that is sure of
its throws. :func:`false_alarm_rate` measures the rate by simulation on streams drawn from a
model's own predictions; ``bothrow study drift`` reports both on its stationary throws
(docs/studies/drift.md).

Example:
    >>> import numpy as np
    >>> cusum = BernoulliCusum(warmup=0)
    >>> rng = np.random.default_rng(0)
    >>> alarms = [cusum.update(seq, 0.95, int(rng.random() < 0.3)) for seq in range(1, 101)]
    >>> first = next(a for a in alarms if a is not None)
    >>> first.seq < 30
    True
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, TypeGuard, cast

import numpy as np

from bothrow.errors import InvalidInput

__all__ = [
    "ADAPTATIONS",
    "DEFAULT_ADAPT",
    "DEFAULT_CLIP",
    "DEFAULT_ODDS_RATIO",
    "DEFAULT_THRESHOLD",
    "DEFAULT_WARMUP",
    "BernoulliCusum",
    "Detection",
    "false_alarm_bound",
    "false_alarm_rate",
]

#: Odds ratio of the alternative: a change that makes success four times less likely in odds.
#: A bank (``(0.25, 0.05)``, :class:`BernoulliCusum`) alarms sooner after a large change but made
#: more misses in the drift study, so the default stays one test (docs/studies/drift.md).
DEFAULT_ODDS_RATIO: float | tuple[float, ...] = 0.25
#: Alarm threshold ``h`` on the CUSUM statistic (log-likelihood ratio units).
DEFAULT_THRESHOLD = 9.0
#: Predictions are clipped to ``[clip, 1 - clip]`` before the test.
DEFAULT_CLIP = 0.03
#: Throws a model must have been fitted on before its predictions are tested.
DEFAULT_WARMUP = 100
#: What the loop does after a detected change (see :func:`bothrow.loop.run`).
ADAPTATIONS = ("transfer", "window", "none")
#: The adaptation the loop uses by default.
DEFAULT_ADAPT = "transfer"


@dataclass(frozen=True)
class Detection:
    """A detected change and its evidence.

    Args:
        seq: The throw whose outcome raised the alarm.
        change_seq: Estimated first changed throw (after the CUSUM was last 0).
        statistic: The CUSUM statistic at the alarm.
        threshold: The threshold it crossed.
        throws: Tested throws from ``change_seq`` to ``seq``.
        misses: Misses among them.
        expected_misses: Misses the model predicted for them (sum of ``1 - p``).
        odds_ratio: The alternative's odds ratio.
    """

    seq: int
    change_seq: int
    statistic: float
    threshold: float
    throws: int
    misses: int
    expected_misses: float
    odds_ratio: float

    def evidence(self) -> dict[str, Any]:
        """The detection as JSON-ready data."""
        return asdict(self)

    def describe(self) -> str:
        """One line for a person."""
        return (
            f"change detected at throw {self.seq} (from about throw {self.change_seq}): "
            f"{self.misses} misses in {self.throws} throws where the model expected "
            f"{self.expected_misses:.1f} (CUSUM {self.statistic:.1f} > {self.threshold:.1f})"
        )


def _check(name: str, value: float, low: float, high: float) -> float:
    v = float(value)
    if not low < v < high:
        raise InvalidInput(f"{name}={value!r} must be in ({low}, {high})")
    return v


class BernoulliCusum:
    """Page's CUSUM on outcomes against the model's predicted success probabilities.

    With several alternatives (``odds_ratio`` a sequence) it is a bank of CUSUMs, one per
    alternative, run side by side on the same outcomes; the first to cross the threshold raises
    the alarm, and all restart from 0. A mild alternative (1/4) gathers the evidence of a change
    that costs a few stones in a hundred; a sharp one (1/20) alarms after three or four misses the
    model was sure of, where the mild one needs about eight. The false-alarm bound of the bank is
    the sum of its tests' (:func:`false_alarm_bound`). The default is the mild test alone: in the
    drift study the bank's earlier alarms made the physics-informed preset's restarts miss more.

    Args:
        odds_ratio: Odds ratio of the alternative, in (0, 1), or a sequence of them (a bank).
        threshold: Alarm threshold ``h`` (> 0) of each test.
        clip: Predictions are clipped to ``[clip, 1 - clip]``, in (0, 0.5).
        warmup: Throws a model must have been fitted on (counted from the last reset) before
            its predictions are tested.
    """

    def __init__(
        self,
        odds_ratio: float | Sequence[float] = DEFAULT_ODDS_RATIO,
        threshold: float = DEFAULT_THRESHOLD,
        clip: float = DEFAULT_CLIP,
        warmup: int = DEFAULT_WARMUP,
    ) -> None:
        ratios = _odds_ratios(odds_ratio)
        #: The alternatives' odds ratios, one per test of the bank.
        self.odds_ratios = ratios
        #: The odds ratio as given: a number, or the bank's tuple.
        self.odds_ratio: float | tuple[float, ...] = ratios if _is_bank(odds_ratio) else ratios[0]
        self.threshold = _check("threshold", threshold, 0.0, math.inf)
        self.clip = _check("clip", clip, 0.0, 0.5)
        if isinstance(warmup, bool) or int(warmup) != warmup or int(warmup) < 0:
            raise InvalidInput(f"warmup={warmup!r} must be an integer >= 0")
        self.warmup = int(warmup)
        self.reset()

    def reset(self) -> None:
        """Forget the evidence (after an adaptation, or to start afresh)."""
        m = len(self.odds_ratios)
        #: Each test's statistic.
        self.statistics = [0.0] * m
        self._since: list[int | None] = [None] * m
        self._throws = [0] * m
        self._misses = [0] * m
        self._expected = [0.0] * m

    @property
    def statistic(self) -> float:
        """The largest of the tests' statistics (0 when none holds evidence)."""
        return max(self.statistics)

    def llr(self, p: float, outcome: int, odds_ratio: float | None = None) -> float:
        """Log-likelihood ratio of one outcome (1 success, 0 miss) at prediction ``p``.

        Against ``odds_ratio`` (the first test's alternative by default).
        """
        theta = self.odds_ratios[0] if odds_ratio is None else float(odds_ratio)
        p = min(max(float(p), self.clip), 1.0 - self.clip)
        p1 = theta * p / (1.0 - p + theta * p)
        return math.log(p1 / p) if outcome else math.log((1.0 - p1) / (1.0 - p))

    def update(self, seq: int, p: float | None, outcome: int, model_n: int = 0) -> Detection | None:
        """Add one throw's outcome; returns the detection when this throw raises the alarm.

        After an alarm every test restarts from 0.

        Args:
            seq: The throw's sequence number.
            p: The deciding model's predicted success probability (None: no prediction, the
                throw is skipped).
            outcome: 1 success, 0 miss (an unknown outcome must not be passed).
            model_n: Throws the deciding model was fitted on (since the last reset); below
                ``warmup`` the throw is skipped.
        """
        if p is None or not math.isfinite(float(p)) or int(model_n) < self.warmup:
            return None
        if outcome not in (0, 1):
            raise InvalidInput(f"outcome={outcome!r} must be 1 (success) or 0 (miss)")
        expected = 1.0 - min(max(float(p), self.clip), 1.0 - self.clip)
        for i, theta in enumerate(self.odds_ratios):
            s = self.statistics[i] + self.llr(p, outcome, theta)
            if s <= 0.0:
                self.statistics[i], self._since[i] = 0.0, None
                self._throws[i], self._misses[i], self._expected[i] = 0, 0, 0.0
                continue
            if self._since[i] is None:
                self._since[i] = int(seq)
            self.statistics[i] = s
            self._throws[i] += 1
            self._misses[i] += int(outcome == 0)
            self._expected[i] += expected
        # The test furthest over the threshold raises the alarm.
        i = max(range(len(self.odds_ratios)), key=lambda j: self.statistics[j])
        if self.statistics[i] <= self.threshold:
            return None
        since = self._since[i]
        assert since is not None
        detection = Detection(
            seq=int(seq),
            change_seq=int(since),
            statistic=float(self.statistics[i]),
            threshold=self.threshold,
            throws=self._throws[i],
            misses=self._misses[i],
            expected_misses=float(self._expected[i]),
            odds_ratio=self.odds_ratios[i],
        )
        self.reset()
        return detection


def _is_bank(odds_ratio: Any) -> TypeGuard[Sequence[Any]]:
    """Whether ``odds_ratio`` names several alternatives (a bank), not one."""
    return isinstance(odds_ratio, Sequence) and not isinstance(odds_ratio, str)


def _odds_ratios(odds_ratio: float | Sequence[float]) -> tuple[float, ...]:
    """The alternatives of a test or bank, each checked to lie in (0, 1)."""
    if _is_bank(odds_ratio):
        if len(odds_ratio) == 0:
            raise InvalidInput("odds_ratio=() names no alternative")
        return tuple(_check("odds_ratio", r, 0.0, 1.0) for r in odds_ratio)
    return (_check("odds_ratio", cast(float, odds_ratio), 0.0, 1.0),)


def false_alarm_rate(
    p: np.ndarray, rng: np.random.Generator, repeats: int = 1, **cusum: Any
) -> tuple[int, int]:
    """False alarms of a :class:`BernoulliCusum` on outcomes drawn from the predictions themselves.

    The stream of predictions ``p`` is replayed ``repeats`` times with fresh outcomes
    ``r ~ Bernoulli(p)`` (the model is right), counting the alarms.

    Args:
        p: Predicted success probabilities of a stream of throws, shape ``n``.
        rng: Source of the outcomes.
        repeats: Replays of the stream.
        **cusum: Options of :class:`BernoulliCusum` (``warmup`` is 0 here).

    Returns:
        ``(alarms, throws)`` over all replays.
    """
    p = np.asarray(p, dtype=np.float64).reshape(-1)
    alarms = 0
    for _ in range(int(repeats)):
        test = BernoulliCusum(**{**cusum, "warmup": 0})
        outcomes = (rng.random(p.shape[0]) < p).astype(int)
        for i, (pi, ri) in enumerate(zip(p, outcomes, strict=True)):
            alarms += test.update(i + 1, float(pi), int(ri)) is not None
    return alarms, int(repeats) * int(p.shape[0])


def false_alarm_bound(
    p: np.ndarray,
    odds_ratio: float | Sequence[float] = DEFAULT_ODDS_RATIO,
    threshold: float = DEFAULT_THRESHOLD,
    clip: float = DEFAULT_CLIP,
) -> float:
    r"""Upper bound on the expected false alarms of a :class:`BernoulliCusum` over a stream.

    An excursion of the statistic above 0 starts only with a miss, at
    :math:`\ell_0 = \log\frac{1 - p_1}{1 - p}`, and :math:`e^S` is a martingale under the model
    (outcomes drawn from predictions in ``[clip, 1 - clip]``; a sharper prediction, clipped,
    only makes it a supermartingale), so by Ville's inequality it reaches ``threshold`` with
    probability at most :math:`e^{\ell_0 - h}`. Summed over the throws:
    :math:`e^{-h} \sum_k (1 - p_k) e^{\ell_0(p_k)}`, at most ``len(p) * exp(-threshold)``. A
    bank alarms when any of its tests does, so its bound is the sum of theirs (at most
    ``m * len(p) * exp(-threshold)`` for ``m`` tests).

    Args:
        p: Predicted success probabilities of the throws, shape ``n`` (None or NaN entries are
            throws without a prediction, never tested).
        odds_ratio: The test's alternative, or the bank's (see :class:`BernoulliCusum`).
        threshold: The test's threshold ``h``.
        clip: The test's clipping of the predictions.

    Returns:
        The bound on the expected number of alarms over the stream.
    """
    test = BernoulliCusum(odds_ratio, threshold, clip, warmup=0)
    q = np.asarray([np.nan if v is None else v for v in np.ravel(p)], dtype=np.float64)
    q = q[np.isfinite(q)]
    c = np.clip(q, test.clip, 1.0 - test.clip)
    total = 0.0
    for theta in test.odds_ratios:
        p1 = theta * c / (1.0 - c + theta * c)
        # (1 - p) times the start of an excursion, e^{l0} = (1 - p1) / (1 - p_clipped).
        total += float(np.sum((1.0 - q) * (1.0 - p1) / (1.0 - c)))
    return total * math.exp(-test.threshold)
