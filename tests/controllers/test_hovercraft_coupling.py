"""Why DRHC forms worse than no coupling on hovercraft_6 (thesis §4.2.2) — and when it does not.

With S = 20 I on the whole state [u, v, r, ψ, x, y] (as the thesis writes it), a follower that
copies its leader's plan in heading, surge, sway and yaw rate as well as in position cannot
remove a sideways offset: the hovercraft has no side thrust, and turning to close the gap costs
20 (Δψ)² over a 2 s horizon. Each follower settles with a lateral bias that the leader, which
does not see it, never helps to remove (the centralized oracle does). With the coupling on the
positions only, the same DRHC forms better than the uncoupled fleet. Two vehicles (2 follows 1)
show it in a few seconds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from drhc_env import parallel_env, rollout

TWO_HOVERCRAFT = """
name = "hovercraft_pair"
vehicles = 2

[model]
name = "hovercraft"
u_min = [-10.0, -10.0]
u_max = [10.0, 10.0]

[graph]
kind = "directed"
edges = [[2, 1]]

[formation]
kind = "slots"
slots = [[0.0, 0.0], [-5.0, -5.0]]
spacing = 7.0710678

[targets]
mode = "moving"
path = [[10.0, 0.0], [50.0, 20.0]]
times = [0.0, 40.0]

[initial]
kind = "formation"
center = [0.0, 0.0]
jitter = 1.0

[timing]
dt = 0.2
horizon = 2.0
duration = 10.0

[costs]
Q = 1.0
R = 1.0
P = 2.2
S = {S}
"""


def _follower_offset(path: Path, controller: str) -> float:
    """Mean distance (m) of vehicle 2 from its slot relative to vehicle 1 over the episode."""
    res = rollout(parallel_env(str(path)), controller, seed=0)
    x, xc = res.states[1:, :, 4:6], res.targets[1:, :, 4:6]
    rel = (x[:, 1] - x[:, 0]) - (xc[:, 1] - xc[:, 0])
    return float(np.linalg.norm(rel, axis=1).mean())


@pytest.mark.parametrize(
    ("coupling", "drhc_forms_better"),
    [("20.0", False), ("[0.0, 0.0, 0.0, 0.0, 20.0, 20.0]", True)],
    ids=["full_state_S", "position_S"],
)
def test_full_state_coupling_leaves_the_follower_offset(
    tmp_path: Path, coupling: str, drhc_forms_better: bool
) -> None:
    path = tmp_path / "pair.toml"
    path.write_text(TWO_HOVERCRAFT.replace("{S}", coupling), encoding="utf-8")
    drhc = _follower_offset(path, "delayed_drhc")
    alone = _follower_offset(path, "noncooperative")
    assert (drhc < alone) == drhc_forms_better
    if not drhc_forms_better:
        assert drhc > 1.5 * alone  # not a tie: the bias is the effect described above
