"""Small fleets and traces shared by the diagnosis tests."""

from __future__ import annotations

from typing import Any

import numpy as np

import drhc_env

N = 6
DT = 0.1  # formation_lti_6
START, END = 1.0, 2.0  # fault window (s): steps 10 … 19
K0, K1 = 10, 20

# (mode, fault kind) -> (does the faulty vehicle itself conclude so?, TX flag, RX flag, latency)
CASES = {
    ("undirected", "duplex"): (True, 1, 1, 1),
    ("undirected", "rx"): (True, 1, 1, 1),
    ("undirected", "tx"): (False, 0, 0, 1),  # one device: only the neighbours can tell
    ("directed", "duplex"): (True, 1, 1, 1),
    ("directed", "rx"): (True, 1, 1, 1),
    ("directed", "tx"): (False, 0, 0, 1),
    ("txrx", "tx"): (True, 1, 0, 2),  # missing acknowledgment after two steps (§3.2.3.2)
    ("txrx", "rx"): (True, 0, 1, 1),
    ("txrx", "duplex"): (True, 0, 1, 1),  # RX found; late acks then explained by the RX
}


def ring_edges(n: int = N) -> list[list[int]]:
    """Undirected ring 1-2-…-n-1 (every vehicle has N_n = 2)."""
    return [[i + 1, (i + 1) % n + 1] for i in range(n)]


def double_ring_arcs(n: int = N) -> list[list[int]]:
    """Directed: vehicle i follows i+1 and i+2 (N_l = N_f = 2 for everyone)."""
    return [[i + 1, (i + s) % n + 1] for i in range(n) for s in (1, 2)]


def fleet(mode: str, directed: bool = False, faults: Any = (), **overrides: Any) -> Any:
    """formation_lti_6 on a ring (undirected) or double ring (directed) with a diagnoser."""
    kind, edges = ("directed", double_ring_arcs()) if directed else ("undirected", ring_edges())
    return drhc_env.parallel_env(
        "formation_lti_6",
        action_mode="u",
        graph__kind=kind,
        graph__edges=edges,
        diagnosis__mode=mode,
        faults=list(faults),
        duration=overrides.pop("duration", 3.0),
        **overrides,
    )


def trace(env: Any, seed: int = 0) -> dict[str, np.ndarray]:
    """Run with zero inputs; per step k = 0 … K the observed diagnosis and the identified set."""
    obs, _ = env.reset(seed=seed)
    zero = np.zeros(env.model.m)
    rows: dict[str, list[np.ndarray]] = {"flags": [], "device": [], "since": [], "identified": []}

    def keep(o: dict[str, Any]) -> None:
        rows["flags"].append(np.array([o[a]["diagnosed_faults"] for a in env.possible_agents]))
        rows["device"].append(np.array([o[a]["diagnosed_device"] for a in env.possible_agents]))
        rows["since"].append(np.array([o[a]["diagnosed_since"] for a in env.possible_agents]))
        ident, _ = env.diagnosis.record.dense()
        rows["identified"].append(ident[-1])

    keep(obs)
    while env.agents:
        obs, *_ = env.step({a: zero for a in env.agents})
        if obs:
            keep(obs)
    return {k: np.array(v) for k, v in rows.items()}
