"""The link table: every directed link of the fleet and how vehicles' slots map onto it.

A link l carries the plans of its *sender* (a leader j) to its *receiver* (a follower i) for the
arc (i, j) of the interaction graph (§2.2.1). Links are numbered in the graph's arc order (sorted
by (receiver, sender) for the graphs of scenarios); a vehicle's leader slots hold its leaders in
increasing order, its follower slots its followers in increasing order.

Per-vehicle arrays with a fixed number of slots (leaders L, followers F) point into the links;
unused slots point at the *padding link* ``n_links``, one past the last. Arrays gathered through
the slots therefore carry one extra row (``*_padded``) that is never written and reads as
"nothing": zero offsets, no plan, no acknowledgment.

One table is built per env from the graph and the formation, and shared read-only by the env,
the network, the diagnosis layer, the episode log and the renderer.
"""

from __future__ import annotations

from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
from scipy import sparse

from drhc_env.graph import InteractionGraph

if TYPE_CHECKING:
    from drhc_env.models import VehicleModel


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _slot_table(owner: np.ndarray, order: np.ndarray, n_rows: int) -> tuple[np.ndarray, np.ndarray]:
    """Each link's slot among its owner's links, and the (owners, slots) table of links.

    Args:
        owner: Owner vehicle per link (the receiver for leader slots, the sender for followers).
        order: The links sorted by owner, and within an owner in slot order.
        n_rows: Number of vehicles.

    Returns:
        The slot per link, and the link per (owner, slot), ``n_links`` where a slot is unused.
    """
    n_links = len(owner)
    counts = np.bincount(owner, minlength=n_rows)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.intp)
    slot = np.empty(n_links, dtype=np.intp)
    slot[order] = np.arange(n_links) - starts[owner[order]]
    table = np.full((n_rows, max(int(counts.max(initial=0)), 1)), n_links, dtype=np.intp)
    table[owner, slot] = np.arange(n_links)
    return slot, table


