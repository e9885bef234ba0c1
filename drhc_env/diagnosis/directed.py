"""§3.2.2: failure detection with a directed ("direct") communication topology.

Healthy signals follow the control arcs, leader → follower (Fig. 3.5), plus the extra
Healthy-only arcs ([i, j]: i listens to j). A vehicle only hears its leaders, so the condition
N_n^i ≥ 2 of §3.2.1 becomes N_l^i ≥ 2 (a pure leader cannot be diagnosed: it hears nobody);
the rules are those of §3.2.1 over the leaders. Latency: 1 step.
"""

from __future__ import annotations

import numpy as np

from drhc_env.diagnosis.base import Diagnoser
from drhc_env.graph import InteractionGraph


class DirectedDiagnoser(Diagnoser):
    """Rules 1–3 of §3.2.1 over the leaders (Fig. 3.6); needs N_l^i ≥ 2."""

    mode = "directed"
    section = "§3.2.2"

    def healthy_links(
        self, graph: InteractionGraph, extra: tuple[tuple[int, int], ...]
    ) -> list[tuple[int, int]]:
        """The control arcs (follower listens to leader) and the extra arcs."""
        return [*graph.arcs, *extra]

    def requirements(self) -> list[tuple[str, np.ndarray]]:
        """N_l^i ≥ 2."""
        return [("N_l", self.listens)]
