"""§3.2.3: separate receiver (RX) and transmitter (TX) devices.

RX faults are found from the Healthy signals with the rules of §3.2.1/§3.2.2 (§3.2.3.1); the
Healthy links are those of the undirected diagnoser on an undirected control graph and those of
the directed one otherwise. TX faults are found from the Acknowledgments (§3.2.3.2, Fig. 3.8):
every listener acknowledges each Healthy signal it receives, and a vehicle that receives no
acknowledgment within two sampling times from any of its listeners concludes that its TX failed
("does not receive the Acknowledgment ... from at least one of its neighbours"); that needs
N_f^i ≥ 2 listeners, as well as N_l^i ≥ 2 vehicles to listen to for the RX part. Latencies: RX
1 step, TX 2 steps. When the own RX is found faulty, late acknowledgments are explained by it and
the TX verdict stays open (not concluded): the two cannot be told apart locally.
"""

from __future__ import annotations

import numpy as np

from drhc_env.diagnosis.base import Diagnoser
from drhc_env.diagnosis.undirected import symmetric_links
from drhc_env.graph import InteractionGraph


class TxRxDiagnoser(Diagnoser):
    """RX rule of §3.2.3.1 and the Acknowledgment TX rule of §3.2.3.2; needs N_l, N_f ≥ 2."""

    mode = "txrx"
    section = "§3.2.3"
    uses_acks = True

    def healthy_links(
        self, graph: InteractionGraph, extra: tuple[tuple[int, int], ...]
    ) -> list[tuple[int, int]]:
        """Bidirectional on an undirected control graph, the arcs (and extras) otherwise."""
        if graph.kind == "undirected":
            return symmetric_links(graph, extra)
        return [*graph.arcs, *extra]

    def requirements(self) -> list[tuple[str, np.ndarray]]:
        """N_l^i ≥ 2 (RX rule) and N_f^i ≥ 2 (TX rule)."""
        return [("N_l", self.listens), ("N_f", self.speaks)]
