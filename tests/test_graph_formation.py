"""Interaction graphs of the thesis (eqs. 2.37, 4.10, 5.32) and the formation geometry (2.38)."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest

from drhc_env.formation import follower_offset, lattice_edges, triangular_slots
from drhc_env.graph import InteractionGraph

EQ_2_37 = [(1, 2), (2, 3), (2, 4), (4, 5), (6, 3)]
EQ_4_10 = [(1, 2), (2, 1), (3, 1), (4, 2), (5, 4), (6, 3)]
EQ_5_32 = [(1, 2), (1, 3), (2, 3), (2, 4), (3, 6), (4, 5), (5, 6)]


def _zero_based(edges: list[tuple[int, int]]) -> set[tuple[int, int]]:
    return {(i - 1, j - 1) for i, j in edges}


def _undirected(edges: set[tuple[int, int]]) -> set[tuple[int, int]]:
    return {(min(i, j), max(i, j)) for i, j in edges}


def test_eq_2_37_undirected_six_vehicles() -> None:
    g = InteractionGraph.from_edges(6, EQ_2_37, "undirected")
    assert g.kind == "undirected"
    assert g.n_vehicles == 6
    # 0-based: 0-1, 1-2, 1-3, 3-4, 5-2
    neighbours = {0: (1,), 1: (0, 2, 3), 2: (1, 5), 3: (1, 4), 4: (3,), 5: (2,)}
    for i, nb in neighbours.items():
        assert g.neighbours(i) == nb
        assert g.leaders(i) == nb  # leaderless: every vehicle follows all its neighbours
        assert g.followers(i) == nb
    assert len(g.arcs) == 2 * len(EQ_2_37)
    assert g.max_leaders == 3
    assert g.max_followers == 3


def test_eq_4_10_directed_hovercraft() -> None:
    g = InteractionGraph.from_edges(6, EQ_4_10, "directed")
    # (i, j): i follows j, so j is a leader of i.
    leaders = {0: (1,), 1: (0,), 2: (0,), 3: (1,), 4: (3,), 5: (2,)}
    followers = {0: (1, 2), 1: (0, 3), 2: (5,), 3: (4,), 4: (), 5: ()}
    neighbours = {0: (1, 2), 1: (0, 3), 2: (0, 5), 3: (1, 4), 4: (3,), 5: (2,)}
    for i in range(6):
        assert g.leaders(i) == leaders[i], i
        assert g.followers(i) == followers[i], i
        assert g.neighbours(i) == neighbours[i], i
    assert set(g.arcs) == _zero_based(EQ_4_10)
    assert g.max_leaders == 1
    assert g.max_followers == 2
    arr = g.arc_array()
    assert arr.shape == (6, 2)
    assert {tuple(r) for r in arr.tolist()} == _zero_based(EQ_4_10)


def test_eq_5_32_directed() -> None:
    g = InteractionGraph.from_edges(6, EQ_5_32, "directed")
    leaders = {0: (1, 2), 1: (2, 3), 2: (5,), 3: (4,), 4: (5,), 5: ()}
    followers = {0: (), 1: (0,), 2: (0, 1), 3: (1,), 4: (3,), 5: (2, 4)}
    neighbours = {0: (1, 2), 1: (0, 2, 3), 2: (0, 1, 5), 3: (1, 4), 4: (3, 5), 5: (2, 4)}
    for i in range(6):
        assert g.leaders(i) == leaders[i], i
        assert g.followers(i) == followers[i], i
        assert g.neighbours(i) == neighbours[i], i
    assert set(g.arcs) == _zero_based(EQ_5_32)
    assert g.max_leaders == 2
    assert g.max_followers == 2


def test_undirected_symmetrizes_and_deduplicates() -> None:
    g = InteractionGraph.from_edges(3, [(1, 2), (2, 1), (3, 2)], "undirected")
    assert set(g.arcs) == {(0, 1), (1, 0), (1, 2), (2, 1)}
    assert len(g.arcs) == 4
    d = InteractionGraph.from_edges(3, [(1, 2), (3, 2)], "directed")
    assert set(d.arcs) == {(0, 1), (2, 1)}
    assert d.followers(1) == (0, 2)
    assert d.leaders(1) == ()


def test_zero_based_edges() -> None:
    g = InteractionGraph.from_edges(3, [(0, 1), (2, 1)], "directed", one_based=False)
    assert set(g.arcs) == {(0, 1), (2, 1)}
    with pytest.raises(ValueError, match=r"\[3, 0\]"):
        InteractionGraph.from_edges(3, [(3, 0)], "directed", one_based=False)


@pytest.mark.parametrize("kind", ["directed", "undirected"])
def test_self_loop_raises_naming_the_edge(kind: str) -> None:
    with pytest.raises(ValueError, match="self-loop") as e:
        InteractionGraph.from_edges(4, [(1, 2), (3, 3)], kind)
    assert "[3, 3]" in str(e.value)


@pytest.mark.parametrize("edge", [(1, 7), (0, 2), (-1, 2)])
def test_out_of_range_vehicle_raises_naming_the_edge(edge: tuple[int, int]) -> None:
    with pytest.raises(ValueError) as e:
        InteractionGraph.from_edges(6, [(1, 2), edge], "directed")
    msg = str(e.value)
    assert f"[{edge[0]}, {edge[1]}]" in msg
    assert "1..6" in msg


def test_bad_kind_and_bad_edge_arity_raise() -> None:
    with pytest.raises(ValueError, match=r"graph\.kind"):
        InteractionGraph.from_edges(3, [(1, 2)], "bidirectional")
    with pytest.raises(ValueError, match=r"graph\.kind"):
        InteractionGraph(3, "tree", ())
    with pytest.raises(ValueError, match="two vehicle numbers"):
        InteractionGraph.from_edges(3, [(1, 2, 3)], "directed")  # type: ignore[list-item]


@pytest.mark.parametrize("n", [1, 2, 3, 6])
def test_complete_graph(n: int) -> None:
    g = InteractionGraph.complete(n)
    assert g.kind == "undirected"
    assert set(g.arcs) == {(i, j) for i in range(n) for j in range(n) if i != j}
    for i in range(n):
        others = tuple(j for j in range(n) if j != i)
        assert g.neighbours(i) == others
        assert g.leaders(i) == others
        assert g.followers(i) == others


def test_follower_offset_eq_2_38() -> None:
    d = 5.0
    s3 = math.sqrt(3)
    cases = [
        (0.0, math.radians(60), (-d / 2, -d * s3 / 2)),
        (0.0, math.radians(-60), (-d / 2, d * s3 / 2)),
        (0.0, 0.0, (-d, 0.0)),  # directly behind
        (math.pi / 2, 0.0, (0.0, -d)),  # leader heading north: behind is south
        (0.0, math.radians(30), (-d * s3 / 2, -d / 2)),
        (math.radians(30), math.radians(60), (0.0, -d)),  # γ = 90°
        (math.pi / 4, 0.0, (-d / math.sqrt(2), -d / math.sqrt(2))),
    ]
    for theta1, theta2, expected in cases:
        np.testing.assert_allclose(
            follower_offset(d, theta1, theta2), expected, atol=1e-12, err_msg=str((theta1, theta2))
        )
    # |offset| = d always.
    for gamma in np.linspace(-3, 3, 7):
        assert np.linalg.norm(follower_offset(2.5, gamma, 0.3)) == pytest.approx(2.5)


def _pairwise(slots: np.ndarray) -> np.ndarray:
    return np.linalg.norm(slots[:, None, :] - slots[None, :, :], axis=-1)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 6, 10, 12])
def test_triangular_slots_are_centred_and_spaced(n: int) -> None:
    spacing = 7.0
    slots = triangular_slots(n, spacing)
    assert slots.shape == (n, 2)
    np.testing.assert_allclose(slots.mean(axis=0), [0.0, 0.0], atol=1e-12)
    if n > 1:
        d = _pairwise(slots)
        # Nearest neighbours are exactly one spacing apart: no two slots closer.
        assert d[~np.eye(n, dtype=bool)].min() == pytest.approx(spacing, abs=1e-9)
        for i, j in lattice_edges(slots, spacing):
            assert d[i, j] == pytest.approx(spacing, abs=1e-9)


@pytest.mark.parametrize(("n", "n_edges"), [(3, 3), (6, 9), (10, 18), (15, 30)])
def test_full_triangles_have_equilateral_lattice(n: int, n_edges: int) -> None:
    # A triangle of r rows has 3 r (r − 1) / 2 unit edges.
    edges = lattice_edges(triangular_slots(n, 2.0), 2.0)
    assert len(edges) == n_edges
    assert all(i < j for i, j in edges)


def test_triangle_of_three_follows_eq_2_38() -> None:
    d = 5.0
    slots = triangular_slots(3, d, heading=0.0)
    # Slot 0 is the apex, ahead along +x; slots 1 and 2 follow it at θ2 = ±30°.
    assert np.argmax(slots[:, 0]) == 0
    np.testing.assert_allclose(
        slots[1] - slots[0], follower_offset(d, 0.0, math.radians(30)), atol=1e-12
    )
    np.testing.assert_allclose(
        slots[2] - slots[0], follower_offset(d, 0.0, math.radians(-30)), atol=1e-12
    )
    # The two followers sit side by side (θ2 = 90° from one to the other).
    np.testing.assert_allclose(
        slots[2] - slots[1], follower_offset(d, 0.0, math.radians(-90)), atol=1e-12
    )


@pytest.mark.parametrize("heading_deg", [30.0, 45.0, 90.0, -120.0])
def test_triangular_slots_rotate_with_heading(heading_deg: float) -> None:
    h = math.radians(heading_deg)
    rot = np.array([[math.cos(h), -math.sin(h)], [math.sin(h), math.cos(h)]])
    base = triangular_slots(6, 5.0, 0.0)
    turned = triangular_slots(6, 5.0, h)
    np.testing.assert_allclose(turned, base @ rot.T, atol=1e-12)
    # The apex still leads along the heading.
    forward = np.array([math.cos(h), math.sin(h)])
    assert np.argmax(turned @ forward) == 0
    np.testing.assert_allclose(turned.mean(axis=0), [0.0, 0.0], atol=1e-12)


def test_triangular_slots_rejects_empty_fleet() -> None:
    with pytest.raises(ValueError, match="at least one vehicle"):
        triangular_slots(0, 5.0)


def _connected(n: int, edges: list[tuple[int, int]]) -> bool:
    adj: list[set[int]] = [set() for _ in range(n)]
    for i, j in edges:
        adj[i].add(j)
        adj[j].add(i)
    seen = {0}
    queue = deque([0])
    while queue:
        for j in adj[queue.popleft()]:
            if j not in seen:
                seen.add(j)
                queue.append(j)
    return len(seen) == n


@pytest.mark.parametrize("n", [3, 6, 12, 24, 48])
def test_lattice_is_connected(n: int) -> None:
    spacing = 5.0
    slots = triangular_slots(n, spacing, heading=math.radians(20))
    edges = lattice_edges(slots, spacing)
    assert _connected(n, edges)
    g = InteractionGraph.from_edges(n, edges, "undirected", one_based=False)
    for i in range(n):
        assert len(g.neighbours(i)) >= 1, i
    assert g.max_leaders <= 6  # a triangular lattice has at most six nearest neighbours


def test_six_slot_triangle_contains_thesis_graphs() -> None:
    edges = set(lattice_edges(triangular_slots(6, 7.0), 7.0))
    assert edges == {(0, 1), (0, 2), (1, 2), (1, 3), (1, 4), (2, 4), (2, 5), (3, 4), (4, 5)}
    assert _undirected(_zero_based(EQ_2_37)) <= edges
    assert _undirected(_zero_based(EQ_5_32)) <= edges


def test_lattice_edges_tolerance() -> None:
    slots = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0 + 1e-3], [3.0, 0.0]])
    assert lattice_edges(slots, 1.0) == [(0, 1)]
    assert lattice_edges(slots, 1.0, tol=1e-2) == [(0, 1), (0, 2)]
