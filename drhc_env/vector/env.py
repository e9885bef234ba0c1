"""``FleetVectorEnv``: B independent fleets stepped together in arrays (DESIGN §4 "Batched env").

The B fleets are one *union* fleet of B·N_v vehicles (:mod:`drhc_env.network.fleets`): the same
dynamics, network, channel effects, faults, diagnosis, rewards and observations as
:class:`~drhc_env.env.FleetParallelEnv`, run once per step over all fleets. Fleet b after
``reset(seed=s)`` replays ``parallel_env(scenario).reset(seed=s + b)`` bit for bit
(observations, rewards, infos, network counters), and each later episode of fleet b replays the
single env's next ``reset()``.

Arrays: observations are a dict of arrays with leading dims (B, N_v, …) (the keys and per-agent
shapes of the single env's observation space), actions (B, N_v, m) (plan mode: a dict of
``u`` (B, N_v, m), ``plan`` (B, N_v, N + 1, n), optional ``alloc`` (B, N_v, F)), rewards,
terminations and truncations (B, N_v); ``infos["formation_error"]`` (B, N_v) holds E^i.

Autoreset (Gymnasium 1.x, per fleet), ``metadata["autoreset_mode"]``:

- ``"next_step"`` (default, Gymnasium's default): the step that ends a fleet's episode returns
  its final observation; on the next step the fleet's actions are ignored, it starts a new
  episode and returns the first observation, reward 0 and no termination or truncation.
- ``"same_step"`` (SB3's convention): the step that ends an episode returns the new episode's
  first observation; the final one is in ``infos["final_obs"]`` (and ``infos["final_info"]``),
  with the fleets it belongs to in ``infos["_final_obs"]`` (bool (B,)).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from drhc_env.core import DIAGNOSIS_KEYS, OBSERVATION_KEYS, FleetCore, quadratic, scenario_config
from drhc_env.network.fleets import FleetGenerators, fleet_sums
from drhc_env.network.payload import HeldInputPayload
from drhc_env.scenarios import ScenarioConfig, ScenarioError
from drhc_env.scenarios.limits import check_memory
from drhc_env.spaces import project_shares
from drhc_env.targets import FleetTargets
from drhc_env.vector.actions import BatchActions

AUTORESET_MODES = ("next_step", "same_step")

LEADER_STATES = "leader_states"
"""An observation key only the vector env offers (ask for it in ``observation_keys``): each
leader's newest plan read at the current time, x^{j,j}_{t_k − d}(t_k) — its sample at the plan's
age d (clipped to the horizon), (L, n); zero where no plan is held. Cheap next to the whole
``leader_plans`` (L, N + 1, n), and what the learned controllers of ``baselines`` use."""


def available_keys(cfg: ScenarioConfig) -> tuple[str, ...]:
    """The observation keys a vector env of ``cfg`` can return."""
    keys = [*OBSERVATION_KEYS]
    if cfg.diagnosis.enabled:
        keys += DIAGNOSIS_KEYS
    if cfg.targets.knowledge == "trajectory":
        keys.append("target_plan")
    return (*keys, LEADER_STATES)


class FleetVectorEnv(FleetCore):
    """B fleets of one scenario stepped together; see the module docstring.

    Args:
        scenario: Scenario name, TOML path or :class:`ScenarioConfig`.
        num_fleets: B ≥ 1.
        action_mode: ``"u"`` (inputs; the env broadcasts the held-input plans) or ``"plan"``.
        max_cycles: Truncate each episode after this many steps (default: the scenario's).
        caching: As for :class:`~drhc_env.env.FleetParallelEnv` (``False``: the reference path).
        autoreset_mode: ``"next_step"`` or ``"same_step"``.
        observation_keys: The observation keys to compute and return (default: every key of
            the single env's observation space); may include :data:`LEADER_STATES`. Leaving
            out ``leader_plans`` (B·N_v·L·(N + 1)·n numbers a step) is most of the saving.
        **overrides: Scenario overrides.

    Raises:
        ValueError: for ``num_fleets < 1``, an unknown mode, or fleets whose arrays would need
            more memory than :func:`drhc_env.scenarios.limits.memory_limit` (checked before
            anything is allocated; a ``ScenarioError``, which is a ``ValueError``).
    """

    metadata: dict[str, Any]
    """``name`` and ``autoreset_mode`` (Gymnasium's key for the autoreset convention)."""

    def __init__(
        self,
        scenario: ScenarioConfig | str = "formation_lti_3",
        num_fleets: int = 1,
        action_mode: str = "u",
        max_cycles: int | None = None,
        caching: bool = True,
        autoreset_mode: str = "next_step",
        observation_keys: Sequence[str] | None = None,
        **overrides: Any,
    ) -> None:
        if isinstance(num_fleets, bool) or not isinstance(num_fleets, (int, np.integer)):
            raise ValueError(f"num_fleets must be an integer >= 1, got {num_fleets!r}")
        if num_fleets < 1:
            raise ValueError(f"num_fleets must be an integer >= 1, got {num_fleets}")
        if autoreset_mode not in AUTORESET_MODES:
            raise ValueError(
                f"autoreset_mode must be one of {AUTORESET_MODES}, got {autoreset_mode!r}"
            )
        cfg = scenario_config(scenario, overrides)
        known = available_keys(cfg)
        if observation_keys is None:
            keys = tuple(k for k in known if k != LEADER_STATES)
        else:
            keys = tuple(observation_keys)
            bad = sorted(set(keys) - set(known))
            if bad or not keys:
                raise ValueError(
                    f"observation_keys: unknown {bad} for {cfg.name}; choose among {list(known)}"
                )
        self.observation_keys = keys
        """The keys :meth:`reset` and :meth:`step` return."""
        try:  # every fleet's buffers, links and observations: before anything is allocated
            check_memory(cfg, None, metrics=False, record="none", copies=int(num_fleets))
        except ScenarioError as e:
            raise ScenarioError(f"num_fleets={num_fleets}: {cfg.name}: {e}") from None
        super().__init__(cfg, action_mode, max_cycles, caching, int(num_fleets), union=True)
        self.num_fleets = self.n_fleets
        self.render_mode: str | None = None
        """No rendering (kept for clients that ask, as SB3's VecEnv does)."""
        self.metadata = {"name": "drhc_fleet_vector_v0", "autoreset_mode": autoreset_mode}
        self.autoreset_mode = autoreset_mode
        self.agents = list(self.possible_agents)
        m = self.model.m
        self._actions = BatchActions(
            self.agents, self.n_fleets, m, self.plan_shape, self._fmax, action_mode == "plan"
        )
        self._targets = FleetTargets(
            cfg.targets, self.model, cfg.formation.slots, self.dt, self.n_fleets
        )
        rows = self.n_fleets * self.n_vehicles
        self._u = np.zeros((rows, m))
        self._plans = np.zeros((rows, *self.plan_shape))
        self._broadcast = self._plans
        self._broadcast_from: tuple[np.ndarray, np.ndarray] | None = None
        self._shares: np.ndarray = self.network.shares
        self._shares_given = False
        self._seeds: list[np.random.SeedSequence] | None = None
        self._pending = np.zeros(self.n_fleets, dtype=bool)
        self._alloc_projected = np.zeros(self.n_fleets, dtype=np.int64)
        self._alloc_key: bytes | None = None
        self._alloc_key_projected = np.zeros(self.n_fleets, dtype=np.int64)
        self._episodes = np.zeros(self.n_fleets, dtype=np.int64)
        self._started = False
        self._single_space: spaces.Dict | None = None

    # -- spaces --------------------------------------------------------------------------------
    @property
    def single_observation_space(self) -> spaces.Dict:
        """One agent's observation space (every agent of every fleet has this one).

        The single env's, restricted to :attr:`observation_keys`.
        """
        if self._single_space is None:
            full = self.observation_space(self.possible_agents[0]).spaces
            items = {k: full[k] for k in self.observation_keys if k in full}
            if LEADER_STATES in self.observation_keys:
                shape = (self._lmax, self.model.n)
                items[LEADER_STATES] = spaces.Box(-np.inf, np.inf, shape, dtype=np.float64)
            self._single_space = spaces.Dict(items)
        return self._single_space

    @property
    def single_action_space(self) -> spaces.Space[Any]:
        """One agent's action space."""
        out: spaces.Space[Any] = self.action_space(self.possible_agents[0])
        return out

    # -- API -----------------------------------------------------------------------------------
    def reset(
        self,
        seed: int | Sequence[int] | None = None,
        options: Mapping[str, Any] | None = None,
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start every fleet's episode: fleet b replays the single env's ``reset(seed=seed + b)``.

        Args:
            seed: Seed of fleet 0's generator tree (fleet b: ``seed + b``), or one seed per
                fleet (B,); ``None`` continues each fleet's tree (fresh entropy at the first
                reset).
            options: ``{"initial_state": array (B, N_v, n)}`` replaces the scenarios' starts;
                ``{"reset_mask": bool (B,)}`` starts new episodes of those fleets only (the
                others go on; no seed then).
        """
        opts = dict(options or {})
        unknown = sorted(set(opts) - {"initial_state", "reset_mask"})
        if unknown:
            raise ValueError(f"reset: unknown options {unknown}; known: initial_state, reset_mask")
        if seed is not None:
            seeds = _fleet_seeds(seed, self.n_fleets)
            self._seeds = [np.random.SeedSequence(s) for s in seeds]
        elif self._seeds is None:
            self._seeds = np.random.SeedSequence().spawn(self.n_fleets)
        if "reset_mask" in opts:
            mask = np.asarray(opts["reset_mask"])
            if mask.shape != (self.n_fleets,) or mask.dtype != bool:
                raise ValueError(
                    f"options['reset_mask'] must be a bool array of shape ({self.n_fleets},),"
                    f" got {mask.dtype} {mask.shape}"
                )
            if not self._started:
                raise RuntimeError("reset(options={'reset_mask': ...}) needs a full reset first")
            if seed is not None:
                raise ValueError("reset: a seed resets every fleet; pass no reset_mask with it")
            self._reset_fleets(mask)
            self._pending &= ~mask
            obs = self._observe()
            return obs, {"formation_error": self._errors()}
        x0 = None
        if "initial_state" in opts:
            want = (self.n_fleets, self.n_vehicles, self.model.n)
            x0 = np.asarray(opts["initial_state"], dtype=float)
            if x0.shape != want or not np.all(np.isfinite(x0)):
                raise ValueError(
                    f"options['initial_state'] must be finite with shape {want}, got {x0.shape}"
                )
        self.k = 0
        assert self.clock is not None
        self.clock.reset()
        every = np.ones(self.n_fleets, dtype=bool)
        init, net, diag = self._episode_generators(every)
        if x0 is not None:
            self.X = x0.reshape(-1, self.model.n).copy()
        else:
            self.X = self._start_states(init)
        self._targets.reset_fleets(every, self.X[:, self._pos])
        self.network.reset(FleetGenerators(net, self.links.n_links // self.n_fleets))
        if self.diagnosis is not None:
            block = self.diagnosis.diagnoser.n_links // self.n_fleets
            self.diagnosis.reset(FleetGenerators(diag, block))
        self._settled = None
        self._plans = np.zeros_like(self._plans)
        self._broadcast = self._plans
        self._broadcast_from = None
        self._u = np.zeros_like(self._u)
        self._shares = self.network.shares
        self._shares_given = False
        self._alloc_projected[:] = 0
        self._alloc_key = None
        self._pending[:] = False
        self._episodes[:] = 1
        self._started = True
        return self._observe(), {"formation_error": self._errors()}

    def step(self, actions: Any) -> tuple[Any, ...]:
        """Step every fleet by δ; returns (obs, rewards, terminations, truncations, infos).

        Rewards, terminations and truncations are (B, N_v); see the module docstring for
        autoreset. Inputs are saturated to U, as in the single env.
        """
        if not self._started:
            raise RuntimeError("step() needs an episode: call reset() first")
        pending = self._pending
        ignored = pending if pending.any() else None
        u, plans_in, alloc = self._actions.read(actions, ignored)
        self._u = u
        if plans_in is not None:
            self._plans = plans_in
        self._set_shares(alloc, ignored)
        k = self.k
        x0 = self.X
        net, clock = self.network, self.clock
        assert clock is not None
        with np.errstate(over="ignore", invalid="ignore"):  # a diverged fleet about to reset
            u = self.model.saturate(u)
            plans = self._outgoing(x0, u, net.plan_buffer(k))
            ranged = net.needs_positions
            pos = x0[:, self._pos] if ranged else None
            net.send(k, plans, self._shares if self._shares_given else None, pos)
            if self.diagnosis is not None:
                self.diagnosis.send(k, pos)
            self.X = x = self._stepper(x0, u)
            self.k = k = k + 1
            pos = x[:, self._pos] if ranged else None
            net.deliver(k, pos)
            if self.diagnosis is not None:
                self.diagnosis.deliver(k, pos)
            local = clock.local(k)
            e_vehicle = self._vehicle_error(x)
            target = self._targets.at(local)
            track = quadratic(x - target, self._Q)
            effort = quadratic(u, self._R)
            stage = (track + effort + e_vehicle) * self.dt
            b, nv = self.n_fleets, self.n_vehicles
            fe = fleet_sums(e_vehicle, b)
            # A non-finite state propagates into the stage costs (inf·0 and NaN·0 are NaN).
            diverged = ~((fe <= self._divergence_bound) & np.isfinite(fleet_sums(stage, b)))
            stage = np.where(np.isfinite(stage), stage, np.inf)  # finite unless diverged
        truncated = (local >= self.max_steps) & ~diverged
        rewards = (-stage).reshape(b, nv)
        terminated = np.repeat(diverged, nv).reshape(b, nv)
        truncations = np.repeat(truncated, nv).reshape(b, nv)
        infos: dict[str, Any] = {"formation_error": e_vehicle.reshape(b, nv)}
        done = diverged | truncated
        if self.autoreset_mode == "next_step":
            if pending.any():  # their episodes ended last step: they start new ones now
                self._reset_fleets(pending)
                self._episode_start_outputs(pending, rewards, terminated, truncations, infos)
            self._pending = done & ~pending
            obs = self._observe(target if not pending.any() else None)
        else:
            obs = self._observe(target)
            if done.any():
                infos["final_obs"] = obs
                infos["_final_obs"] = done.copy()
                infos["final_info"] = {"formation_error": infos["formation_error"].copy()}
                infos["_final_info"] = done.copy()
                self._reset_fleets(done)
                rows = np.repeat(done, nv)
                fresh = self._observe()
                obs = {key: np.where(_expand(done, v), v, obs[key]) for key, v in fresh.items()}
                infos["formation_error"] = np.where(
                    rows.reshape(b, nv), self._errors(), infos["formation_error"]
                )
        return obs, rewards, terminated, truncations, infos

    def state(self) -> np.ndarray:
        """Every fleet's global state (B, N_v · n): each vehicle's state, concatenated."""
        return self.X.reshape(self.n_fleets, -1).copy()

    def local_steps(self) -> np.ndarray:
        """(B,) each fleet's step within its current episode."""
        assert self.clock is not None
        return self.clock.local(self.k)

    @property
    def broadcast_plans(self) -> np.ndarray:
        """The plans (B, N_v, N + 1, n) broadcast at the last step (read-only view)."""
        if self._broadcast_from is not None:  # held-input plans, made when first read
            assert self._held_input is not None
            self._broadcast = self._held_input(*self._broadcast_from)
            self._broadcast_from = None
        view = self._broadcast.reshape(self.n_fleets, self.n_vehicles, *self.plan_shape).view()
        view.flags.writeable = False
        return view

    def network_stats(self) -> dict[str, np.ndarray]:
        """Per-fleet message counters (B,) of the current episodes, as ``network_stats()``."""
        out = self.network.stats()
        out["alloc_projected"] = self._alloc_projected.copy()
        return out

    def close(self) -> None:
        """Nothing to release (no renderer)."""

    # -- internals -----------------------------------------------------------------------------
    def _outgoing(self, x: np.ndarray, u: np.ndarray, buffer: np.ndarray | None) -> np.ndarray:
        """What every vehicle sends this step: its plan, or (x, u) of its held-input plan.

        Args:
            x: The states (B·N_v, n) at t_k.
            u: The saturated inputs (B·N_v, m).
            buffer: The network's row for this step's payloads (written in place), or ``None``.
        """
        self._broadcast_from = None
        if self._held_input is None:
            self._broadcast = self._plans
            return self._plans
        if isinstance(self.network.payload, HeldInputPayload):
            self._broadcast_from = (x, u)
            if buffer is None:
                return np.concatenate([x, u], axis=1)
            return np.concatenate([x, u], axis=1, out=buffer)
        self._broadcast = self._held_input(x, u, buffer)
        return self._broadcast

    def _episode_generators(self, fleets: np.ndarray) -> tuple[list[Any], list[Any], list[Any]]:
        """Each reset fleet's next episode: generators for its start, network and diagnosis."""
        assert self._seeds is not None
        init, net, diag = [], [], []
        for b in np.flatnonzero(fleets).tolist():
            episode = self._seeds[b].spawn(1)[0]
            i, n, d = episode.spawn(3)  # as FleetParallelEnv.reset
            init.append(np.random.default_rng(i))
            net.append(np.random.default_rng(n))
            diag.append(np.random.default_rng(d))
        return init, net, diag

    def _start_states(self, init: list[np.random.Generator]) -> np.ndarray:
        """Start states of the fleets whose generators are ``init`` (their rows stacked)."""
        positions = np.concatenate([self._initial_positions(g) for g in init])
        return self.model.state_from_motion(positions, np.zeros_like(positions))

    def _reset_fleets(self, fleets: np.ndarray) -> None:
        """New episodes of ``fleets`` (bool (B,)) starting at the current global step."""
        assert self.clock is not None
        k = self.k
        self.clock.restart(fleets, k)
        init, net, diag = self._episode_generators(fleets)
        rows = np.repeat(fleets, self.n_vehicles)
        x = self.X.copy()
        x[rows] = self._start_states(init)
        self.X = x
        self._targets.reset_fleets(fleets, x[rows][:, self._pos])
        self.network.reset_fleets(fleets, net)
        if self.diagnosis is not None:
            self.diagnosis.reset_fleets(fleets, diag, k)
        self._plans = np.where(rows[:, None, None], 0.0, self._plans)
        self._u = np.where(rows[:, None], 0.0, self._u)
        self._shares = self.network.shares
        self._alloc_projected[fleets] = 0
        self._episodes[fleets] += 1

    def _episode_start_outputs(
        self,
        fleets: np.ndarray,
        rewards: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        infos: dict[str, Any],
    ) -> None:
        """What a fleet returns on the step that starts its new episode (next-step autoreset)."""
        rewards[fleets] = 0.0
        terminated[fleets] = False
        truncated[fleets] = False
        infos["formation_error"] = np.where(
            fleets[:, None], self._errors(), infos["formation_error"]
        )

    def _errors(self) -> np.ndarray:
        """E^i (B, N_v) of the current states."""
        return self._vehicle_error(self.X).reshape(self.n_fleets, self.n_vehicles)

    def _set_shares(self, alloc: np.ndarray | None, ignored: np.ndarray | None) -> None:
        """Project requested shares onto {s ≥ 0, Σ s ≤ 1} as the single env does (eq. 7.37)."""
        self._shares_given = alloc is not None
        if alloc is None:
            return
        if ignored is not None:  # fleets starting a new episode keep their (equal) shares
            rows = np.repeat(ignored, self.n_vehicles)
            alloc = np.where(rows[:, None], self.network.shares, alloc)
        key = alloc.tobytes() if self.caching else None
        if key is not None and key == self._alloc_key:
            self._alloc_projected += self._alloc_key_projected
            return
        uniform = self.links.uniform_followers
        requested = alloc if uniform else np.where(self._follower_exists > 0, alloc, 0)
        s, changed = project_shares(requested, self.network.equal_shares)
        projected = np.count_nonzero(changed.reshape(self.n_fleets, -1), axis=1)
        if ignored is not None:
            projected = np.where(ignored, 0, projected)
        self._alloc_projected += projected
        self._shares = s
        self._alloc_key, self._alloc_key_projected = key, projected

    def _observe(self, target: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Every fleet's observations as a dict of (B, N_v, …) arrays."""
        assert self.clock is not None
        local = self.clock.local(self.k)
        if target is None:
            target = self._targets.at(local)
        b, nv = self.n_fleets, self.n_vehicles
        keys = self.observation_keys
        arrays = self._observation_arrays(target, local, plans="leader_plans" in keys)
        computed = dict(zip(OBSERVATION_KEYS, arrays, strict=True))
        if self.diagnosis is not None and DIAGNOSIS_KEYS[0] in keys:
            computed.update(zip(DIAGNOSIS_KEYS, self.diagnosis.observation(), strict=True))
        if self._knows_trajectory and "target_plan" in keys:
            window = self._targets.window(local, self.horizon_steps + 1)
            computed["target_plan"] = window.transpose(1, 0, 2)
        if LEADER_STATES in keys:
            index = np.minimum(computed["leader_ages"].astype(np.intp), self.horizon_steps)
            computed[LEADER_STATES] = self.network.held_plan_samples(self.links.leader_link, index)
        return {key: computed[key].reshape(b, nv, *computed[key].shape[1:]) for key in keys}


def _fleet_seeds(seed: Any, n_fleets: int) -> list[int]:
    """Each fleet's seed from ``seed`` (fleet b: seed + b) or a sequence of B seeds."""
    many = not isinstance(seed, (int, np.integer))
    values = list(seed) if many and isinstance(seed, Sequence | np.ndarray) else [seed]
    whole = (int, np.integer)
    ok = all(isinstance(v, whole) and not isinstance(v, bool) and v >= 0 for v in values)
    if not ok or (many and len(values) != n_fleets):
        raise ValueError(
            f"reset: seed must be None, an integer >= 0 or {n_fleets} such integers (one per"
            f" fleet), got {seed!r}"
        )
    if many:
        return [int(v) for v in values]
    return [int(seed) + b for b in range(n_fleets)]


def _expand(fleets: np.ndarray, like: np.ndarray) -> np.ndarray:
    """``fleets`` (B,) broadcastable against an observation array (B, N_v, …)."""
    return fleets.reshape(-1, *([1] * (like.ndim - 1)))


def vector_env(
    scenario: ScenarioConfig | str = "formation_lti_3",
    num_fleets: int = 1,
    action_mode: str = "u",
    **overrides: Any,
) -> FleetVectorEnv:
    """Build a :class:`FleetVectorEnv`: ``vector_env("formation_lti_6", num_fleets=1024)``.

    Args:
        scenario: Scenario name, TOML path or :class:`ScenarioConfig`.
        num_fleets: B, the number of independent fleets.
        action_mode: ``"u"`` or ``"plan"``.
        **overrides: ``max_cycles``, ``caching``, ``autoreset_mode`` and scenario overrides.
    """
    return FleetVectorEnv(scenario, num_fleets=num_fleets, action_mode=action_mode, **overrides)


__all__ = [
    "AUTORESET_MODES",
    "LEADER_STATES",
    "FleetVectorEnv",
    "available_keys",
    "vector_env",
]
