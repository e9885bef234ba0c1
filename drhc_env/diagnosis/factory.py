"""Build a diagnoser by mode name."""

from __future__ import annotations

from collections.abc import Iterable

from drhc_env.diagnosis.base import ACK_ON_TIME, HEALTHY_ON_TIME, Diagnoser
from drhc_env.diagnosis.directed import DirectedDiagnoser
from drhc_env.diagnosis.txrx import TxRxDiagnoser
from drhc_env.diagnosis.undirected import UndirectedDiagnoser
from drhc_env.graph import InteractionGraph

DIAGNOSERS: dict[str, type[Diagnoser]] = {
    "undirected": UndirectedDiagnoser,
    "directed": DirectedDiagnoser,
    "txrx": TxRxDiagnoser,
}
"""Diagnoser classes by ``diagnosis.mode``."""


def make_diagnoser(
    mode: str,
    graph: InteractionGraph,
    extra_edges: Iterable[tuple[int, int]] = (),
    healthy_timeout: int = HEALTHY_ON_TIME,
    ack_timeout: int = ACK_ON_TIME,
) -> Diagnoser:
    """The diagnoser of ``mode`` on ``graph`` (plus Healthy-only ``extra_edges``, 0-based).

    ``healthy_timeout`` / ``ack_timeout``: largest on-time signal ages in steps (1 and 2 in
    the thesis); see :class:`~drhc_env.diagnosis.base.Diagnoser`.

    Raises:
        ValueError: for an unknown mode (the message lists the known ones).
        DiagnosisGraphError: if the graph lacks the neighbours the diagnoser needs.
    """
    if mode not in DIAGNOSERS:
        raise ValueError(f"diagnosis.mode must be one of {sorted(DIAGNOSERS)}, got {mode!r}")
    return DIAGNOSERS[mode](graph, extra_edges, healthy_timeout, ack_timeout)
