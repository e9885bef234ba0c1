"""``tube_drhc``: the fault-tolerant Tube-DRHC of Algorithm 5.3 (thesis §5.3, Problem 5.3).

The delayed DRHC of Ch. 4 (:class:`~controllers.drhc.DelayedDRHC`, tail estimation) plus, for a
vehicle *involved in a fault*:

* the manoeuvrability constraint |u_{t_k}(t) − u_{t_{k−1}}(t)| ≤ μ on the overlap
  [t_k, t_{k−1} + T] (5.31f): the own inputs h = 0 … N − 2 stay within μ of the previous plan's
  inputs h + 1 (the last input, beyond the overlap, is free in U). It is a box on the inputs, so
  the problem stays a QP (or the same NLP) and the shifted previous plan remains feasible;
* the desired offsets enlarged by the tube radius around each delayed leader (5.28–5.29):
  r^{ij} ← r^{ij} + sign(r^{ij}) α^j on the position axes, where α^j is the leader's tube at its
  plan's age d (eq. 5.9 with β(d) = d³ δ μ′μ for LTI models; the Alg. 5.2 table at t_k for
  nonlinear ones, constant over the horizon).

Involved (decentralized: from the observation only): the own device or a leader link is faulty
(by the vehicle's own diagnosis ``diagnosed_faults`` when the scenario runs a diagnoser, Ch. 3;
by the ground-truth ``fault_flags`` without one or with ``oracle_diagnosis``), or an outgoing
link is slow (``follower_delays`` > 1: the followers see this vehicle's plans late, so it must
restrict its manoeuvrability for their tubes to hold).

Formations (§5.3.2): ``"tight"`` enlarges only the offsets to delayed leaders (the thesis's
default); ``"loose"`` enlarges every offset of an involved vehicle radially by the largest tube
radius, r ← r (‖r‖ + α*)/‖r‖, keeping the formation's shape. A vehicle that neither sees a fault
nor a delayed leader cannot know about it, so in a decentralized fleet "loose" spreads only as
far as the fault is observed.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, ClassVar, Literal

import numpy as np

from controllers.drhc import DRHCController, StepChanges
from controllers.settings import DRHCSettings
from controllers.tubes.monitor import TubeMonitor
from controllers.tubes.provider import TubeRadii
from controllers.tubes.report import default_mu
from drhc_env.controller import ControllerError, settings_from
from drhc_env.spec import AgentSpec


@dataclass(frozen=True)
class TubeSettings:
    """Settings of the tube controllers (next to :class:`~controllers.settings.DRHCSettings`).

    Attributes:
        mu: Manoeuvrability μ on every input component (input units); ``None``: 2.5 % of the
            range of U (:func:`~controllers.tubes.report.default_mu`). The same μ is assumed for
            the neighbours (homogeneous fleet).
        formation: ``"tight"`` or ``"loose"`` (§5.3.2).
        min_delay: Leaders whose plan is at least this old (steps) get a tube (1: always).
        tube_method: LTI tube method: ``"auto"``, ``"lmi"`` or ``"gramian"``.
        tube_starts: Multi-start count of the nonlinear tube NLPs (Alg. 5.2).
    """

    mu: float | None = None
    formation: Literal["tight", "loose"] = "tight"
    min_delay: int = 2
    tube_method: Literal["auto", "lmi", "gramian"] = "auto"
    tube_starts: int = 4

    def __post_init__(self) -> None:
        if self.mu is not None and not (np.isfinite(self.mu) and self.mu >= 0):
            raise ValueError(f"mu must be finite and >= 0, got {self.mu}")
        if self.min_delay < 1:
            raise ValueError(f"min_delay must be >= 1, got {self.min_delay}")
        if self.tube_starts < 1:
            raise ValueError(f"tube_starts must be >= 1, got {self.tube_starts}")


def split_settings(
    settings: Mapping[str, Any], own: type[Any], owner: str
) -> tuple[dict[str, Any], Any]:
    """Split ``settings`` into the DRHC ones and ``own`` (a dataclass); unknown keys raise."""
    mine = {f.name for f in fields(own)}
    base = {f.name for f in fields(DRHCSettings)}
    unknown = sorted(set(settings) - mine - base)
    if unknown:
        raise ControllerError(
            f"{owner}: unknown setting(s) {unknown}; allowed: {sorted(mine | base)}"
        )
    return (
        {k: v for k, v in settings.items() if k in base},
        settings_from(own, {k: v for k, v in settings.items() if k in mine}, owner),
    )


@dataclass(frozen=True)
class _TubeView:
    """What Alg. 5.3 derives from one observation's fault and leader data (see ``tube_view``).

    Attributes:
        involved: Whether the vehicle is involved in a fault (the box 5.31f applies).
        tubes: α^j tables (N + 1, p) per leader slot with a tube.
        now: α^j (p,) at t_k per leader agent name with a tube (for plots).
        offsets: The enlarged offsets (5.28–5.29), read-only; ``None`` without tubes.
        ages: Eq. 4.2's leader ages (d = 1 outside V_F^i), read-only; ``None`` without a
            fault source (:meth:`~controllers.drhc.DRHCController.delay_free_ages`).
    """

    involved: bool
    tubes: dict[int, np.ndarray]
    now: dict[str, np.ndarray]
    offsets: np.ndarray | None
    ages: np.ndarray | None = None


class TubeDRHC(DRHCController):
    """Alg. 5.3: delayed DRHC with manoeuvrability bound (5.31f) and tube-enlarged offsets."""

    name: ClassVar[str] = "tube_drhc"
    default_tail: ClassVar[str] = "estimate"

    def __init__(self, **settings: Any) -> None:
        base, self.tube_settings = split_settings(settings, TubeSettings, self.name)
        super().__init__(**base)

    def reset(self, spec: AgentSpec, seed: int | None = None) -> None:
        """Prepare the problems and the tube radii (offline: LMI/Gramian or Alg. 5.2 cache)."""
        super().reset(spec, seed)
        ts = self.tube_settings
        model = spec.model
        self.mu = default_mu(model) if ts.mu is None else np.full(model.m, float(ts.mu))
        nonlinear = {} if model.is_lti else {"starts": ts.tube_starts}
        self.radii = TubeRadii(model, spec.dt, spec.horizon_steps, ts.tube_method, **nonlinear)
        if not model.is_lti:  # Alg. 5.2 is offline work: every deliverable delay, here, not in act
            self.radii.precompute(range(1, spec.delay_bound + 1), self.mu)
        self.monitor = TubeMonitor()
        self._now_tubes: dict[str, np.ndarray] = {}
        self._view_key: tuple[object, ...] | None = None
        self._view = _TubeView(False, {}, {}, None)
        self.constrained_steps = 0
        self.enlarged_steps = 0
        self._prepare_box(spec)

    # -- Alg. 5.3 -----------------------------------------------------------------------------
    def involved(self, obs: Mapping[str, np.ndarray], flags: np.ndarray | None = None) -> bool:
        """Whether this vehicle is involved in a fault (own/leader fault, or slow followers).

        ``flags``: this step's :meth:`fault_view`, if the caller has it.
        """
        flags = self.fault_view(obs) if flags is None else flags
        if flags.max() > 0.5:
            return True
        nf = self._n_followers
        return nf > 0 and max(obs["follower_delays"][:nf].tolist()) > 1.5

    def fault_view(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Faulty-or-not of [own device, leader slots] that Alg. 5.3 acts on.

        :meth:`fault_source` (own diagnosis, or ground truth with ``oracle_diagnosis``); the
        ground-truth ``fault_flags`` when the scenario runs no diagnoser.
        """
        flags = self.fault_source(obs)
        return np.asarray(obs["fault_flags"]) if flags is None else flags

    def leader_tubes(
        self, obs: Mapping[str, np.ndarray], flags: np.ndarray | None = None
    ) -> dict[int, np.ndarray]:
        """α^j tables (N + 1, p) per leader slot that gets a tube (delayed or faulty)."""
        faulty = (self.fault_view(obs) if flags is None else flags).tolist()
        ages = obs["leader_ages"].tolist()
        min_delay = self.tube_settings.min_delay
        out = {}
        for slot, present in enumerate(obs["leader_mask"].tolist()):
            if present > 0.5:
                d = max(round(ages[slot]), 1)
                if d >= min_delay or faulty[1 + slot] > 0.5:
                    out[slot] = self.radii.table(d, self.mu)
        return out

    def enlarged_offsets(
        self, obs: Mapping[str, np.ndarray], tubes: Mapping[int, np.ndarray]
    ) -> np.ndarray:
        """The offsets r^{ij} after eqs. 5.28–5.29 (tight) or the radial expansion (loose)."""
        offsets = np.array(obs["leader_offsets"], dtype=float)
        if not tubes:
            return offsets
        pos = self._pos
        now = self._alpha_now(obs, tubes)
        if self.tube_settings.formation == "tight":
            for s, alpha in now.items():
                r = offsets[s, pos]
                offsets[s, pos] = r + np.sign(r) * alpha
            return offsets
        r = offsets[:, pos]
        norm = np.linalg.norm(r, axis=1)
        grow = max(float(alpha.max()) for alpha in now.values())
        scale = np.where(
            (obs["leader_mask"] > 0.5) & (norm > 0),
            (norm + grow) / np.where(norm > 0, norm, 1.0),
            1.0,
        )
        offsets[:, pos] = r * scale[:, None]
        return offsets

    def act(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Steps 2–7 of Alg. 5.3 for one observation."""
        if self._spec is None:
            raise RuntimeError(f"{self.name}: call reset(spec) before act()")
        view = self.tube_view(obs)
        if view.tubes or self.monitor.pending_slots():
            self._track_tubes(obs, view.tubes, view.now)
        else:  # nothing to check or store (the usual case)
            self._now_tubes = view.now
        own_box = self.manoeuvrability_box() if view.involved else None
        self.constrained_steps += own_box is not None
        self.enlarged_steps += view.offsets is not None
        return self.plan(obs, StepChanges(view.ages, view.offsets, own_box=own_box))

    def tube_view(self, obs: Mapping[str, np.ndarray]) -> _TubeView:
        """Involvement, leader tubes and enlarged offsets for this observation.

        They depend only on the fault flags, the leader mask, ages and offsets and the follower
        delays, which stay the same for long stretches (a fault lasts seconds), so the last
        view is reused while those arrays are unchanged.
        """
        source = self.fault_source(obs)  # the fault flags, read once per step
        flags = np.asarray(obs["fault_flags"]) if source is None else source
        key = (
            source is None,
            flags.tobytes(),
            obs["leader_mask"].tobytes(),
            obs["leader_ages"].tobytes(),
            obs["leader_offsets"].tobytes(),
            obs["follower_delays"].tobytes(),
        )
        if key == self._view_key:
            return self._view
        involved = self.involved(obs, flags)
        tubes = self.leader_tubes(obs, flags) if involved else {}
        offsets = None
        if tubes:
            offsets = self.enlarged_offsets(obs, tubes)
            offsets.setflags(write=False)  # handed to every step that reuses this view
        ages = None
        if source is not None:  # eq. 4.2, as delay_free_ages gives it
            ages = np.where(source[1:] > 0.5, obs["leader_ages"], 1.0)
            ages.setflags(write=False)
        view = _TubeView(involved, tubes, self._radii_by_leader(obs, tubes), offsets, ages)
        self._view_key, self._view = key, view
        return view

    def _prepare_box(self, spec: AgentSpec) -> None:
        """N_f, the position axes and μ over the overlap of eq. 5.31f."""
        self._n_followers = len(spec.followers)
        self._overlap = spec.horizon_steps - 1  # inputs h = 0 … N − 2 of eq. 5.31f
        first, second = spec.model.position_index
        # a basic slice when possible: plan[:, pos] is then a view (the monitor keeps it)
        self._pos: slice | np.ndarray = (
            slice(first, second + 1, second - first)
            if second > first
            else np.array(spec.model.position_index)
        )
        self.set_mu(self.mu)

    def set_mu(self, mu: np.ndarray) -> None:
        """Use μ (m,) for the manoeuvrability box from now on (Alg. 5.4 lowers it per step)."""
        self.mu = mu
        self._view_key = None  # the leader tubes depend on μ
        # μ on the overlap (the last input is beyond it: free in U)
        self._mu_rows = np.tile(mu, (self._overlap, 1))

    def manoeuvrability_box(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Bounds (N − 1, m) of eq. 5.31f on the overlap (None before a previous plan).

        Around the previous plan's inputs u_{t_{k−1}}(t_k + hδ), h = 0 … N − 2; the problem
        intersects them with U and leaves the last input in U (:data:`~controllers.problem.OwnBox`).
        ``act`` keeps only finite plans (a non-finite solve is replaced by the fallback).
        """
        prev = self._prev
        if prev is None:
            return None
        ahead = prev.u[1:]
        return ahead - self._mu_rows, ahead + self._mu_rows

    def _alpha_now(
        self, obs: Mapping[str, np.ndarray], tubes: Mapping[int, np.ndarray]
    ) -> dict[int, np.ndarray]:
        """α^j (p,) at t_k per slot with a tube: its table at the plan's age d."""
        ages = obs["leader_ages"].tolist()
        return {s: tab[min(max(round(ages[s]), 1), len(tab) - 1)] for s, tab in tubes.items()}

    def _radii_by_leader(
        self, obs: Mapping[str, np.ndarray], tubes: Mapping[int, np.ndarray]
    ) -> dict[str, np.ndarray]:
        """:meth:`_alpha_now` keyed by the leaders' agent names (what :meth:`tube_radii` gives)."""
        leaders = self._spec.leaders if self._spec is not None else ()
        return {leaders[s]: a for s, a in self._alpha_now(obs, tubes).items() if s < len(leaders)}

    def tube_radii(self) -> dict[str, np.ndarray]:
        """α^j (p,) now, by leader agent name, of the tubes this step used (for plots)."""
        return dict(self._now_tubes)

    def _track_tubes(
        self,
        obs: Mapping[str, np.ndarray],
        tubes: Mapping[int, np.ndarray],
        now: dict[str, np.ndarray],
    ) -> None:
        """Feed the tube monitor with this step's held plans and tubes; keep ``now`` for plots."""
        pending = self.monitor.pending_slots()
        self._now_tubes = now
        if not tubes and not pending:  # nothing to check or store (the usual case)
            return
        spec = self._spec
        assert spec is not None
        # Only slots with a tube now or a prediction pending need the monitor (it has nothing
        # to check or store for the others).
        k = round(float(obs["time"][0]) / spec.dt)
        ages = obs["leader_ages"].tolist()
        for slot, present in enumerate(obs["leader_mask"].tolist()):
            if present > 0.5 and (slot in tubes or slot in pending):
                send = k - round(ages[slot])
                plan = obs["leader_plans"][slot]
                self.monitor.update(slot, send, plan[:, self._pos], tubes.get(slot))

    def counters(self) -> dict[str, float]:
        """Solver counters plus the tube counters (checks, violations, constrained steps)."""
        return {
            **super().counters(),
            **self.monitor.counters(),
            "manoeuvrability_steps": float(self.constrained_steps),
            "enlarged_steps": float(self.enlarged_steps),
            "tube_lookups_beyond_precomputed": float(self.radii.substituted),
        }
