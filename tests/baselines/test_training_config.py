"""Training configs: bad values stop the run before anything is built or a model overwritten."""

from __future__ import annotations

import pytest

pytest.importorskip("stable_baselines3")

from baselines.training import AllocatorTrainConfig, ControllerTrainConfig, config_from_args


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("total_timesteps", -5, "total_timesteps must be >= 1, got -5"),
        ("batch_size", 0, "batch_size must be >= 1, got 0"),
        ("learning_rate", float("nan"), "learning_rate must be finite and > 0, got nan"),
        ("gamma", 2.0, r"gamma must be in \[0, 1\], got 2.0"),
        ("net_arch", (), r"net_arch must be positive layer widths, got \(\)"),
        ("n_copies", 0, "n_copies must be >= 1, got 0"),
    ],
)
def test_bad_values_are_named(field: str, value: object, message: str) -> None:
    for cls in (ControllerTrainConfig, AllocatorTrainConfig):
        with pytest.raises(ValueError, match=message):
            cls(**{field: value})


def test_the_script_options_exit_with_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    # `train_controller.py --total-timesteps -5` once trained 0 steps over the shipped model;
    # tests/scripts/test_script_errors.py checks that the script itself writes no model
    with pytest.raises(SystemExit) as exc:
        config_from_args(ControllerTrainConfig, ["--total-timesteps", "-5"])
    assert exc.value.code == 2
    assert "error: total_timesteps must be >= 1, got -5" in capsys.readouterr().err
    cfg = config_from_args(ControllerTrainConfig, ["--total-timesteps", "64", "--net-arch", "8"])
    assert cfg.total_timesteps == 64 and cfg.net_arch == (8,)
