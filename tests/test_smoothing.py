"""The warm-started exponential smoothing shared by ``horizon evaluate`` and the service."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from horizon.smoothing import (
    DEFAULT_SMOOTHING,
    SmoothingError,
    exponential_smoothing,
    smoothing_weight,
)

finite = st.floats(-10.0, 10.0, allow_nan=False)


def test_alpha_one_half_or_more_is_the_textbook_average() -> None:
    out = exponential_smoothing([[0.0, 1.0], [1.0, 1.0], [1.0, 3.0]], alpha=0.5)
    np.testing.assert_allclose(out, [[0.0, 1.0], [0.5, 1.0], [0.75, 2.0]])
    np.testing.assert_allclose(exponential_smoothing([1.0, 2.0], alpha=1.0), [1.0, 2.0])


def test_a_small_alpha_is_a_running_mean_then_exponential() -> None:
    # alpha 0.25: weights 1, 1/2, 1/3, 1/4, then 1/4 for good.
    out = exponential_smoothing([4.0, 0.0, 8.0, 0.0, 4.0], alpha=0.25)
    mean4 = (4.0 + 0.0 + 8.0 + 0.0) / 4
    np.testing.assert_allclose(out, [4.0, 2.0, 4.0, mean4, 0.25 * 4.0 + 0.75 * mean4])
    assert [smoothing_weight(0.25, n) for n in range(6)] == [1.0, 0.5, 1 / 3, 0.25, 0.25, 0.25]


@given(st.lists(finite, min_size=1, max_size=30), st.floats(0.01, 1.0))
def test_output_is_causal_and_within_the_inputs_seen(values: list[float], alpha: float) -> None:
    out = exponential_smoothing(values, alpha)
    for t in range(len(values)):
        assert min(values[: t + 1]) - 1e-9 <= out[t] <= max(values[: t + 1]) + 1e-9
        np.testing.assert_allclose(exponential_smoothing(values[: t + 1], alpha), out[: t + 1])


@given(finite, st.integers(1, 40), st.floats(0.01, 1.0))
def test_a_constant_is_left_alone(value: float, n: int, alpha: float) -> None:
    np.testing.assert_allclose(exponential_smoothing([value] * n, alpha), value, atol=1e-12)


def test_bad_alpha_is_a_clear_error() -> None:
    assert 0.0 < DEFAULT_SMOOTHING <= 1.0
    for alpha in (0.0, -0.1, 1.5, float("nan"), float("inf")):
        with pytest.raises(SmoothingError, match="alpha"):
            exponential_smoothing([1.0], alpha=alpha)
    with pytest.raises(SmoothingError, match="seen"):
        smoothing_weight(0.5, -1)
    assert exponential_smoothing(np.zeros((0, 2)), 0.1).shape == (0, 2)
