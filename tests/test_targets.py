"""Target trajectories x^{c,i}(t): moving, waypoints and antipodal targets, and block windows."""

from __future__ import annotations

import numpy as np
import pytest

from drhc_env import load_scenario, make_model
from drhc_env.scenarios.config import TargetConfig
from drhc_env.targets import TargetTrack, target_point, target_states


def _cfg(mode: str, path: list[list[float]], times: list[float], in_formation: bool = True):
    return TargetConfig(
        mode=mode,
        knowledge="current",
        path=np.asarray(path, dtype=float),
        times=np.asarray(times, dtype=float),
        in_formation=in_formation,
    )


def test_moving_target_of_formation_lti_3() -> None:
    cfg = load_scenario("formation_lti_3").targets
    t = np.array([0.0, 10.0, 20.0, 39.9])
    pos, vel = target_point(cfg, t)
    assert pos.shape == (4, 2)
    assert vel.shape == (4, 2)
    expected = np.array([25.0, 25.0]) + t[:, None] * np.array([0.5, -0.625])
    np.testing.assert_allclose(pos, expected, atol=1e-12)
    np.testing.assert_allclose(vel, np.tile([0.5, -0.625], (4, 1)), atol=1e-12)
    np.testing.assert_allclose(pos[2], [35.0, 12.5], atol=1e-12)  # half way


def test_moving_target_holds_after_last_time() -> None:
    cfg = load_scenario("formation_lti_3").targets
    pos, vel = target_point(cfg, np.array([40.0, 41.0, 100.0]))
    np.testing.assert_allclose(pos, np.tile([45.0, 0.0], (3, 1)), atol=1e-12)
    np.testing.assert_array_equal(vel, np.zeros((3, 2)))


def test_moving_target_holds_before_first_time() -> None:
    cfg = _cfg("moving", [[1.0, 2.0], [11.0, 2.0]], [5.0, 10.0])
    pos, vel = target_point(cfg, np.array([0.0, 4.9, 5.0, 7.5]))
    np.testing.assert_allclose(pos, [[1, 2], [1, 2], [1, 2], [6, 2]], atol=1e-12)
    np.testing.assert_allclose(vel, [[0, 0], [0, 0], [2, 0], [2, 0]], atol=1e-12)


def test_moving_target_with_several_legs() -> None:
    cfg = load_scenario("tube_lti_6").targets  # (50,45) →5s→ (70,60) →9s→ (120,60) →9s→ (120,110)
    t = np.array([2.5, 5.0, 9.5, 14.0, 18.5, 23.0, 30.0])
    pos, vel = target_point(cfg, t)
    np.testing.assert_allclose(
        pos,
        [[60, 52.5], [70, 60], [95, 60], [120, 60], [120, 85], [120, 110], [120, 110]],
        atol=1e-12,
    )
    leg2 = 50.0 / 9.0
    np.testing.assert_allclose(
        vel,
        [[4, 3], [leg2, 0], [leg2, 0], [0, leg2], [0, leg2], [0, 0], [0, 0]],
        atol=1e-12,
    )
    # Velocity is the derivative of position inside every leg.
    h = 1e-4
    for ti in (1.0, 7.0, 16.0):
        p1, _ = target_point(cfg, np.array([ti - h, ti + h]))
        _, v = target_point(cfg, np.array([ti]))
        np.testing.assert_allclose((p1[1] - p1[0]) / (2 * h), v[0], atol=1e-6)


def test_single_point_moving_target_is_fixed() -> None:
    cfg = _cfg("moving", [[3.0, 4.0]], [0.0])
    pos, vel = target_point(cfg, np.array([0.0, 5.0]))
    np.testing.assert_array_equal(pos, [[3.0, 4.0], [3.0, 4.0]])
    np.testing.assert_array_equal(vel, np.zeros((2, 2)))


def test_waypoints_jump_with_zero_velocity() -> None:
    cfg = _cfg("waypoints", [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]], [0.0, 5.0, 10.0])
    t = np.array([0.0, 4.99, 5.0, 7.0, 9.99, 10.0, 50.0])
    pos, vel = target_point(cfg, t)
    np.testing.assert_array_equal(
        pos, [[0, 0], [0, 0], [10, 0], [10, 0], [10, 0], [10, 10], [10, 10]]
    )
    np.testing.assert_array_equal(vel, np.zeros((7, 2)))


