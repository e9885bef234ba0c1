import numpy as np
import pytest

from baselines.allocation_features import LAGS, PER_SLOT, MismatchFeatures, plan_mismatch


def test_constant_offset_mismatch_by_hand():
    # the new plan equals the old one shifted by d plus a constant: ε = c, ε̄ = 0 (eq. 7.34)
    old = np.arange(40, dtype=float).reshape(10, 4)
    c = np.array([3.0, 0.0, 4.0, 0.0])
    new = np.vstack([old[2:] + c, np.zeros((2, 4))])
    bar, mean = plan_mismatch(new, old, 2)
    assert bar == pytest.approx(0.0)
    assert mean == pytest.approx(5.0)


def test_linear_drift_mismatch_by_hand():
    # ε(t_{k+h}) = h v: ε̄ = (ε(t_{k+1}) − ε(t_k)) / 2 = v / 2, mean ‖ε‖ = ‖v‖ · mean(h)
    old = np.zeros((9, 2))
    v = np.array([0.0, 2.0])
    new = np.outer(np.arange(9), v)
    bar, mean = plan_mismatch(new, old, 3)
    assert bar == pytest.approx(1.0)
    assert mean == pytest.approx(2.0 * np.mean(np.arange(6)))


def test_features_use_each_followers_delay_and_pad():
    feats = MismatchFeatures(max_followers=3, max_delay=10.0, history=8)
    feats.reset(n_followers=2)
    obs = {"follower_delays": np.array([1.0, 3.0, 0.0])}
    plans = [np.full((9, 2), float(k)) for k in range(5)]  # plan k is constant k
    out = None
    for p in plans:
        out = feats.update(obs, p)
    assert out is not None and out.shape == (PER_SLOT * 3 + len(LAGS),)
    # slot 0: d = 1 → ε = 4 − 3 = 1 per component; slot 1: d = 3 → ε = 4 − 1 = 3
    np.testing.assert_allclose(out[0:4], [1.0, 0.1, 0.0, np.log1p(np.sqrt(2))], rtol=1e-6)
    np.testing.assert_allclose(out[4:8], [1.0, 0.3, 0.0, np.log1p(3 * np.sqrt(2))], rtol=1e-6)
    np.testing.assert_array_equal(out[8:12], 0.0)  # padding slot
    # lags 1, 2, 4 are available after five plans, lag 8 is not yet
    lag = out[12:]
    np.testing.assert_allclose(lag[:3], np.log1p(np.sqrt(2) * np.array([1, 2, 4])), rtol=1e-6)
    assert lag[3] == 0.0


def test_reset_forgets_and_checks():
    feats = MismatchFeatures(2, 10.0, 8)
    feats.reset(2)
    obs = {"follower_delays": np.array([1.0, 1.0])}
    feats.update(obs, np.zeros((9, 2)))
    feats.update(obs, np.ones((9, 2)))
    feats.reset(2)
    out = feats.update(obs, np.ones((9, 2)))
    assert out[2] == 0.0 and out[3] == 0.0
    with pytest.raises(ValueError, match="n_followers"):
        feats.reset(3)
