"""``FleetParallelEnv``: the fleet as a PettingZoo ``ParallelEnv`` (DESIGN §3–§4).

One agent per vehicle. Each step every vehicle applies its input u (saturated to U), broadcasts its
predicted trajectory to its followers through the :class:`~drhc_env.network.Network`, and receives
the newest plans of its leaders with their ages. Rewards are minus each vehicle's stage cost.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from drhc_env.actions import ActionReader
from drhc_env.core import ACTION_MODES, FleetCore, quadratic, scenario_config
from drhc_env.env_args import check_max_cycles, check_options, check_seed, initial_state
from drhc_env.episode_log import EpisodeLog
from drhc_env.metrics_stream import EpisodeMetrics
from drhc_env.scenarios import ScenarioConfig
from drhc_env.scenarios.limits import check_memory
from drhc_env.spaces import project_shares
from drhc_env.targets import TargetTrack

__all__ = ["ACTION_MODES", "RECORD_MODES", "FleetParallelEnv", "parallel_env"]

RECORD_MODES = ("full", "metrics", "none")
"""What an episode keeps (:class:`FleetParallelEnv` ``record``)."""

_total = np.add.reduce  # called with axis=None: the sum of all elements, without .sum()'s wrapper
_quadratic = quadratic


class FleetParallelEnv(FleetCore, ParallelEnv[str, dict[str, np.ndarray], Any]):  # type: ignore[misc]
    """A fleet of vehicles cooperating over a delayed, lossy, bandwidth-limited network.

    Args:
        scenario: A :class:`ScenarioConfig`, a shipped scenario name or a path to a TOML file.
        render_mode: ``None``, ``"rgb_array"`` (uint8 H×W×3 frames) or ``"human"`` (a window).
        action_mode: ``"plan"`` — each action is ``{"u", "plan", "alloc"}``; ``"u"`` — each
            action is the input only, and the env broadcasts a model-based extrapolation: the plan
            obtained by holding u constant over the horizon from the current state.
        max_cycles: Truncate after this many steps (default: the scenario duration).
        caching: Reuse what cannot change: the observation bookkeeping once fixed delays have
            settled, a repeated share request's projection, the target track of the last
            episode, settled diagnoses. ``False`` recomputes all of it every step (tests check
            that both give the same rollouts, bit for bit).
        record: What :attr:`log` keeps of an episode: ``"full"`` (an :class:`EpisodeLog` of
            every state, input and plan, for :func:`drhc_env.rollout`'s trajectories and
            plots; it grows with the episode), ``"metrics"`` (an
            :class:`~drhc_env.metrics_stream.EpisodeMetrics`: the DESIGN §4 metrics folded in
            step by step, memory independent of the episode length) or ``"none"`` (nothing; an
            RL training loop needs no log).
        **overrides: Scenario overrides (see :data:`drhc_env.scenarios.OVERRIDES`).

    Out-of-range inputs are saturated to U (the actuator's physical behaviour); NaN/inf in u or
    plan, or wrong shapes, raise ``ValueError`` naming the agent. Bandwidth shares are projected
    onto {s ≥ 0, Σ s ≤ 1} (a row with NaN or +inf becomes the equal split of eq. 7.40);
    ``network_stats()["alloc_projected"]`` counts how often.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "drhc_fleet_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: ScenarioConfig | str = "formation_lti_3",
        render_mode: str | None = None,
        action_mode: str = "plan",
        max_cycles: int | None = None,
        caching: bool = True,
        record: str = "full",
        **overrides: Any,
    ) -> None:
        if record not in RECORD_MODES:
            raise ValueError(f"record must be one of {RECORD_MODES}, got {record!r}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']},"
                f" got {render_mode!r}"
            )
        cfg = scenario_config(scenario, overrides)
        steps = check_max_cycles(max_cycles)
        where = "" if steps is None else "max_cycles"  # the record, before anything is built
        check_memory(cfg, steps, where, metrics=False, record=record)  # rollout adds metrics
        super().__init__(cfg, action_mode, steps, caching)
        self.render_mode = render_mode
        self.record = record
        self.agents: list[str] = []
        self._actions = ActionReader(
            self.possible_agents,
            m=self.model.m,
            plan_shape=self.plan_shape,
            max_followers=self._fmax,
            plan_actions=action_mode == "plan",
        )
        # Entropy is drawn at the first unseeded reset, not here: copies of a never-reset env
        # (SuperSuit, vector wrappers) must not replay one episode.
        self._seed_seq: np.random.SeedSequence | None = None
        shape = (self.n_vehicles * self.model.n,)
        self.state_space = spaces.Box(-np.inf, np.inf, shape, dtype=np.float64)
        """The space of :meth:`state` (every vehicle's state, concatenated)."""
        self._renderer: Any = None
        self.tube_overlay: np.ndarray | None = None
        """(N_v, 2) tube half-widths α in m per position axis that ``render()`` draws around the
        vehicles (thesis Ch. 5); set by the runner from controllers with ``tube_radii()``, or by
        you; cleared by ``reset``. Display only: nothing in the dynamics reads it."""
        self._reusable_targets: TargetTrack | None = None
        self.log: EpisodeLog | EpisodeMetrics | None = None
        """The episode's record (see ``record``); ``None`` before the first reset."""
        self._started = False
        self.k = 0

    # -- PettingZoo API (spaces and specs: FleetCore) ----------------------------------------
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, dict[str, Any]]]:
        """Start an episode. One RNG tree per seed: initial jitter, network jitter and loss.

        Args:
            seed: Seed of the episode's generator tree; ``None`` continues the current tree.
            options: ``{"initial_state": array (N_v, n)}`` replaces the scenario's start.
        """
        seed = check_seed(seed)
        opts = check_options(options)
        if seed is not None:
            self._seed_seq = np.random.SeedSequence(seed)
        elif self._seed_seq is None:
            self._seed_seq = np.random.SeedSequence()  # fresh OS entropy, once per instance
        episode = self._seed_seq.spawn(1)[0]
        init_seq, net_seq, diag_seq = episode.spawn(3)  # (the first two as with spawn(2))
        cfg = self.config
        positions = self._initial_positions(np.random.default_rng(init_seq))
        zero = np.zeros_like(positions)
        self.X = self.model.state_from_motion(positions, zero)
        if "initial_state" in opts:
            self.X = initial_state(opts["initial_state"], self.X.shape)
            positions = self.X[:, list(self.model.position_index)]
        track = self._reusable_targets
        if track is None or cfg.targets.mode == "antipodal":
            track = TargetTrack(cfg.targets, self.model, cfg.formation.slots, positions, self.dt)
            # Only antipodal targets depend on where the vehicles start; others are reused.
            reuse = self.caching and cfg.targets.mode != "antipodal"
            self._reusable_targets = track if reuse else None
        self._targets = track
        self.network.reset(np.random.default_rng(net_seq))
        if self.diagnosis is not None:
            self.diagnosis.reset(np.random.default_rng(diag_seq))
        self.tube_overlay = None
        self._settled: tuple[np.ndarray, ...] | None = None
        self._settled_ages: tuple[float, float] = (0.0, 0.0)
        self._age_total: tuple[float, float] = (0.0, 0.0)
        self.k = 0
        self.agents = self.possible_agents[:]
        self._plans = np.zeros((self.n_vehicles, *self.plan_shape))
        self._broadcast = self._plans
        self._u = np.zeros((self.n_vehicles, self.model.m))
        self._alloc_projected = 0
        self._alloc_key: bytes | None = None  # the last full-fleet share request, as bytes
        self._shares_sent: np.ndarray | None = None  # the shares the network holds a copy of
        self._alloc_key_projected = 0
        obs = self._observations()
        self._started = True
        self.log = self._new_log(track)
        if self.log is not None:
            if self.diagnosis is not None:
                self.log.diagnosis = self.diagnosis.record
            self.log.record_start(self.X, self._formation_error(self.X), self._age_total)
        if self.render_mode == "human":
            self.render()
        # the same keys as step()'s infos, so clients that build their spec from reset keep them
        e_vehicle = self._vehicle_error(self.X).tolist()
        return obs, {a: {"formation_error": e} for a, e in zip(self.agents, e_vehicle, strict=True)}

    def step(self, actions: Mapping[str, Any]) -> tuple[Any, ...]:
        """Apply every vehicle's action for one sampling period δ (DESIGN §3).

        The reward of vehicle i is minus its stage cost over the step (rectangle rule):
        (‖x^i − x^{c,i}‖²_Q + ‖u^i‖²_R + Σ_{j ∈ leaders} ‖x^i − x^j − r^{ij}‖²_S) δ, with the true
        states at t_{k+1} and the input applied on [t_k, t_{k+1}] (running terms of eq. 2.32).
        """
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        self._read_actions(actions)
        k = self.k
        u = self.model.saturate(self._u)  # out-of-range inputs are clipped, as an actuator would
        plans = (
            self._plans
            if self._held_input is None
            else self._held_input(self.X, u, self.network.plan_buffer(self.k))
        )
        self._broadcast = plans
        net = self.network
        ranged = net.needs_positions  # (range-dependent effects act on every lane)
        pos = self.X[:, self._pos] if ranged else None
        # Shares go to the network when they changed (a cached request keeps the same array).
        new_shares = self._shares_given and self._shares is not self._shares_sent
        net.send(k, plans, self._shares if new_shares else None, pos)
        if new_shares:
            self._shares_sent = self._shares
        if self.diagnosis is not None:
            self.diagnosis.send(k, pos)
        self.X = x = self._stepper(self.X, u)
        self.k = k = k + 1
        pos = x[:, self._pos] if ranged else None
        net.deliver(k, pos)
        if self.diagnosis is not None:
            self.diagnosis.deliver(k, pos)

        with np.errstate(over="ignore", invalid="ignore"):  # divergence is detected below
            free = self._errors_vanish(x)  # S = 0: every E^i is +0, summed or not
            e_vehicle = self._no_errors if free else self._vehicle_error(x)
            target = self._targets.at(k)
            track = _quadratic(x - target, self._Q)
            effort = _quadratic(u, self._R)
            stage = (track + effort + e_vehicle) * self.dt
        fe = 0.0 if free else float(_total(e_vehicle, None))
        # A non-finite state propagates into the stage costs (inf·0 and NaN·0 are NaN).
        diverged = not (fe <= self._divergence_bound and math.isfinite(_total(stage, None)))
        obs = self._observations(target)
        log = self.log
        if log is not None:
            log.record_step(
                k, x, u, plans, fe, track, effort, self.network.bandwidth_used, self._age_total
            )
        agents = self.agents
        if diverged:
            stage = np.where(np.isfinite(stage), stage, np.inf)
        rewards = {a: -r for a, r in zip(agents, stage.tolist(), strict=True)}  # exact negation
        truncated = k >= self.max_steps
        terminations = dict.fromkeys(agents, diverged)
        truncations = dict.fromkeys(agents, truncated and not diverged)
        infos = {a: {"formation_error": e} for a, e in zip(agents, e_vehicle.tolist(), strict=True)}
        if diverged and log is not None:
            log.diverged = True
        if diverged or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The global state: every vehicle's state, concatenated (N_v · n,)."""
        self._needs_reset("state")
        return np.asarray(self.X, dtype=float).ravel().copy()

    def target_at(self, k: int) -> np.ndarray:
        """The target states x^{c,i}(t_k) of every vehicle at step ``k``, (N_v, n) (a copy).

        The ground truth of the scenario: a decentralized controller knows only its own target,
        from its observation; this is for oracles, metrics and plots.
        """
        self._needs_reset("target_at")
        return self._targets.at(k).copy()

    @property
    def broadcast_plans(self) -> np.ndarray:
        """The plans (N_v, N + 1, n) the vehicles broadcast at the last step (read-only view).

        In ``action_mode="u"`` these are the held-input plans the env made for them.
        """
        self._needs_reset("broadcast_plans")
        view = self._broadcast.view()
        view.flags.writeable = False
        return view

    def _needs_reset(self, what: str) -> None:
        if not self._started:
            raise RuntimeError(f"{what}() needs an episode: call reset() first")

    def render(self) -> np.ndarray | None:
        """Draw vehicles, graph edges, targets and each vehicle's last broadcast plan."""
        if self.render_mode is None:
            return None
        self._needs_reset("render")
        if self._renderer is None:
            from drhc_env.render import FleetRenderer

            self._renderer = FleetRenderer(self, human=self.render_mode == "human")
        frame: np.ndarray | None = self._renderer.draw()
        return frame

    def close(self) -> None:
        """Close the render window, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def network_stats(self) -> dict[str, int]:
        """Message counters: sent = delivered + superseded + dropped_* + in_flight."""
        out = self.network.stats()
        out["alloc_projected"] = self._alloc_projected
        return out

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    # -- internals ----------------------------------------------------------------------------
    def _new_log(self, track: TargetTrack) -> EpisodeLog | EpisodeMetrics | None:
        cfg = self.config
        if self.record == "full":
            return EpisodeLog(
                self.links,
                track,
                self.model,
                self.dt,
                self.horizon_steps,
                self.max_steps,
                cfg.costs.S,
                cfg.safety.collision_radius,
            )
        if self.record == "metrics":
            radius = cfg.safety.collision_radius
            return EpisodeMetrics(self.links, self.model, self.dt, cfg.costs.S, radius)
        return None

    def _read_actions(self, actions: Mapping[str, Any]) -> None:
        """Validate the fleet's actions; nothing is changed unless all of them are valid."""
        u, plans, alloc, rows = self._actions.read(self.agents, actions, self._u, self._plans)
        self._u = u
        if plans is not None:
            self._plans = plans
        self._set_shares(alloc, rows)

    def _set_shares(self, alloc: np.ndarray, rows: list[int]) -> None:
        """Turn requested shares into feasible ones (clip at 0, scale rows down to sum 1).

        A row with NaN or +inf gets the equal split (eq. 7.40). Every changed row is counted.
        """
        self._shares_given = bool(rows)
        if not rows:
            return
        full = len(rows) == self.n_vehicles
        if full:
            # Allocators change their shares rarely: the same request projects to the same shares.
            key = alloc.tobytes() if self.caching else None
            if key is not None and key == self._alloc_key:
                self._alloc_projected += self._alloc_key_projected
                return
        exists = self._follower_exists if full else self._follower_exists[rows]
        equal = self.network.equal_shares if full else self.network.equal_shares[rows]
        uniform = full and self.links.uniform_followers
        requested = alloc if uniform else np.where(exists > 0, alloc, 0)
        s, changed = project_shares(requested, equal)
        projected = int(np.count_nonzero(changed))
        self._alloc_projected += projected
        if full:
            self._shares = s
            self._alloc_key, self._alloc_key_projected = key, projected
        else:
            self._shares = self.network.shares.copy()
            self._shares[rows] = s
            self._alloc_key = None

    def _observations(self, target: np.ndarray | None = None) -> dict[str, dict[str, np.ndarray]]:
        """Every agent's observation at step k (``target``: x^{c}(t_k), if already at hand)."""
        k = self.k
        if target is None:
            target = self._targets.at(k)
        x, tnow, plans, ages, offsets, leader_targets, mask, fdelay, acks, flags, t = (
            self._observation_arrays(target, k)
        )
        obs = {
            a: {
                "state": x[i],
                "target": tnow[i],
                "leader_plans": plans[i],
                "leader_ages": ages[i],
                "leader_offsets": offsets[i],
                "leader_targets": leader_targets[i],
                "leader_mask": mask[i],
                "follower_delays": fdelay[i],
                "ack_ages": acks[i],
                "fault_flags": flags[i],
                "time": t[i],
            }
            for i, a in enumerate(self.agents)
        }
        if self.diagnosis is not None:  # each vehicle's own diagnosis (Ch. 3, V_F^i of §4.1)
            dflags, dsince, ddevice = self.diagnosis.observation()
            for i, a in enumerate(self.agents):
                obs[a]["diagnosed_faults"] = dflags[i]
                obs[a]["diagnosed_since"] = dsince[i]
                obs[a]["diagnosed_device"] = ddevice[i]
        if self._knows_trajectory:
            tplan = self._targets.window(k, self.horizon_steps + 1).transpose(1, 0, 2).copy()
            for i, a in enumerate(self.agents):
                obs[a]["target_plan"] = tplan[i]
        return obs


def parallel_env(
    scenario: ScenarioConfig | str = "formation_lti_3",
    render_mode: str | None = None,
    **overrides: Any,
) -> FleetParallelEnv:
    """Build a :class:`FleetParallelEnv` (DESIGN §4): ``parallel_env("formation_lti_3", delay=3)``.

    Args:
        scenario: Scenario name, TOML path or :class:`ScenarioConfig`.
        render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
        **overrides: ``action_mode``, ``max_cycles``, ``caching`` and scenario overrides.
    """
    return FleetParallelEnv(scenario, render_mode=render_mode, **overrides)