def test_antipodal_target_mirrors_start_through_centre() -> None:
    model = make_model("stabilized_double_integrator")
    start = np.array([[10.0, 0.0], [-3.0, 4.0], [1.0, -7.0]])
    slots = np.zeros((3, 2))
    times = np.array([0.0, 1.0, 2.0])
    for centre in ([0.0, 0.0], [3.0, -2.0]):
        cfg = _cfg("antipodal", [centre], [0.0], in_formation=False)
        x = target_states(cfg, model, slots, start, times)
        assert x.shape == (3, 3, model.n)
        goal = 2 * np.asarray(centre) - start
        for k in range(3):
            np.testing.assert_allclose(x[k][:, list(model.position_index)], goal, atol=1e-12)
            np.testing.assert_allclose(model.planar_velocity(x[k]), np.zeros((3, 2)), atol=0)
        # The centre is the midpoint of each vehicle's start and goal.
        np.testing.assert_allclose((goal + start) / 2, np.tile(centre, (3, 1)), atol=1e-12)


def test_antipodal_targets_of_crossing_scenario() -> None:
    cfg = load_scenario("crossing_6")
    model = cfg.make_model()
    rng = np.random.default_rng(0)
    start = rng.uniform(-20, 20, size=(6, 2))
    x = target_states(cfg.targets, model, cfg.formation.slots, start, np.array([0.0, 5.0]))
    np.testing.assert_allclose(x[1][:, list(model.position_index)], -start, atol=1e-12)


@pytest.mark.parametrize("name", ["formation_lti_6", "hovercraft_6", "tube_lti_6"])
def test_target_states_add_formation_slots(name: str) -> None:
    cfg = load_scenario(name)
    model = cfg.make_model()
    slots = cfg.formation.slots
    n = cfg.n_vehicles
    times = np.array([0.0, 1.0, 12.5])
    x = target_states(cfg.targets, model, slots, np.zeros((n, 2)), times)
    assert x.shape == (3, n, model.n)
    pos, vel = target_point(cfg.targets, times)
    for k in range(3):
        np.testing.assert_allclose(x[k][:, list(model.position_index)], pos[k] + slots, atol=1e-12)
        np.testing.assert_allclose(model.planar_velocity(x[k]), np.tile(vel[k], (n, 1)), atol=1e-12)


def test_target_states_without_formation() -> None:
    model = make_model("damped_double_integrator")
    cfg = _cfg("moving", [[0.0, 0.0], [10.0, 20.0]], [0.0, 10.0], in_formation=False)
    slots = np.array([[1.0, 1.0], [-1.0, -1.0]])
    x = target_states(cfg, model, slots, np.zeros((2, 2)), np.array([5.0]))
    # State [x, vx, y, vy]: every vehicle aims at the point itself.
    np.testing.assert_allclose(x[0], [[5.0, 1.0, 10.0, 2.0], [5.0, 1.0, 10.0, 2.0]], atol=1e-12)


@pytest.mark.parametrize("name", ["formation_lti_3", "tube_hovercraft_6", "crossing_3"])
def test_track_windows_match_one_shot_computation(name: str) -> None:
    cfg = load_scenario(name)
    model = cfg.make_model()
    n = cfg.n_vehicles
    rng = np.random.default_rng(1)
    start = rng.uniform(-10, 10, size=(n, 2))
    dt = cfg.timing.dt
    block = 16
    horizon = 10
    total = 80
    full = target_states(
        cfg.targets, model, cfg.formation.slots, start, np.arange(total + horizon) * dt
    )
    track = TargetTrack(cfg.targets, model, cfg.formation.slots, start, dt, block=block)
    # Sliding windows, as an episode uses them: many straddle a block boundary.
    straddling = 0
    for k in range(total):
        w = track.window(k, horizon)
        assert w.shape == (horizon, n, model.n)
        np.testing.assert_allclose(w, full[k : k + horizon], rtol=0, atol=1e-12, err_msg=str(k))
        np.testing.assert_allclose(track.at(k), full[k], rtol=0, atol=1e-12)
        straddling += (k // block) != ((k + horizon - 1) // block)
    assert straddling > 0
    # Jumps backwards, windows longer than a block, and windows ending exactly on a boundary.
    for k, length in [(3, 40), (15, 2), (14, 2), (0, 16), (16, 16), (31, 1), (5, 1), (60, 30)]:
        np.testing.assert_allclose(
            track.window(k, length), full[k : k + length], rtol=0, atol=1e-12, err_msg=str(k)
        )


def test_track_windows_stay_valid_after_refill() -> None:
    cfg = load_scenario("formation_lti_3")
    model = cfg.make_model()
    slots = cfg.formation.slots
    track = TargetTrack(cfg.targets, model, slots, np.zeros((3, 2)), 0.1, block=16)
    first = track.window(10, 10).copy()
    held = track.window(10, 10)
    track.window(40, 10)  # forces a new block
    np.testing.assert_array_equal(held, first)
    full = target_states(cfg.targets, model, slots, np.zeros((3, 2)), np.arange(60) * 0.1)
    np.testing.assert_allclose(track.window(12, 10), full[12:22], rtol=0, atol=1e-12)
