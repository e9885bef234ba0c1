"""The array stages of ``drhc_env.core``: quadratic forms and formation errors, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import drhc_env
from drhc_env.core import quadratic, uncoupled, vehicle_errors
from drhc_env.network import LinkTable


def test_quadratic_by_hand() -> None:
    d = np.array([[1.0, 2.0], [-3.0, 0.5]])
    np.testing.assert_array_equal(quadratic(d, np.array([2.0, 1.0])), [6.0, 18.25])
    full = np.array([[2.0, 1.0], [1.0, 1.0]])  # 2a² + 2ab + b²
    np.testing.assert_array_equal(quadratic(d, full), [10.0, 15.25])


@settings(deadline=None, max_examples=40)
@given(
    rows=st.sampled_from([1, 2, 3, 5, 30, 257, 6144]),
    n=st.integers(1, 6),
    scale=st.sampled_from([1e-3, 1.0, 1e3]),
    seed=st.integers(0, 2**32 - 1),
)
def test_diagonal_quadratic_is_the_matmul_bit_for_bit(
    rows: int, n: int, scale: float, seed: int
) -> None:
    # The env once computed (d * d) @ w; its rewards and formation errors must not move.
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(rows, n)) * scale
    w = rng.random(n) * 3
    assert quadratic(d, w).tobytes() == ((d * d) @ w).tobytes()


@pytest.mark.parametrize("value", [np.inf, np.nan])
def test_quadratic_propagates_non_finite_states(value: float) -> None:
    d = np.array([[value, 0.0], [1.0, 1.0]])
    with np.errstate(invalid="ignore"):
        out = quadratic(d, np.array([0.0, 1.0]))
    assert np.isnan(out[0]) and out[1] == 1.0  # inf·0 is NaN: divergence stays visible


def _full(links: LinkTable, x: np.ndarray, s: np.ndarray) -> np.ndarray:
    return links.per_receiver(quadratic(links.differences(x) - links.offset, s))


@pytest.mark.parametrize("scale", [0.0, 1.0, 1e3, 1e149, 1e151, 1e200, np.inf, np.nan])
def test_uncoupled_formation_errors_are_those_of_the_full_sums(scale: float) -> None:
    env = drhc_env.parallel_env("crossing_6")  # S = 0: no formation cost
    links = env.links
    s = np.zeros(4)
    assert uncoupled(links, s) and not uncoupled(links, np.array([1.0, 0.0, 0.0, 0.0]))
    x = np.random.default_rng(0).normal(size=(links.n_vehicles, 4))
    x[2] *= scale  # a row far out (or non-finite): the shortcut must give way
    with np.errstate(over="ignore", invalid="ignore"):
        got = vehicle_errors(links, x, s, True)
        want = _full(links, x, s)
    assert got.tobytes() == want.tobytes()  # zeros, or the NaN of inf · 0 where it overflows
