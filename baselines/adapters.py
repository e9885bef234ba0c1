"""Parameter sharing: PettingZoo ``ParallelEnv`` copies as one SB3 ``VecEnv``.

Every agent of every copy is one sub-environment, so one policy learns from all vehicles
(PPO with parameter sharing). We use this small adapter instead of SuperSuit's
``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1`` because that path breaks SB3 seeding
(``PPO(seed=...)`` raises, and seeding before vectorizing clones identical RNGs; see
``shared/reference/ecosystem-pitfalls.md`` §3.2): here ``VecEnv.seed(s)`` seeds copy c with
s + c at the next reset, and each copy owns its own generator tree.

Rules (checked, with errors that say what is wrong):

- all agents have identical observation and action spaces (Box observations);
- agents leave together: an episode ends for every agent of a copy at the same step (the fleet
  env truncates or terminates all vehicles at once). The copy is then reset automatically and
  the last observation goes to ``infos[i]["terminal_observation"]``, as SB3 expects.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn


class ParallelVecEnv(VecEnv):
    """``n_copies`` copies of a ParallelEnv, one SB3 sub-env per (copy, agent).

    Args:
        env_fn: Builds one ParallelEnv copy (called ``n_copies`` times).
        n_copies: Number of independent copies.

    Sub-env index ``c * n_agents + a`` is agent ``a`` (in ``possible_agents`` order) of copy c.
    """

    def __init__(self, env_fn: Callable[[], Any], n_copies: int = 1) -> None:
        if n_copies < 1:
            raise ValueError(f"n_copies must be >= 1, got {n_copies}")
        self.envs = [env_fn() for _ in range(n_copies)]
        first = self.envs[0]
        self.agent_ids: list[str] = list(first.possible_agents)
        obs_space = first.observation_space(self.agent_ids[0])
        act_space = first.action_space(self.agent_ids[0])
        for env in self.envs:
            for a in env.possible_agents:
                for kind, got, want in (
                    ("observation", env.observation_space(a), obs_space),
                    ("action", env.action_space(a), act_space),
                ):
                    if got != want or not isinstance(obs_space, gym.spaces.Box):
                        raise ValueError(
                            f"parameter sharing needs identical {kind} spaces (Box"
                            f" observations); agent {a!r}"
                            f" has {got}, agent {self.agent_ids[0]!r} has {want}"
                        )
        self.n_agents = len(self.agent_ids)
        super().__init__(n_copies * self.n_agents, obs_space, act_space)
        self._obs = np.zeros((self.num_envs, *obs_space.shape), dtype=obs_space.dtype)
        self._actions: np.ndarray | None = None

    # -- VecEnv API ---------------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        """Reset every copy; copy c uses the seed of its first sub-env (``seed(s)`` → s + c·A)."""
        for c in range(len(self.envs)):
            self._reset_copy(c)
        self._reset_seeds()
        self._reset_options()
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions (num_envs, action dims) for :meth:`step_wait`."""
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """Step every copy; auto-reset the copies whose episode ended."""
        if self._actions is None:
            raise RuntimeError("step_wait() called before step_async()")
        acts, self._actions = self._actions, None
        na = self.n_agents
        rewards = np.zeros(self.num_envs, dtype=np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for c, env in enumerate(self.envs):
            base = c * na
            live = list(env.agents)
            obs, rew, term, trunc, info = env.step(
                {a: acts[base + self.agent_ids.index(a)] for a in live}
            )
            for a in live:
                i = base + self.agent_ids.index(a)
                rewards[i] = rew[a]
                dones[i] = bool(term[a] or trunc[a])
                infos[i] = dict(info.get(a, {}))
                infos[i]["TimeLimit.truncated"] = bool(trunc[a] and not term[a])
                self._obs[i] = obs[a] if a in obs else self._obs[i]
            ended = dones[base : base + na]
            if ended.any() != ended.all() or (env.agents and ended.any()):
                raise RuntimeError(
                    f"copy {c}: agents {[a for a, d in zip(live, ended, strict=False) if d]} left"
                    " the episode alone; ParallelVecEnv needs all agents to end together"
                )
            if ended.all():
                for a in live:
                    i = base + self.agent_ids.index(a)
                    infos[i]["terminal_observation"] = self._obs[i].copy()
                self._reset_copy(c)
        return self._obs.copy(), rewards, dones, infos

    def close(self) -> None:
        """Close every copy."""
        for env in self.envs:
            env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attribute of the copy that holds each selected sub-env."""
        return [getattr(self.envs[i // self.n_agents], attr_name) for i in self._idx(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute on the copies that hold the selected sub-envs."""
        for c in sorted({i // self.n_agents for i in self._idx(indices)}):
            setattr(self.envs[c], attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Call a method of the copy of each selected sub-env."""
        return [
            getattr(self.envs[i // self.n_agents], method_name)(*method_args, **method_kwargs)
            for i in self._idx(indices)
        ]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """ParallelEnvs are never Gymnasium-wrapped."""
        return [False for _ in self._idx(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """No rendering through the adapter."""
        return [None for _ in range(self.num_envs)]

    # -- internals ----------------------------------------------------------------------------
    def _idx(self, indices: VecEnvIndices) -> Iterable[int]:
        return list(self._get_indices(indices))

    def _reset_copy(self, c: int) -> None:
        base = c * self.n_agents
        seed = self._seeds[base]
        options = self._options[base] or None
        obs, infos = self.envs[c].reset(seed=seed, options=options)
        if set(obs) != set(self.agent_ids):
            raise RuntimeError(
                f"copy {c}: reset returned agents {sorted(obs)}, expected {self.agent_ids}"
            )
        for k, a in enumerate(self.agent_ids):
            self._obs[base + k] = obs[a]
            self.reset_infos[base + k] = dict(infos.get(a, {}))
