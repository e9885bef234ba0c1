"""§3.2.1: failure detection with an undirected ("indirect") communication topology.

Healthy signals go both ways on every edge of the control graph (symmetrized: the detection
layer keeps a bidirectional structure even when the control graph is directed, §3.4) and on the
extra Healthy-only edges. Each vehicle needs N_n^i ≥ 2 neighbours. A single duplex device per
vehicle: silence from every neighbour means the own device failed (rule 2), silence from some
means theirs did (rule 3). Latency: 1 step (the Healthy signal due at k + 1 is missing).
"""

from __future__ import annotations

import numpy as np

from drhc_env.diagnosis.base import Diagnoser
from drhc_env.graph import InteractionGraph


def symmetric_links(
    graph: InteractionGraph, extra: tuple[tuple[int, int], ...]
) -> list[tuple[int, int]]:
    """Both directions of every control arc and extra edge, as (listener, sender) pairs."""
    pairs = [*graph.arcs, *extra]
    return [*pairs, *((j, i) for i, j in pairs)]


class UndirectedDiagnoser(Diagnoser):
    """Rules 1–3 of §3.2.1 (Fig. 3.4) over bidirectional Healthy links; needs N_n^i ≥ 2."""

    mode = "undirected"
    section = "§3.2.1"

    def healthy_links(
        self, graph: InteractionGraph, extra: tuple[tuple[int, int], ...]
    ) -> list[tuple[int, int]]:
        """Both directions of every control arc and extra edge."""
        return symmetric_links(graph, extra)

    def requirements(self) -> list[tuple[str, np.ndarray]]:
        """N_n^i ≥ 2 (on a symmetric graph every neighbour is heard)."""
        return [("N_n", self.listens)]
