"""collision_avoidance (Alg. 5.4): zero collisions on the crossing scenarios, μ selection (5.33)."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.collision_avoidance import CollisionAvoidance, _boxes_meet
from drhc_env import ControllerError, make_controller, parallel_env, rollout

DURATION = 12.0  # s: every crossing of the centre happens before t = 8 s


@pytest.mark.parametrize("scenario", ["crossing_3", "crossing_6"])
def test_crossings_have_zero_collisions_over_seeds(scenario):
    for seed in range(4):
        env = parallel_env(scenario, duration=DURATION)
        res = rollout(env, "collision_avoidance", seed=seed)
        assert res.metrics["collisions"] == 0, (scenario, seed, res.metrics["min_distance"])
        assert res.metrics["min_distance"] > env.config.safety.collision_radius
        assert res.extra["tube_checks"] > 0
        assert res.extra["tube_violations"] == 0  # neighbours stayed inside the predicted tubes


def test_without_avoidance_some_pair_collides():
    # Figs. 5.15-5.18 left: the same crossing without Alg. 5.4 (tracking only) collides.
    hits = 0
    for scenario in ("crossing_3", "crossing_6"):
        env = parallel_env(scenario, duration=DURATION)
        hits += rollout(env, "delayed_drhc", seed=0).metrics["collisions"]
    assert hits >= 2


def _controller(**settings) -> CollisionAvoidance:
    env = parallel_env("crossing_3")
    env.reset(seed=0)
    ctrl = make_controller("collision_avoidance", env.agent_spec("vehicle_1"), 0, **settings)
    assert isinstance(ctrl, CollisionAvoidance)
    return ctrl


def test_mu_is_lowered_until_the_tubes_separate_and_deadlock_is_reported():
    ctrl = _controller(mu0=1.0, reductions=3)
    alpha_full = ctrl.radii.now(1, ctrl.mu0)  # own tube at μ₀
    own = np.zeros((3, 2))
    nb_alpha = np.full((3, 2), 0.5)
    # A neighbour whose tube ends just short of the own tube at μ₀/2 on x: μ₀ fails, μ₀/2 works.
    gap = 0.5 + 0.75 * alpha_full[0]
    neighbour = np.tile([gap, 0.0], (3, 1))
    mu, ok = ctrl.choose_mu(own, [(neighbour, nb_alpha)])
    assert ok
    np.testing.assert_allclose(mu, ctrl.mu0 / 2)
    # The own nominal plan inside the neighbour's tube: no μ ≥ 0 helps -> deadlock, μ₀ kept.
    mu, ok = ctrl.choose_mu(own, [(np.tile([0.2, 0.0], (3, 1)), nb_alpha)])
    assert not ok
    np.testing.assert_allclose(mu, ctrl.mu0)


def test_box_tubes_meet_only_when_every_axis_overlaps():
    a = np.zeros((2, 2))
    half = np.ones((2, 2))
    assert _boxes_meet(a, np.array([[5.0, 5.0], [0.5, -0.9]]), half)
    assert not _boxes_meet(a, np.array([[1.5, 0.5], [0.5, 1.5]]), half)
    assert not _boxes_meet(a, np.array([[2.5, 0.0], [0.0, 2.5]]), half)


def test_bad_settings_name_the_field():
    with pytest.raises(ControllerError, match="mu0 must be finite"):
        CollisionAvoidance(mu0=float("nan"))
    with pytest.raises(ControllerError, match="unknown setting"):
        CollisionAvoidance(formation="loose")
