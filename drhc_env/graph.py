"""The interaction graph G = {V, E} of §2.2.1.

An arc (i, j) ∈ E means vehicle i carries a coupling term with vehicle j in its cost, so j is a
*leader* of i, i is a *follower* of j, and j sends its plan to i. A "direct" (directed) graph
keeps arcs as given; an "indirect" (undirected) graph implies (j, i) for every (i, j).
Vehicles are indexed from 0 internally; scenario files use the thesis's 1-based numbers.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

GRAPH_KINDS = ("directed", "undirected")


@dataclass(frozen=True)
class InteractionGraph:
    """Leaders, followers and neighbours of every vehicle.

    Attributes:
        n_vehicles: Number of vehicles N_v.
        kind: ``"directed"`` (direct, §2.2.1.2) or ``"undirected"`` (indirect, §2.2.1.1).
        arcs: The arcs (follower, leader), 0-based, after symmetrization for undirected graphs.
    """

    n_vehicles: int
    kind: str
    arcs: tuple[tuple[int, int], ...]
    _leaders: tuple[tuple[int, ...], ...] = field(init=False, repr=False, compare=False)
    _followers: tuple[tuple[int, ...], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.kind not in GRAPH_KINDS:
            raise ValueError(f"graph.kind must be one of {GRAPH_KINDS}, got {self.kind!r}")
        leaders: list[list[int]] = [[] for _ in range(self.n_vehicles)]
        followers: list[list[int]] = [[] for _ in range(self.n_vehicles)]
        for i, j in self.arcs:
            leaders[i].append(j)
            followers[j].append(i)
        object.__setattr__(self, "_leaders", tuple(tuple(sorted(x)) for x in leaders))
        object.__setattr__(self, "_followers", tuple(tuple(sorted(x)) for x in followers))

    @classmethod
    def from_edges(
        cls, n_vehicles: int, edges: Iterable[tuple[int, int]], kind: str, one_based: bool = True
    ) -> InteractionGraph:
        """Build a graph from an edge list such as eq. 2.37.

        Args:
            n_vehicles: Number of vehicles.
            edges: Pairs (i, j): i follows j (directed) or i and j are neighbours (undirected).
            kind: ``"directed"`` or ``"undirected"``.
            one_based: Whether the vehicle numbers start at 1, as in the thesis.
        """
        if kind not in GRAPH_KINDS:
            raise ValueError(f"graph.kind must be one of {GRAPH_KINDS}, got {kind!r}")
        shift = 1 if one_based else 0
        arcs: set[tuple[int, int]] = set()
        for edge in edges:
            if len(edge) != 2:
                raise ValueError(f"graph.edges: each edge needs two vehicle numbers, got {edge!r}")
            i, j = (int(edge[0]) - shift, int(edge[1]) - shift)
            for v in (i, j):
                if not 0 <= v < n_vehicles:
                    lo, hi = shift, n_vehicles - 1 + shift
                    raise ValueError(
                        f"graph.edges: vehicle {v + shift} in edge {list(edge)} is outside"
                        f" {lo}..{hi}"
                    )
            if i == j:
                raise ValueError(f"graph.edges: self-loop {list(edge)} is not allowed")
            arcs.add((i, j))
            if kind == "undirected":
                arcs.add((j, i))
        return cls(n_vehicles, kind, tuple(sorted(arcs)))

    @classmethod
    def complete(cls, n_vehicles: int) -> InteractionGraph:
        """Every vehicle neighbours every other (used by the crossing scenarios of §5.4.3)."""
        pairs = [(i, j) for i in range(n_vehicles) for j in range(i + 1, n_vehicles)]
        return cls.from_edges(n_vehicles, pairs, "undirected", one_based=False)

    def leaders(self, i: int) -> tuple[int, ...]:
        """Vehicles j with (i, j) ∈ E: those whose plans i uses (N_l^i of them)."""
        return self._leaders[i]

    def followers(self, i: int) -> tuple[int, ...]:
        """Vehicles j with (j, i) ∈ E: those that receive i's plan (N_f^i of them)."""
        return self._followers[i]

    def neighbours(self, i: int) -> tuple[int, ...]:
        """Leaders and followers of i together (N_n^i of them)."""
        return tuple(sorted(set(self._leaders[i]) | set(self._followers[i])))

    @property
    def max_leaders(self) -> int:
        """Largest number of leaders of any vehicle."""
        return max((len(x) for x in self._leaders), default=0)

    @property
    def max_followers(self) -> int:
        """Largest number of followers of any vehicle."""
        return max((len(x) for x in self._followers), default=0)

    def arc_array(self) -> np.ndarray:
        """Arcs as an int array of shape (n_arcs, 2): columns (follower, leader)."""
        return np.asarray(self.arcs, dtype=np.intp).reshape(-1, 2)