class LinkTable:
    """Links, slot maps both ways, formation offsets r^{ij} and the incidence of a fleet.

    Args:
        graph: The interaction graph; its arcs (follower, leader) become the links.
        offsets: r^{ij} per arc (n_links, n) in state coordinates: the desired x^i − x^j.

    Attributes:
        n_vehicles: N_v.
        n_links: Number of links (arcs).
        receiver: (n_links,) the follower i of each link.
        sender: (n_links,) the leader j of each link.
        offset: (n_links, n) r^{ij}; ``offset_padded`` has a zero row for the padding link.
        leader_slot: (n_links,) slot of each link among its receiver's leaders.
        follower_slot: (n_links,) slot of each link among its sender's followers (by receiver).
        leader_link: (N_v, L) link of each leader slot, ``n_links`` where unused.
        follower_link: (N_v, F) link of each follower slot, ``n_links`` where unused.
        leader_mask, follower_mask: Where those slots are used.
        n_leaders, n_followers: (N_v,) N_l^i and N_f^i.
    """

    def __init__(self, graph: InteractionGraph, offsets: np.ndarray) -> None:
        arcs = graph.arc_array()
        nv, n_links = graph.n_vehicles, len(arcs)
        self.n_vehicles = nv
        self.n_links = n_links
        self.graph_kind = graph.kind
        self.receiver = _readonly(np.ascontiguousarray(arcs[:, 0]))
        self.sender = _readonly(np.ascontiguousarray(arcs[:, 1]))
        offsets = np.asarray(offsets, dtype=float)
        if offsets.ndim != 2 or len(offsets) != n_links:
            raise ValueError(f"offsets: expected ({n_links}, n), got {offsets.shape}")
        self.offset_padded = _readonly(np.concatenate([offsets, np.zeros((1, offsets.shape[1]))]))
        self.offset = self.offset_padded[:n_links]
        # Leader slots follow the sorted leaders of each receiver, follower slots the sorted
        # followers of each sender (the orders of InteractionGraph.leaders/followers).
        leader_slot, leader_link = _slot_table(
            self.receiver, np.lexsort((self.sender, self.receiver)), nv
        )
        follower_slot, follower_link = _slot_table(
            self.sender, np.lexsort((self.receiver, self.sender)), nv
        )
        self.leader_slot = _readonly(leader_slot)
        self.follower_slot = _readonly(follower_slot)
        self.leader_link = _readonly(leader_link)
        self.follower_link = _readonly(follower_link)
        self.leader_mask = _readonly(leader_link < n_links)
        self.follower_mask = _readonly(follower_link < n_links)
        self.n_leaders = _readonly(np.bincount(self.receiver, minlength=nv))
        self.n_followers = _readonly(np.bincount(self.sender, minlength=nv))
        # Gathers through padded slots read vehicle 0 here; callers mask them.
        self.sender_padded = _readonly(np.concatenate([self.sender, [0]]).astype(np.intp))
        self.receiver_padded = _readonly(np.concatenate([self.receiver, [0]]).astype(np.intp))

    @classmethod
    def from_formation(
        cls, graph: InteractionGraph, slots: np.ndarray, model: VehicleModel
    ) -> LinkTable:
        """Links of ``graph`` with r^{ij} = slot_i − slot_j as a state (zero relative velocity).

        Args:
            graph: The interaction graph.
            slots: Formation slot positions (N_v, 2) in m.
            model: The vehicle model (its ``state_from_motion`` places the offsets).
        """
        arcs = graph.arc_array()
        rel = slots[arcs[:, 0]] - slots[arcs[:, 1]]
        offsets = model.state_from_motion(rel, np.zeros_like(rel))
        return cls(graph, np.asarray(offsets, dtype=float).reshape(len(arcs), model.n))

    @classmethod
    def from_arcs(cls, arcs: np.ndarray, n_vehicles: int, n: int = 1) -> LinkTable:
        """Links for arcs (follower, leader) with zero offsets (a network without a formation).

        Args:
            arcs: Array (n_links, 2) of distinct 0-based (follower, leader) pairs; link l is
                ``arcs[l]``.
            n_vehicles: Fleet size.
            n: State size of the (zero) offsets.
        """
        pairs = tuple((int(i), int(j)) for i, j in np.asarray(arcs).reshape(-1, 2))
        if len(set(pairs)) != len(pairs):
            raise ValueError(f"arcs: each (follower, leader) pair may appear once, got {pairs}")
        graph = InteractionGraph(n_vehicles, "directed", pairs)
        return cls(graph, np.zeros((len(graph.arcs), n)))

    def tiled(self, n_fleets: int) -> LinkTable:
        """The table of ``n_fleets`` independent copies of this fleet, as one union fleet.

        Fleet b owns vehicles [b N_v, (b+1) N_v) and links [b n_links, (b+1) n_links), each
        numbered as in this table; the union is the table of the disjoint union of the graphs
        (a test builds both). Slots keep their order; padded slots point at the union's
        padding link.
        """
        b, nv, nl = int(n_fleets), self.n_vehicles, self.n_links
        out = object.__new__(LinkTable)
        vshift = (np.arange(b) * nv)[:, None]
        lshift = (np.arange(b) * nl)[:, None, None]
        out.n_vehicles, out.n_links, out.graph_kind = b * nv, b * nl, self.graph_kind
        out.receiver = _readonly((self.receiver[None] + vshift).ravel())
        out.sender = _readonly((self.sender[None] + vshift).ravel())
        pad = np.zeros((1, self.offset.shape[1]))
        out.offset_padded = _readonly(np.concatenate([np.tile(self.offset, (b, 1)), pad]))
        out.offset = out.offset_padded[: b * nl]
        out.leader_slot = _readonly(np.tile(self.leader_slot, b))
        out.follower_slot = _readonly(np.tile(self.follower_slot, b))

        def slots(table: np.ndarray) -> np.ndarray:
            union = np.where(table[None] < nl, table[None] + lshift, b * nl)
            return _readonly(union.reshape(b * nv, -1).astype(np.intp))

        out.leader_link = slots(self.leader_link)
        out.follower_link = slots(self.follower_link)
        out.leader_mask = _readonly(np.tile(self.leader_mask, (b, 1)))
        out.follower_mask = _readonly(np.tile(self.follower_mask, (b, 1)))
        out.n_leaders = _readonly(np.tile(self.n_leaders, b))
        out.n_followers = _readonly(np.tile(self.n_followers, b))
        out.sender_padded = _readonly(np.concatenate([out.sender, [0]]).astype(np.intp))
        out.receiver_padded = _readonly(np.concatenate([out.receiver, [0]]).astype(np.intp))
        return out

    @property
    def max_leaders(self) -> int:
        """L: leader slots per vehicle (at least 1)."""
        return int(self.leader_link.shape[1])

    @property
    def max_followers(self) -> int:
        """F: follower slots per vehicle (at least 1)."""
        return int(self.follower_link.shape[1])

    @property
    def uniform_followers(self) -> bool:
        """Whether every vehicle has exactly F followers (no padded follower slot)."""
        return bool(self.follower_mask.all())

    @cached_property
    def incidence(self) -> sparse.csr_array:
        """(n_links, N_v) sparse incidence: +1 at the receiver, −1 at the sender of each link.

        ``incidence @ x`` is x^i − x^j for every link; :meth:`differences` computes the same
        by two gathers, which is faster for the small arrays of one step.
        """
        rows = np.repeat(np.arange(self.n_links), 2)
        cols = np.stack([self.receiver, self.sender], axis=1).ravel()
        vals = np.tile([1.0, -1.0], self.n_links)
        return sparse.csr_array((vals, (rows, cols)), shape=(self.n_links, self.n_vehicles))

    def differences(self, x: np.ndarray) -> np.ndarray:
        """x^i − x^j for every link (n_links, ...) from per-vehicle values ``x`` (N_v, ...)."""
        out: np.ndarray = x.take(self.receiver, axis=0) - x.take(self.sender, axis=0)
        return out

    def per_receiver(self, values: np.ndarray) -> np.ndarray:
        """Σ over each vehicle's incoming links of per-link ``values`` (n_links,) -> (N_v,)."""
        out: np.ndarray = np.bincount(self.receiver, values, self.n_vehicles)
        return out

    def per_sender(self, values: np.ndarray) -> np.ndarray:
        """Σ over each vehicle's outgoing links of per-link ``values`` (n_links,) -> (N_v,)."""
        out: np.ndarray = np.bincount(self.sender, values, self.n_vehicles)
        return out

    def link(self, receiver: int, sender: int) -> int:
        """The link that carries ``sender``'s plans to ``receiver``.

        Raises:
            ValueError: if there is no such link.
        """
        if 0 <= receiver < self.n_vehicles:
            row = self.leader_link[receiver]
            hit = row[self.sender_padded[row] == sender]
            hit = hit[hit < self.n_links]
            if hit.size:
                return int(hit[0])
        raise ValueError(f"no link from vehicle {sender + 1} to vehicle {receiver + 1}")
