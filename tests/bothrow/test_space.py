import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bothrow import ActionSpace, ContextSpace, InvalidInput, Space, paper_space

SPACE = paper_space()
A = SPACE.action


def test_paper_preset_bounds():
    assert SPACE.context.names == ("s",)
    assert SPACE.context.lower == (-0.2,) and SPACE.context.upper == (0.2,)
    assert A.names == ("t", "y", "z")
    assert A.lower == (0.060, 0.04, 0.04) and A.upper == (0.110, 0.10, 0.09)
    assert A.units == ("s", "m", "m")
    assert SPACE.dim == 4
    assert SPACE.context_columns == [0] and SPACE.action_columns == [1, 2, 3]


def test_unit_round_trip_and_corners():
    np.testing.assert_allclose(A.to_unit(A.lower_array), [0, 0, 0])
    np.testing.assert_allclose(A.to_unit(A.upper_array), [1, 1, 1])
    x = np.array([0.085, 0.07, 0.065])
    np.testing.assert_allclose(A.from_unit(A.to_unit(x)), x, atol=1e-15)
    np.testing.assert_allclose(A.to_unit(x), [0.5, 0.5, 0.5], atol=1e-12)


@pytest.mark.parametrize(
    "bad, needle",
    [
        ([0.2, 0.07, 0.06], "t=0.2"),
        ([0.08, 0.03, 0.06], "y=0.03"),
        ([0.08, 0.07, 0.5], "z=0.5"),
        ([float("nan"), 0.07, 0.06], "not finite"),
        ([0.08, float("inf"), 0.06], "not finite"),
        ([0.08, 0.07], "shape"),
        ([[0.08, 0.07, 0.06]], "shape"),
        ("fast", "not numeric"),
        (None, "not numeric"),
        ([0.08, "a", 0.06], "not numeric"),
    ],
    ids=["t-high", "y-low", "z-high", "nan", "inf", "short", "2d", "string", "none", "mixed"],
)
def test_action_validation_names_value(bad, needle):
    with pytest.raises(InvalidInput, match=needle):
        A.validate(bad)


def test_error_names_bound():
    with pytest.raises(InvalidInput, match=r"\[0.06, 0.11\] s"):
        A.validate([0.2, 0.07, 0.06])


def test_context_scalar_and_batch():
    assert SPACE.context.validate(0.1).shape == (1,)
    assert SPACE.context.validate_batch([0.1, -0.1, 0.0]).shape == (3, 1)
    with pytest.raises(InvalidInput, match="row 1"):
        SPACE.context.validate_batch([0.1, 0.3])


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(finite, st.just(math.nan), st.just(math.inf)), min_size=3, max_size=3))
def test_validate_accepts_exactly_the_box(values):
    x = np.array(values)
    inside = bool(
        np.all(np.isfinite(x)) and np.all(x >= A.lower_array) and np.all(x <= A.upper_array)
    )
    if inside:
        np.testing.assert_array_equal(A.validate(x), x)
    else:
        with pytest.raises(InvalidInput):
            A.validate(x)
    assert A.contains(x) == inside


@settings(max_examples=200, deadline=None)
@given(st.lists(finite, min_size=0, max_size=6).filter(lambda v: len(v) != 3))
def test_wrong_length_always_rejected(values):
    with pytest.raises(InvalidInput, match="shape"):
        A.validate(values)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0, 1), min_size=3, max_size=3))
def test_from_unit_lands_in_box(u):
    assert A.contains(A.from_unit(np.array(u)))


def test_box_rejects_bad_definitions():
    with pytest.raises(InvalidInput, match="lower < upper"):
        ActionSpace(("t",), (1.0,), (0.5,), ("s",))
    with pytest.raises(InvalidInput, match="one name"):
        ContextSpace(("s", "m"), (0.0,), (1.0,), ("m",))
    with pytest.raises(InvalidInput, match="unique"):
        ContextSpace(("s", "s"), (0.0, 0.0), (1.0, 1.0), ("m", "m"))


def test_space_description_round_trip():
    assert Space.from_description(SPACE.describe()) == SPACE
    with pytest.raises(InvalidInput):
        Space.from_description({"context": []})


def test_richer_context_space_works_without_code_changes():
    ctx = ContextSpace(("s", "mass"), (-0.3, 0.01), (0.3, 0.2), ("m", "kg"))
    space = Space(ctx, A)
    X = space.joint_unit([[0.0, 0.1]], [[0.085, 0.07, 0.065]])
    assert X.shape == (1, 5)
    with pytest.raises(InvalidInput, match="mass=0.5"):
        space.joint_unit([[0.0, 0.5]], [[0.085, 0.07, 0.065]])


def test_sample_is_seeded_and_in_bounds():
    a = A.sample(np.random.default_rng(3), 100)
    b = A.sample(np.random.default_rng(3), 100)
    np.testing.assert_array_equal(a, b)
    A.validate_batch(a)
