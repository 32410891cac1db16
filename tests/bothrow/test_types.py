import numpy as np
import pytest

from bothrow import InvalidInput, Outcome


def test_outcomes_compare_by_code():
    assert Outcome(1, "rim-in") == Outcome.SUCCESS
    assert Outcome(0, "short") != Outcome.SUCCESS
    assert Outcome.UNKNOWN.known is False
    assert Outcome.SUCCESS.succeeded and not Outcome.FAILURE.succeeded


@pytest.mark.parametrize(
    "label, code",
    [
        (1, 1),
        (0, 0),
        (True, 1),
        (False, 0),
        (1.0, 1),
        (np.int64(0), 0),
        (None, -1),
        (-1, -1),
        ("success", 1),
        ("FAILURE", 0),
        ("unknown", -1),
    ],
)
def test_from_label(label, code):
    assert Outcome.from_label(label).code == code


@pytest.mark.parametrize("label", [2, 0.5, "maybe", [1], float("nan")])
def test_from_label_rejects(label):
    with pytest.raises(InvalidInput, match="not a label"):
        Outcome.from_label(label)


def test_bad_code_and_frozen_details():
    with pytest.raises(InvalidInput, match="code 3"):
        Outcome(3)
    r = Outcome(1, "direct", {"x": 0.3})
    with pytest.raises(TypeError):
        r.details["x"] = 1.0  # type: ignore[index]
