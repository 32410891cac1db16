import math

import numpy as np
import pytest

from bothrow.drift import BernoulliCusum, false_alarm_bound, false_alarm_rate
from bothrow.errors import InvalidInput


def _stream(rng, p, n):
    return (rng.random(n) < p).astype(int)


def test_llr_matches_the_hand_computed_ratio():
    cusum = BernoulliCusum(odds_ratio=0.25, clip=0.01)
    p = 0.9
    p1 = 0.25 * 0.9 / (0.1 + 0.25 * 0.9)
    assert cusum.llr(p, 1) == pytest.approx(math.log(p1 / p), abs=1e-12)
    assert cusum.llr(p, 0) == pytest.approx(math.log((1 - p1) / (1 - p)), abs=1e-12)
    # A miss the model was sure of weighs at most log(1 / odds_ratio).
    assert cusum.llr(1.0, 0) < math.log(4.0)


@pytest.mark.parametrize("p", [0.97, 0.8, 0.5], ids=["p97", "p80", "p50"])
def test_no_alarm_on_a_stationary_stream_drawn_from_the_predictions(p):
    rng = np.random.default_rng(1)
    alarms, throws = false_alarm_rate(np.full(5000, p), rng)
    assert throws == 5000
    assert alarms == 0


def test_a_drop_in_success_is_detected_soon_after_the_change_with_its_evidence():
    rng = np.random.default_rng(2)
    cusum = BernoulliCusum(warmup=0)
    before = _stream(rng, 0.95, 500)
    after = _stream(rng, 0.5, 200)
    found = [
        cusum.update(seq, 0.95, int(r))
        for seq, r in enumerate(np.concatenate([before, after]), start=1)
    ]
    alarms = [d for d in found if d is not None]
    assert alarms, "the change went undetected"
    first = alarms[0]
    assert 500 < first.seq <= 540
    assert 480 <= first.change_seq <= first.seq
    assert first.statistic > first.threshold
    assert first.misses > first.expected_misses
    assert first.throws == first.seq - first.change_seq + 1 or first.throws <= first.seq
    assert set(first.evidence()) >= {"seq", "change_seq", "statistic", "misses"}
    assert "change detected at throw" in first.describe()


def test_throws_without_a_prediction_or_before_the_warmup_are_not_tested():
    cusum = BernoulliCusum(warmup=50)
    for seq in range(1, 200):
        assert cusum.update(seq, 0.99, 0, model_n=10) is None
        assert cusum.update(seq, None, 0, model_n=100) is None
    assert cusum.statistic == 0.0
    assert any(cusum.update(seq, 0.99, 0, model_n=100) for seq in range(200, 220))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"odds_ratio": 1.5},
        {"odds_ratio": (0.25, 1.5)},
        {"odds_ratio": ()},
        {"threshold": 0},
        {"clip": 0.6},
        {"warmup": -1},
        {"warmup": 1.5},
    ],
    ids=["odds", "bank-odds", "bank-empty", "threshold", "clip", "warmup", "warmup-float"],
)
def test_bad_settings_are_refused(kwargs):
    with pytest.raises(InvalidInput, match=next(iter(kwargs))):
        BernoulliCusum(**kwargs)


def test_an_unknown_outcome_is_refused():
    with pytest.raises(InvalidInput, match="outcome"):
        BernoulliCusum(warmup=0).update(1, 0.5, -1)


@pytest.mark.parametrize("p", [0.95, 0.7], ids=["p95", "p70"])
def test_the_false_alarm_bound_holds_and_is_not_vacuous_at_a_low_threshold(p):
    # At h = 3 alarms are frequent enough to count: the measured count stays below the bound,
    # and the bound is within a small factor of it (the overshoot over h is what it loses).
    rng = np.random.default_rng(3)
    stream = np.full(20_000, p)
    alarms, _ = false_alarm_rate(stream, rng, threshold=3.0)
    bound = false_alarm_bound(stream, threshold=3.0)
    assert alarms <= bound <= 8 * alarms
    # Never above n e^-h a test (a bank of two: 2 n e^-h), and throws without a prediction
    # are not counted.
    assert false_alarm_bound(stream) <= stream.size * math.exp(-9.0)
    assert false_alarm_bound(stream, odds_ratio=(0.25, 0.05)) <= 2 * stream.size * math.exp(-9.0)
    assert false_alarm_bound([None, float("nan")]) == 0.0


def _first_alarm(cusum, p, outcomes):
    for seq, r in enumerate(outcomes, start=1):
        found = cusum.update(seq, p, int(r))
        if found is not None:
            return found
    return None


@pytest.mark.parametrize("after", [0.3, 0.85], ids=["sharp", "mild"])
def test_a_bank_alarms_with_its_first_test_and_names_it(after):
    rng = np.random.default_rng(4)
    outcomes = np.concatenate([_stream(rng, 0.97, 300), _stream(rng, after, 300)])
    bank = _first_alarm(BernoulliCusum((0.25, 0.05), warmup=0), 0.97, outcomes)
    singles = [_first_alarm(BernoulliCusum(o, warmup=0), 0.97, outcomes) for o in (0.25, 0.05)]
    assert bank is not None and bank.seq > 300
    # Each test runs on its own until the first alarm: the bank's is the earlier one's.
    first = min((d for d in singles if d is not None), key=lambda d: d.seq)
    assert (bank.seq, bank.change_seq, bank.odds_ratio) == (
        first.seq,
        first.change_seq,
        first.odds_ratio,
    )
    # A sharp drop is caught first by the sharp alternative, a mild one by the mild.
    assert bank.odds_ratio == (0.05 if after < 0.5 else 0.25)


def test_a_banks_bound_is_the_sum_of_its_tests():
    p = np.random.default_rng(5).uniform(0.6, 0.99, 2000)
    bank = false_alarm_bound(p, odds_ratio=(0.25, 0.05))
    parts = [false_alarm_bound(p, odds_ratio=o) for o in (0.25, 0.05)]
    assert bank == pytest.approx(sum(parts), rel=1e-12)
    assert BernoulliCusum((0.25, 0.05)).odds_ratio == (0.25, 0.05)
    assert BernoulliCusum().odds_ratio == 0.25 and BernoulliCusum().odds_ratios == (0.25,)
