"""A trained policy on disk: SB3 zip + ``VecNormalize`` statistics + what it was trained for.

Files: ``<name>.zip`` (``PPO.save``, with ``drhc_metadata.json`` added inside the archive, which
SB3 ignores) and ``<name>_vecnormalize.pkl`` beside it (``VecNormalize.save``). The metadata
records the scenario, the kind (controller or allocator), the observation/action shapes and the
fields of the vehicle's :class:`~drhc_env.spec.AgentSpec` the policy depends on; loading a model
for another scenario or space raises :class:`ModelMismatchError`, which says what differs.
"""

from __future__ import annotations

import json
import pickle
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from drhc_env.controller import ControllerError
from drhc_env.spec import AgentSpec

METADATA_FILE = "drhc_metadata.json"
MODELS_DIR = Path(__file__).parent / "models"


class ModelMismatchError(ControllerError):
    """A saved policy was trained for another scenario, kind or space than it is used for."""


def spec_signature(spec: AgentSpec, kind: str) -> dict[str, Any]:
    """The AgentSpec fields a policy of ``kind`` depends on (JSON-ready)."""
    out: dict[str, Any] = {
        "model": spec.model.name,
        "dt": float(spec.dt),
        "horizon_steps": int(spec.horizon_steps),
        "n_vehicles": int(spec.n_vehicles),
        "max_leaders": int(spec.max_leaders),
        "u_min": [float(v) for v in spec.model.u_min],
        "u_max": [float(v) for v in spec.model.u_max],
    }
    if kind == "allocator":
        out["max_followers"] = int(spec.max_followers)
        out["bandwidth"] = float(spec.bandwidth)
        out["packet_bytes"] = float(spec.packet_bytes)
    return out


def vecnormalize_path(model_path: Path) -> Path:
    """``<name>_vecnormalize.pkl`` beside ``<name>.zip``."""
    return model_path.with_name(model_path.stem + "_vecnormalize.pkl")


def write_metadata(model_path: Path, metadata: dict[str, Any]) -> None:
    """Add ``drhc_metadata.json`` to an SB3 zip (replacing nothing SB3 reads)."""
    with zipfile.ZipFile(model_path, "a") as archive:
        archive.writestr(METADATA_FILE, json.dumps(metadata, indent=1, sort_keys=True))


def read_metadata(model_path: Path) -> dict[str, Any]:
    """The metadata of a saved model; a ``ModelMismatchError`` if it has none."""
    try:
        with zipfile.ZipFile(model_path) as archive:
            data: dict[str, Any] = json.loads(archive.read(METADATA_FILE))
    except FileNotFoundError:
        raise ModelMismatchError(f"model file {str(model_path)!r} does not exist") from None
    except (KeyError, zipfile.BadZipFile) as e:
        raise ModelMismatchError(
            f"{str(model_path)!r} is not a drhc-env model ({METADATA_FILE} missing: {e})"
        ) from None
    return data


def check_compatible(
    metadata: dict[str, Any],
    kind: str,
    spec: AgentSpec,
    observation_shape: tuple[int, ...],
    action_shape: tuple[int, ...],
    where: str,
) -> None:
    """Raise :class:`ModelMismatchError` unless the model fits this use.

    Args:
        metadata: The model's metadata.
        kind: ``"controller"`` or ``"allocator"``, the plug-in loading it.
        spec: The vehicle's AgentSpec.
        observation_shape: Shape of the features the plug-in will feed.
        action_shape: Shape of the action the plug-in expects.
        where: The model path, for the message.
    """
    trained = f"trained for scenario {metadata.get('scenario')!r}"
    if metadata.get("kind") != kind:
        raise ModelMismatchError(
            f"model {where!r} is a {metadata.get('kind')!r} policy ({trained}); it cannot be"
            f" loaded by the {kind} plug-in"
        )
    diffs = []
    signature = spec_signature(spec, kind)
    for key, want in metadata["spec"].items():
        got = signature.get(key)
        if not _same(got, want):
            diffs.append(f"{key} = {got}, trained with {want}")
    for key, got in (("observation_shape", observation_shape), ("action_shape", action_shape)):
        if list(got) != list(metadata[key]):
            diffs.append(f"{key} = {list(got)}, trained with {metadata[key]}")
    if diffs:
        raise ModelMismatchError(
            f"model {where!r} was {trained}; vehicle {spec.agent!r} runs another scenario or"
            f" space: " + "; ".join(diffs)
        )


def _same(got: Any, want: Any) -> bool:
    if isinstance(want, str) or got is None:
        return bool(got == want)
    a, b = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    return a.shape == b.shape and bool(np.allclose(a, b))


@dataclass
class LoadedPolicy:
    """A PPO policy with its observation normalization, ready to act.

    Attributes:
        model: The SB3 ``PPO`` model (on CPU).
        normalizer: The ``VecNormalize`` loaded without its venv (only ``normalize_obs`` used).
        metadata: The model's metadata.
    """

    model: Any
    normalizer: Any
    metadata: dict[str, Any]

    def act(self, features: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The policy's action for one flat observation (float32 (obs_dim,))."""
        obs = np.asarray(features, dtype=np.float32)[None, :]
        if self.normalizer is not None:
            obs = self.normalizer.normalize_obs(obs)
        action, _ = self.model.predict(obs, deterministic=deterministic)
        return np.asarray(action[0], dtype=float)


_CACHE: dict[str, LoadedPolicy] = {}


def load_policy(model_path: Path) -> LoadedPolicy:
    """Load (once per path and process) a saved model with its normalization statistics."""
    key = str(Path(model_path).resolve())
    if key in _CACHE:
        return _CACHE[key]
    metadata = read_metadata(Path(model_path))
    try:
        import torch
        from stable_baselines3 import PPO
    except ImportError as e:  # pragma: no cover - depends on the install
        raise ControllerError(
            f"learned policies need the 'rl' extra (pip install -e '.[rl]'): {e}"
        ) from None
    torch.set_num_threads(1)
    model = PPO.load(model_path, device="cpu")
    norm_path = vecnormalize_path(Path(model_path))
    normalizer = None
    if norm_path.exists():
        with norm_path.open("rb") as f:
            normalizer = pickle.load(f)  # our own file, written by VecNormalize.save
        normalizer.training = False
        normalizer.norm_reward = False
    _CACHE[key] = policy = LoadedPolicy(model, normalizer, metadata)
    return policy
