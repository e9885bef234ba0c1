"""The real-time Gauss–Newton iterations of ``nlp_solver="rti"`` (controllers/gauss_newton.py).

On the warm-started problems of a hovercraft_6 closed loop (d = 5, eqs. 4.3–4.5), the
iterations stop at the optimum the full SQP finds: the same cost to 1e-6 (relative), from the
same shifted start. The pieces: the row-sparse residual maps equal the dense products, the
unconstrained Newton step is the box QP's optimum exactly when it lies in the box, and the
buffered plan rollout is bit for bit the CasADi call.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from controllers.daqp_qp import DaqpQP
from controllers.gauss_newton import _newton_step, _RowSparse
from controllers.nlp import NonlinearProblem
from controllers.settings import DRHCSettings
from drhc_env import parallel_env
from drhc_env.runner import make_policies


@pytest.fixture(scope="module")
def warm_solves() -> list[tuple[NonlinearProblem, np.ndarray, np.ndarray, np.ndarray]]:
    """(problem, θ, x0, the shifted start) of every warm Gauss–Newton solve of two vehicles."""
    env = parallel_env("hovercraft_6", delay=5, duration=2.4)
    obs, _ = env.reset(seed=0)
    ctrls = make_policies(env, "delayed_drhc", 0)
    out: list[tuple[NonlinearProblem, np.ndarray, np.ndarray, np.ndarray]] = []
    for agent in ("vehicle_2", "vehicle_5"):
        ctrl = ctrls[agent]
        inner = ctrl._solve

        def record(problem: Any, theta: np.ndarray, x0: np.ndarray, changes: Any,
                   inner: Any = inner) -> Any:  # fmt: skip
            gn = problem._gn
            if gn is not None and gn.warm:
                out.append((problem, theta.copy(), x0.copy(), gn.start().copy()))
            return inner(problem, theta, x0, changes)

        ctrl._solve = record
    while env.agents:
        obs, *_ = env.step({a: ctrls[a].act(obs[a]) for a in env.agents})
    assert len(out) >= 10
    return out


def test_gauss_newton_stops_at_the_full_sqp_optimum(warm_solves: list[Any]) -> None:
    sqps: dict[int, NonlinearProblem] = {}
    for problem, theta, _x0, start in warm_solves:
        gn = problem._gn.fresh()
        gn._z = start  # the closed loop's shifted start
        z = gn.solve(problem, theta)
        assert z is not None and gn.converged
        assert 1 <= gn.iterations <= 8
        key = id(problem)
        if key not in sqps:
            sqps[key] = NonlinearProblem(problem.spec, problem.model, problem.p, problem.pattern,
                                         DRHCSettings(nlp_solver="sqpmethod"),
                                         problem.target_samples)  # fmt: skip
        sqp = sqps[key]
        sqp._warm = None
        w = sqp._solve_w(theta)
        assert w is not None
        z_sqp = w[sqp._z_index]
        cost_gn = gn._evaluate(problem, z, theta)[2]
        cost_sqp = gn._evaluate(problem, z_sqp, theta)[2]
        assert abs(cost_gn - cost_sqp) <= 1e-6 * cost_sqp
        assert float(np.abs(z - z_sqp).max()) <= 1e-2  # N, of inputs in [-10, 10]


def test_row_sparse_products_equal_the_dense_ones() -> None:
    rng = np.random.default_rng(3)
    dense = rng.normal(size=(40, 25)) * (rng.random((40, 25)) < 0.1)
    dense[7] = 0.0  # an empty row
    sparse = _RowSparse(dense)
    x, m = rng.normal(size=25), rng.normal(size=(25, 6))
    np.testing.assert_allclose(sparse.times_vector(x), dense @ x, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(sparse.times_matrix(m), dense @ m, rtol=1e-13, atol=1e-13)


def test_newton_step_is_the_box_qp_optimum_inside_the_box() -> None:
    rng = np.random.default_rng(5)
    j = rng.normal(size=(30, 8))
    h, g = 2.0 * j.T @ j, rng.normal(size=8)
    free = np.linalg.solve(h, -g)
    wide = np.abs(free).max() + 1.0
    step = _newton_step(h, g, np.full(8, -wide), np.full(8, wide))
    assert step is not None
    ans = DaqpQP(h).solve(g, np.full(8, -wide), np.full(8, wide))
    np.testing.assert_allclose(step, ans.z, rtol=1e-10, atol=1e-12)
    tight = 0.5 * np.abs(free).max()  # the unconstrained minimizer leaves the box
    assert _newton_step(h, g, np.full(8, -tight), np.full(8, tight)) is None
    assert _newton_step(-h, g, np.full(8, -wide), np.full(8, wide)) is None  # not PD


def test_buffered_rollout_is_the_casadi_call_bit_for_bit(warm_solves: list[Any]) -> None:
    problem = warm_solves[0][0]
    rng = np.random.default_rng(7)
    for _ in range(5):
        x0 = rng.normal(size=problem.n)
        u = rng.uniform(-10.0, 10.0, size=(problem.nh, problem.m))
        direct = np.vstack([x0, np.asarray(problem._sim[problem.nh](x0, u.T)).T])
        assert np.array_equal(problem._simulate(x0, u), direct)
