"""Rendering: rgb_array frames, human mode under a headless backend, close and pickling."""

from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import pickle
import subprocess
import sys
from typing import Any

import numpy as np
import pytest

from drhc_env.env import FleetParallelEnv


def _random_step(env: FleetParallelEnv) -> None:
    if not env.agents:
        env.reset()
    env.step({a: env.action_space(a).sample() for a in env.agents})


def _check_frame(frame: Any) -> None:
    assert isinstance(frame, np.ndarray)
    assert frame.dtype == np.uint8
    assert frame.ndim == 3
    assert frame.shape[2] == 3
    assert frame.shape[0] > 100
    assert frame.shape[1] > 100


@pytest.mark.parametrize(
    ("scenario", "action_mode"),
    [
        ("formation_lti_3", "plan"),
        ("hovercraft_6", "plan"),
        ("formation_lti_3", "u"),
        ("tube_lti_6", "u"),
    ],
)
def test_rgb_array_frames(scenario: str, action_mode: str) -> None:
    env = FleetParallelEnv(scenario, render_mode="rgb_array", action_mode=action_mode)
    env.reset(seed=0)
    for a in env.possible_agents:
        env.action_space(a).seed(0)
    first = env.render()
    _check_frame(first)
    for _ in range(3):
        _random_step(env)
    frame = env.render()
    _check_frame(frame)
    assert frame.shape == first.shape
    # A fresh array every call: the renderer's buffer is not shared.
    again = env.render()
    assert again is not frame
    np.testing.assert_array_equal(again, frame)
    frame[:] = 0
    assert env.render().any()
    env.close()


def test_frames_change_between_steps() -> None:
    env = FleetParallelEnv("formation_lti_3", render_mode="rgb_array")
    env.reset(seed=0)
    _random_step(env)
    a = env.render()
    for _ in range(5):
        _random_step(env)
    b = env.render()
    assert a is not None
    assert b is not None
    assert not np.array_equal(a, b)
    env.close()


def test_faulty_vehicle_drawn_red() -> None:
    env = FleetParallelEnv("tube_lti_6", render_mode="rgb_array", action_mode="u")
    env.reset(seed=0)
    zero = {a: np.zeros(env.action_space(a).shape) for a in env.agents}

    def red_pixels() -> int:
        f = env.render()
        assert f is not None
        r, g, b = (f[..., c].astype(int) for c in range(3))
        return int(((r > 180) & (g < 80) & (b < 80)).sum())

    assert red_pixels() == 0
    while env.k * env.dt < 5.5:  # vehicle 2's radio fails at t = 5 s
        env.step(zero)
    assert red_pixels() > 10
    env.close()


def test_human_mode_headless_returns_none() -> None:
    import matplotlib.pyplot as plt

    before = set(plt.get_fignums())
    env = FleetParallelEnv("formation_lti_3", render_mode="human")
    env.reset(seed=0)  # human mode renders on reset and on every step
    _random_step(env)
    assert env.render() is None
    assert set(plt.get_fignums()) - before
    env.close()
    assert set(plt.get_fignums()) == before


def test_close_and_render_again() -> None:
    env = FleetParallelEnv("formation_lti_3", render_mode="rgb_array")
    env.close()  # closing before any render is fine
    env.reset(seed=0)
    _check_frame(env.render())
    env.close()
    env.close()  # idempotent
    _random_step(env)
    _check_frame(env.render())  # a new renderer is built lazily
    env.close()


def test_render_mode_none_returns_none() -> None:
    env = FleetParallelEnv("formation_lti_3")
    env.reset(seed=0)
    assert env.render() is None
    env.close()


def test_pickle_after_render() -> None:
    env = FleetParallelEnv("formation_lti_3", render_mode="rgb_array")
    env.reset(seed=0)
    _random_step(env)
    frame = env.render()
    clone = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(clone.render(), frame)
    env.close()
    clone.close()


def test_absurd_plans_do_not_break_the_view() -> None:
    env = FleetParallelEnv("formation_lti_3", render_mode="rgb_array")
    env.reset(seed=0)
    actions = {a: env.action_space(a).sample() for a in env.agents}
    actions["vehicle_1"]["plan"] = np.full_like(actions["vehicle_1"]["plan"], 1e12)
    actions["vehicle_2"]["plan"][::2] = 1e150  # finite, but far beyond any view
    env.step(actions)
    _check_frame(env.render())
    env.close()


def test_importing_env_does_not_import_matplotlib() -> None:
    code = "import sys, drhc_env.env; sys.exit('matplotlib' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def _orange_pixels(frame: np.ndarray) -> int:
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    return int(((r > 200) & (g > 90) & (g < 170) & (b < 80)).sum())  # TUBE_COLOUR #ff7f0e


def test_tube_overlay_draws_boxes_and_reset_clears_it() -> None:
    env = FleetParallelEnv("tube_lti_6", render_mode="rgb_array")
    env.reset(seed=0)
    before = env.render()
    assert before is not None and _orange_pixels(before) == 0
    env.tube_overlay = np.tile([2.0, 1.0], (env.n_vehicles, 1))
    boxed = env.render()
    assert boxed is not None and _orange_pixels(boxed) > 200
    env.reset(seed=0)
    assert env.tube_overlay is None
    cleared = env.render()
    assert cleared is not None and _orange_pixels(cleared) == 0


def test_rollout_hands_the_tubes_to_the_renderer() -> None:
    pytest.importorskip("casadi")
    import drhc_env

    env = drhc_env.parallel_env("tube_lti_6", render_mode="rgb_array", duration=6.5)
    result = drhc_env.rollout(env, "tube_drhc", seed=0)
    assert result.tubes is not None and env.tube_overlay is not None
    np.testing.assert_array_equal(env.tube_overlay, result.tubes[-1])
    assert (env.tube_overlay > 0).any()  # vehicle 2 failed at 5 s: its neighbours draw tubes
    frame = env.render()
    assert frame is not None and _orange_pixels(frame) > 0
