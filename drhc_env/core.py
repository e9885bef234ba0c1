"""What one fleet and many fleets stepped together share: the world and its array stages.

:class:`FleetCore` builds everything a scenario's env needs — the vehicle model and its exact
stepper, the link table, the network with its channel effects and device faults, the diagnosis
layer, the penalty weights — and computes the array stages of a step: the stage costs of
eq. 2.32 and every observation as an array over the vehicles.

- :class:`~drhc_env.env.FleetParallelEnv` is the core of one fleet with PettingZoo's per-agent
  dicts on top;
- :class:`~drhc_env.vector.env.FleetVectorEnv` is the core of B fleets stepped as one union fleet
  (:mod:`drhc_env.network.fleets`): B·N_v rows whose arrays reshape to (B, N_v, …).

There is one world model: the union runs the same network, effects, diagnosis and costs.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from drhc_env.diagnosis.layer import DiagnosisLayer
from drhc_env.env_args import check_max_cycles
from drhc_env.held_input import HeldInputPlans
from drhc_env.models import VehicleModel
from drhc_env.network import FaultSchedule, LinkTable, Network, build_effects
from drhc_env.network.faults import FleetFaultSchedule
from drhc_env.network.fleets import FleetClock
from drhc_env.network.payload import HeldInputPayload
from drhc_env.scenarios import ScenarioConfig, apply_overrides, load_scenario, parse_scenario
from drhc_env.spaces import action_space, observation_space
from drhc_env.spec import AgentSpec, cost_weights

ACTION_MODES = ("plan", "u")
_total = np.add.reduce  # called with axis=None: the sum of all elements, without .sum()'s wrapper

OBSERVATION_KEYS = ("state", "target", "leader_plans", "leader_ages", "leader_offsets",
                    "leader_targets", "leader_mask", "follower_delays", "ack_ages", "fault_flags",
                    "time")  # fmt: skip
"""The keys of :meth:`FleetCore._observation_arrays`, in its order (always present)."""
DIAGNOSIS_KEYS = ("diagnosed_faults", "diagnosed_since", "diagnosed_device")
"""The keys a diagnoser adds (scenario ``[diagnosis] mode``)."""


def weights(m: np.ndarray) -> np.ndarray:
    """A penalty matrix as its diagonal when it is diagonal (cheaper quadratic forms)."""
    return np.diag(m).copy() if np.count_nonzero(m - np.diag(np.diag(m))) == 0 else m


def quadratic(d: np.ndarray, w: np.ndarray) -> np.ndarray:
    """‖d‖²_W along the last axis; ``w`` is a diagonal (1-D) or a full matrix.

    The diagonal case is ``dot`` (the same BLAS product as ``@``, bit for bit — a test checks
    it — without the generalized ufunc's overhead).
    """
    out: np.ndarray = (d * d).dot(w) if w.ndim == 1 else ((d @ w) * d).sum(axis=-1)
    return out


SMALL_STATES = 1e300
"""Below this Σ x² (|x| < 1e150) every link's ‖x^i − x^j − r^{ij}‖² is finite."""


def uncoupled(links: LinkTable, s: np.ndarray) -> bool:
    """Whether the formation cost vanishes (S = 0) for :func:`vehicle_errors`'s shortcut."""
    return not s.any() and bool(np.max(np.abs(links.offset), initial=0.0) < 1e150)


def vehicle_errors(links: LinkTable, x: np.ndarray, s: np.ndarray, zero: bool) -> np.ndarray:
    """E^i = Σ_{j ∈ leaders(i)} ‖x^i − x^j − r^{ij}‖²_S per vehicle (eq. 4.9), (rows,).

    Without formation costs (``zero``: :func:`uncoupled`) and with states of moderate size
    every term is an exact +0 (d² · 0 for a finite d²), so the sums are returned as zeros
    without computing them; large or non-finite states take the full computation, whose
    inf · 0 = NaN flags divergence.

    Args:
        links: The link table of the rows.
        x: The states (rows, n).
        s: S as its diagonal (1-D) or a matrix (:func:`weights`).
        zero: ``uncoupled(links, s)``.
    """
    if errors_vanish(x, zero):
        return np.zeros(len(x))
    return links.per_receiver(quadratic(links.differences(x) - links.offset, s))


def errors_vanish(x: np.ndarray, zero: bool) -> bool:
    """Whether every E^i(x) is an exact +0: ``zero`` (:func:`uncoupled`) and moderate states."""
    if not zero:
        return False
    flat = x.reshape(-1)
    return bool(flat.dot(flat) < SMALL_STATES)  # False for NaN and inf


def scenario_config(scenario: ScenarioConfig | str, overrides: dict[str, Any]) -> ScenarioConfig:
    """The validated config of a scenario name, TOML path or config, with ``overrides``."""
    if not isinstance(scenario, ScenarioConfig):
        return load_scenario(scenario, **overrides)
    if overrides:  # re-validate the config's own table, wherever it came from
        return parse_scenario(apply_overrides(scenario.raw, overrides), scenario.name)
    return scenario


class FleetCore:
    """The world, network and array stages of ``n_fleets`` independent copies of a fleet.

    Args:
        cfg: The scenario.
        action_mode: ``"plan"`` or ``"u"`` (see :class:`~drhc_env.env.FleetParallelEnv`).
        max_cycles: Truncate after this many steps (default: the scenario duration).
        caching: Reuse what cannot change (see :class:`~drhc_env.env.FleetParallelEnv`).
        n_fleets: B, the number of fleets of a union.
        union: Build the union fleet of :mod:`drhc_env.network.fleets` (per-fleet clocks,
            counters and random streams), even of one fleet; ``False``: one plain fleet.

    Attributes:
        n_vehicles: N_v, vehicles per fleet.
        links: The link table of the rows (one fleet's, or the union's).
        fleet_links: One fleet's link table.
    """

    def __init__(
        self,
        cfg: ScenarioConfig,
        action_mode: str,
        max_cycles: int | None,
        caching: bool,
        n_fleets: int = 1,
        union: bool = False,
    ) -> None:
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        self.config = cfg
        self.caching = bool(caching)
        self.action_mode = action_mode
        self.n_fleets = b = int(n_fleets)
        self.model: VehicleModel = cfg.make_model()
        self.n_vehicles = nv = cfg.n_vehicles
        self.dt = cfg.timing.dt
        self.horizon_steps = cfg.timing.horizon_steps
        max_cycles = check_max_cycles(max_cycles)
        self.max_steps = cfg.timing.episode_steps if max_cycles is None else max_cycles
        self.possible_agents = [f"vehicle_{i + 1}" for i in range(nv)]
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._stepper = self.model.make_stepper(self.dt)
        n, h = self.model.n, self.horizon_steps + 1
        self.plan_shape = (h, n)
        """(N + 1, n): the shape of one vehicle's plan (action ``plan``, observation rows)."""

        # Links: (follower, leader) arcs; the leader sends its plan to the follower.
        graph = cfg.graph
        self.graph = graph
        one = LinkTable.from_formation(graph, cfg.formation.slots, self.model)
        self.fleet_links = one
        if not union and b != 1:
            raise ValueError(f"{b} fleets need union=True")
        self.clock = FleetClock(b) if union else None
        self.links = links = one.tiled(b) if union else one
        """The links, slot maps and offsets r^{ij} of the rows (read-only, shared with the
        network, the diagnosis layer, the episode log and the renderer)."""
        self._lmax, self._fmax = links.max_leaders, links.max_followers
        channel = cfg.link_settings(n)
        schedule = FaultSchedule(nv, cfg.faults)
        faults = FleetFaultSchedule(schedule, b) if union else schedule
        effects = build_effects(cfg.network.effects)
        # A union in action_mode="u" sends (x, u) and rebuilds held-input plans where they are
        # read (drhc_env.network.payload); one fleet sends the plans its episode log records.
        payload = (
            HeldInputPayload(self._stepper, n, self.model.m, self.horizon_steps)
            if union and action_mode == "u" and self.model.is_lti
            else None
        )
        # Ch. 3 diagnosis: Healthy/Acknowledgment signals and a diagnoser (None when off).
        self.diagnosis = (
            DiagnosisLayer(cfg.diagnosis, graph, one, channel, faults, effects, caching, self.clock)
            if cfg.diagnosis.enabled
            else None
        )
        self.network = Network(
            links,
            self.plan_shape,
            channel,
            faults,
            effects,
            signal_rate=None if self.diagnosis is None else self.diagnosis.signal_rate,
            clock=self.clock,
            payload=payload,
        )
        rows = b * nv
        self._pos = list(self.model.position_index)
        self._follower_exists = links.follower_mask.astype(float)
        self._obs_leader = links.sender_padded[links.leader_link]
        self._obs_offsets = links.offset_padded[links.leader_link]
        self._has_column = links.leader_mask[:, :, None]
        self._has_faults = bool(cfg.faults)
        self._knows_trajectory = cfg.targets.knowledge == "trajectory"
        self._no_flags = np.zeros((rows, 1 + self._lmax))
        self._ones_col = np.ones((rows, 1))
        self._divergence_bound = cfg.safety.divergence_bound

        # Specs and spaces are built per agent on first use (a 1,000-vehicle fleet would
        # otherwise build 14,000 gymnasium Boxes up front), then the same object every call.
        self._specs: dict[str, AgentSpec] = {}
        self._obs_spaces: dict[str, Any] = {}
        self._act_spaces: dict[str, Any] = {}
        self._max_age = float(self.max_steps + 1)
        self._max_delay = float(self.network.capacity + 1)  # capacity + 1: overdue
        self._Q, self._R, self._S = (
            weights(cfg.costs.Q),
            weights(cfg.costs.R),
            weights(cfg.costs.S),
        )
        self._uncoupled = uncoupled(links, self._S)
        self._no_errors = np.zeros(rows)  # E^i when they vanish (read-only, shared)
        self._no_errors.setflags(write=False)
        self._held_input = (  # the plans broadcast in action_mode="u"
            HeldInputPlans(self.model, self._stepper, self.horizon_steps)
            if action_mode == "u"
            else None
        )
        self.X = np.zeros((rows, n))
        """The states of every row (N_v, n), or (B · N_v, n) for a union; set by ``reset``."""
        self._settled: tuple[np.ndarray, ...] | None = None
        self._settled_ages: tuple[float, float] = (0.0, 0.0)
        self._age_total: tuple[float, float] = (0.0, 0.0)
        self.k = 0

    # -- spaces and specs (per agent of one fleet) --------------------------------------------
    def observation_space(self, agent: str) -> Any:
        """The observation space of ``agent`` (the same object on every call)."""
        space = self._obs_spaces.get(agent)
        if space is None:
            if agent not in self._index:
                raise KeyError(self._unknown(agent))
            space = self._obs_spaces[agent] = observation_space(
                self.agent_spec(agent),
                self._max_age,
                self._max_delay,
                self._knows_trajectory,
                self.diagnosis is not None,
            )
        return space

    def action_space(self, agent: str) -> Any:
        """The action space of ``agent`` (the same object on every call)."""
        space = self._act_spaces.get(agent)
        if space is None:
            if agent not in self._index:
                raise KeyError(self._unknown(agent))
            plan_actions = self.action_mode == "plan"
            space = self._act_spaces[agent] = action_space(self.agent_spec(agent), plan_actions)
        return space

    def agent_spec(self, agent: str) -> AgentSpec:
        """What vehicle ``agent`` knows a priori (model, penalties, horizon, leaders, offsets)."""
        spec = self._specs.get(agent)
        if spec is None:
            if agent not in self._index:
                raise ValueError(self._unknown(agent))
            spec = self._specs[agent] = self._make_spec(agent)
        return spec

    def _unknown(self, agent: str) -> str:
        return f"unknown agent {agent!r}; agents: {self.possible_agents}"

    def _make_spec(self, agent: str) -> AgentSpec:
        i = self._index[agent]
        c = self.config
        one = self.fleet_links
        leaders = self.graph.leaders(i)
        offsets = one.offset[one.leader_link[i, : len(leaders)]].copy()
        return AgentSpec(
            agent=agent,
            index=i,
            model=self.model,
            dt=self.dt,
            horizon_steps=self.horizon_steps,
            **cost_weights(c.costs),
            leaders=tuple(self.possible_agents[j] for j in leaders),
            followers=tuple(self.possible_agents[j] for j in self.graph.followers(i)),
            leader_offsets=offsets,
            n_vehicles=self.n_vehicles,
            graph_kind=self.graph.kind,
            max_leaders=self._lmax,
            max_followers=self._fmax,
            bandwidth=self.network.settings.bandwidth,
            packet_bytes=self.network.settings.packet_bytes,
            collision_radius=c.safety.collision_radius,
            target_knowledge=c.targets.knowledge,
            delay_bound=self.network.capacity,
        )

    def _initial_positions(self, rng: np.random.Generator) -> np.ndarray:
        """One fleet's start positions (N_v, 2) in m (the jitter drawn from ``rng``)."""
        ini = self.config.initial
        nv = self.n_vehicles
        if ini.kind == "circle":
            ang = 2 * np.pi * np.arange(nv) / nv
            base = ini.center + ini.radius * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        elif ini.kind == "positions":
            assert ini.positions is not None
            base = ini.positions.copy()
        else:
            base = ini.center + self.config.formation.slots
        if ini.jitter > 0:
            r = ini.jitter * np.sqrt(rng.random(nv))
            a = 2 * np.pi * rng.random(nv)
            base = base + np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)
        return np.asarray(base, dtype=float)

    # -- array stages ---------------------------------------------------------------------------
    def _vehicle_error(self, x: np.ndarray) -> np.ndarray:
        """E^i = Σ_{j ∈ leaders(i)} ‖x^i − x^j − r^{ij}‖²_S per vehicle (eq. 4.9)."""
        return vehicle_errors(self.links, x, self._S, self._uncoupled)

    def _errors_vanish(self, x: np.ndarray) -> bool:
        """Whether every E^i(x) is an exact +0 (:func:`errors_vanish`)."""
        return errors_vanish(x, self._uncoupled)

    def _formation_error(self, x: np.ndarray) -> float:
        """Σ_i E^i(t), eq. 4.9."""
        return float(_total(self._vehicle_error(x), None))

    def _observation_arrays(
        self, target: np.ndarray, local: int | np.ndarray, plans: bool = True
    ) -> tuple[Any, ...]:
        """Every row's observation at step k, one array per key of :data:`OBSERVATION_KEYS`.

        Args:
            target: x^{c}(t_k) of every row (N_v, n), or of the union.
            local: The step in the episode: k for one fleet, (B,) per fleet of a union.
            plans: Whether to gather the leaders' plans (else ``None`` in their place).
        """
        k, net, links = self.k, self.network, self.links
        single = self.clock is None
        earliest = local if single else int(local.min())  # type: ignore[union-attr]
        has = links.leader_mask
        held = net.held_leader_plans() if plans else None
        settle = net.settle_step
        if self._settled is not None and settle is not None and earliest > settle:
            # Fixed delays after the first plans and acks arrived: the bookkeeping is constant.
            settled = self._settled
            mask, ages = settled[0].copy(), settled[1].copy()
            fdelay, acks = settled[2].copy(), settled[3].copy()
            age_total = self._settled_ages
        else:
            sent = net.plans.held_ext[links.leader_link]
            mask = (sent >= 0).astype(float)
            ages = (k - sent) * mask
            fdelay = net.delay_ext[links.follower_link] * self._follower_exists
            acked = net.acked_ext[links.follower_link]
            acks = np.where(acked >= 0, k - acked, -1).astype(float)
            age_total = (float(_total(ages, None)), float(_total(mask, None))) if single else (0, 0)
            if self.caching and settle is not None and earliest == settle:
                self._settled = (mask, ages, fdelay, acks)
                self._settled_ages = age_total
                mask, ages, fdelay, acks = (a.copy() for a in self._settled)
        if self._has_faults:
            status = net.faults.status(local * self.dt)
            tx, rx = status.tx_faulty, status.rx_faulty
            link_faulty = tx[links.sender_padded] | rx[links.receiver_padded]
            own = (tx | rx)[:, None]
            leader_faulty = has & link_faulty[links.leader_link]
            flags = np.concatenate([own, leader_faulty], axis=1).astype(float)
        else:
            flags = self._no_flags.copy()
        tnow = target.copy()
        x = self.X.copy()
        offsets = self._obs_offsets.copy()
        leader_targets = target.take(self._obs_leader, axis=0) * self._has_column
        if single:
            t = self._ones_col * (k * self.dt)
        else:
            t = np.repeat(local * self.dt, self.n_vehicles)[:, None]
        self._age_total = age_total
        return x, tnow, held, ages, offsets, leader_targets, mask, fdelay, acks, flags, t
