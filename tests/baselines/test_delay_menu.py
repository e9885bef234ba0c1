import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from baselines.delay_menu import delay_menu, menu_shares


def test_bandwidth_3_menu_by_hand():
    # K/(δB) = 2: 2/σ1 + 2/σ2 ≤ 1 → minimal (3, 6), (4, 4), (6, 3)
    np.testing.assert_array_equal(delay_menu(2, 1000.0, 500.0, 1.0, 16), [[3, 6], [4, 4], [6, 3]])


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 3),
    need=st.floats(0.2, 3.0),
    dmax=st.integers(4, 9),
)
def test_menu_is_the_feasible_pareto_front_by_brute_force(n, need, dmax):
    try:
        menu = delay_menu(n, need * 100.0, 100.0, 1.0, dmax)
    except ValueError:
        assert n * need / dmax > 1  # not even the largest delays fit
        return
    feasible = [
        s
        for s in itertools.product(range(1, dmax + 1), repeat=n)
        if sum(need / v for v in s) <= 1 + 1e-9
    ]
    front = {
        s
        for s in feasible
        if not any(all(o <= v for o, v in zip(t, s, strict=True)) and t != s for t in feasible)
    }
    assert {tuple(m) for m in menu} == front
    for sigma in menu:
        shares = menu_shares(sigma, n, need * 100.0, 100.0, 1.0)
        assert shares.sum() == pytest.approx(1.0) and np.all(shares > 0)
        # the realised delays ceil(K/(s B δ)) are never worse than the menu's (eq. 7.40)
        assert np.all(np.ceil(need / shares - 1e-9) <= sigma)


def test_padding_slots_get_nothing():
    s = menu_shares(np.array([3, 6, 5]), 2, 1000.0, 500.0, 1.0)
    np.testing.assert_allclose(s, [2 / 3, 1 / 3, 0.0])
    np.testing.assert_array_equal(menu_shares(np.array([3, 6]), 0, 1000.0, 500.0, 1.0), 0.0)
