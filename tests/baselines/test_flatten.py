import numpy as np
import pytest

import drhc_env
from baselines.flatten import flat_size, flat_space, flatten


def _obs(n=4, lmax=2, h=6):
    rng = np.random.default_rng(0)
    return {
        "state": rng.normal(size=n),
        "target": rng.normal(size=n),
        "leader_plans": rng.normal(size=(lmax, h, n)),
        "leader_ages": np.array([2.0, 0.0]),
        "leader_offsets": rng.normal(size=(lmax, n)),
        "leader_targets": rng.normal(size=(lmax, n)),
        "leader_mask": np.array([1.0, 0.0]),
        "follower_delays": np.array([1.0, 1.0]),
        "ack_ages": np.array([-1.0, -1.0]),
        "fault_flags": np.zeros(3),
        "time": np.array([0.3]),
    }


def test_relative_features_by_hand():
    obs = _obs()
    f = flatten(obs, "relative", horizon_steps=5)
    x = obs["state"]
    # tracking error, then per leader: coupling error (plan sample at the age), mask
    expected_first = x - obs["leader_plans"][0, 2] - obs["leader_offsets"][0]
    np.testing.assert_allclose(f[:4], (x - obs["target"]).astype(np.float32))
    np.testing.assert_allclose(f[4:8], expected_first.astype(np.float32), rtol=1e-6)
    assert f[8] == 1.0
    np.testing.assert_array_equal(f[9:14], 0.0)  # masked slot carries nothing
    assert f.dtype == np.float32 and f.shape == (14,)


def test_relative_age_beyond_the_plan_uses_its_last_sample():
    obs = _obs()
    obs["leader_ages"] = np.array([40.0, 0.0])
    f = flatten(obs, "relative", horizon_steps=5)
    want = obs["state"] - obs["leader_plans"][0, -1] - obs["leader_offsets"][0]
    np.testing.assert_allclose(f[4:8], want.astype(np.float32), rtol=1e-6)


def test_sizes_match_the_env_spaces():
    env = drhc_env.parallel_env("formation_lti_3")
    obs, _ = env.reset(seed=0)
    space = env.observation_space("vehicle_1")
    for enc in ("relative", "raw"):
        f = flatten(obs["vehicle_1"], enc, env.horizon_steps)
        assert f.shape == (flat_size(space, enc),)
        assert flat_space(space, enc).contains(f)
    assert flat_size(space, "raw") == sum(int(np.prod(v.shape)) for v in obs["vehicle_1"].values())


def test_unknown_encoding_is_named():
    with pytest.raises(ValueError, match="'pixels'"):
        flatten(_obs(), "pixels", 5)
