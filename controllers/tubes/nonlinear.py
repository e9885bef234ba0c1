"""The offline tube of nonlinear vehicles: Algorithm 5.2 (thesis §5.2.2, eqs. 5.22–5.27).

For each time t_s = s δ of the plan (s = 1 … S) and each position axis p, solve

    α_p(t_s) = max  ξ_p(y(t_s)) − ξ_p(x(t_s))                                  (5.23, Alg. 5.2)
    over x(0) = y(0) ∈ X, nominal inputs u_0(·) ∈ U, perturbed inputs u(·) ∈ U,
    s.t. ẋ = f(x, u_0), ẏ = f(y, u), x(t), y(t) ∈ X, |u(t) − u_0(t)| ≤ d μ        (5.25–5.26)

with the nominal trajectory x(·, u_0) a decision variable too (so the tube holds around any
plan). Inputs are piecewise constant over δ (the DRHC's zero-order hold) and the dynamics are the
controllers' own discretization F_δ (RK4 substeps, :func:`controllers.shooting.discrete_dynamics`).
The problem is swap-symmetric ((x, u_0) ↔ (y, u)), so the maximum of ξ_p(x) − ξ_p(y) is the same
and the tube is |ξ(t) − ξ_plan(t)| < α(t) (5.27).

The NLP is non-concave: IPOPT finds local maxima, so every (s, p) is solved from ``starts``
seeded random initial guesses and the largest local maximum is kept (a lower estimate of the
true maximum — the Monte Carlo check of :mod:`controllers.tubes.montecarlo` tests it). Dynamics
that do not depend on the position (checked numerically) have x(0)'s position fixed at 0.

The state set X is not given by the thesis for the hovercraft; :data:`DEFAULT_STATE_BOUNDS`
chooses the operating envelope of the Ch. 4/5 hovercraft missions (targets move at ≤ 5 m/s).
Results are cached on disk (:mod:`controllers.tubes.cache`), keyed by the model, its parameters,
U, X, μ, d, δ, the horizon and the solver settings.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controllers.tubes import cache
from controllers.tubes.errors import TubeError, check_delay, check_mu
from drhc_env.models import VehicleModel

DEFAULT_STATE_BOUNDS: dict[str, dict[str, tuple[float, float]]] = {
    "hovercraft": {
        "u": (-6.0, 6.0),  # surge m/s: the Ch. 4/5 targets move at up to ~5 m/s
        "v": (-2.0, 2.0),  # sway m/s
        "r": (-2.0, 2.0),  # yaw rate rad/s
        "psi": (-math.pi, math.pi),
    }
}
"""State set X of Alg. 5.2 per model (names from ``model.state_names``; others unbounded)."""

IPOPT_TUBE_OPTIONS: dict[str, Any] = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.max_iter": 200,
    "ipopt.tol": 1e-8,
    "print_time": False,
    "error_on_fail": False,
}


@dataclass(frozen=True)
class TabulatedTube:
    """α(t) tabulated at the plan samples t_s = s δ (Alg. 5.2 step 3).

    Attributes:
        dt: δ in s.
        delay: d in steps.
        mu: μ per input component.
        alpha: (S + 1, p) radius per position axis in m at s = 0 … S (α(0) = 0).
        from_cache: Whether the values came from the disk cache.
    """

    dt: float
    delay: int
    mu: np.ndarray
    alpha: np.ndarray
    from_cache: bool = False

    @property
    def times(self) -> np.ndarray:
        """t_s = s δ in s."""
        out: np.ndarray = np.arange(len(self.alpha)) * self.dt
        return out

    def radius_at(self, s: int | np.ndarray) -> np.ndarray:
        """α at plan sample(s) ``s`` (clipped to the table), in m."""
        idx = np.clip(np.asarray(s, dtype=int), 0, len(self.alpha) - 1)
        out: np.ndarray = self.alpha[idx]
        return out


def state_bounds(model: VehicleModel, bounds: dict[str, tuple[float, float]] | None) -> np.ndarray:
    """X as an (n, 2) array of [low, high] per state (±inf where unbounded).

    Raises:
        TubeError: for a model without default bounds when none are given, or an unknown name.
    """
    if bounds is None:
        if model.name not in DEFAULT_STATE_BOUNDS:
            raise TubeError(
                f"the nonlinear tube (Alg. 5.2) needs a state set X for model {model.name!r};"
                f" defaults exist for {sorted(DEFAULT_STATE_BOUNDS)}; pass state_bounds"
            )
        bounds = DEFAULT_STATE_BOUNDS[model.name]
    out = np.tile([-np.inf, np.inf], (model.n, 1))
    for name, (lo, hi) in bounds.items():
        if name not in model.state_names:
            raise TubeError(
                f"state bound {name!r} is not a state of {model.name!r}: {model.state_names}"
            )
        if not lo < hi:
            raise TubeError(f"state bound {name!r} needs low < high, got ({lo}, {hi})")
        out[model.state_names.index(name)] = (lo, hi)
    return out


def _position_free(model: VehicleModel, xb: np.ndarray, seed: int = 0) -> bool:
    """Whether f does not depend on the position states (then x(0)'s position can be 0)."""
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(xb[:, 0]), xb[:, 0], -1.0)
    hi = np.where(np.isfinite(xb[:, 1]), xb[:, 1], 1.0)
    for _ in range(3):
        x = rng.uniform(lo, hi)
        u = rng.uniform(model.u_min, model.u_max)
        x2 = x.copy()
        x2[list(model.position_index)] += rng.normal(size=2) * 10
        if not np.allclose(model.f(x, u), model.f(x2, u), atol=1e-9):
            return False
    return True


def tube_key(
    model: VehicleModel,
    dt: float,
    steps: int,
    delay: int,
    mu: np.ndarray,
    xb: np.ndarray,
    starts: int,
    seed: int,
    substeps: int,
) -> dict[str, Any]:
    """The cache key: everything the tabulated α depends on."""
    params = getattr(model, "params", None)
    return {
        "kind": "alg_5_2",
        "model": model.name,
        "params": {k: float(v) for k, v in sorted((params or {}).items())},
        "A": np.asarray(getattr(model, "A", [])).tolist(),
        "B": np.asarray(getattr(model, "B", [])).tolist(),
        "u_min": model.u_min.tolist(),
        "u_max": model.u_max.tolist(),
        "state_bounds": [[float(a), float(b)] for a, b in xb],
        "mu": [float(v) for v in mu],
        "delay": int(delay),
        "dt": float(dt),
        "steps": int(steps),
        "starts": int(starts),
        "seed": int(seed),
        "substeps": int(substeps),
    }


def nonlinear_tube(
    model: VehicleModel,
    dt: float,
    steps: int,
    delay: int,
    mu: float | np.ndarray,
    bounds: dict[str, tuple[float, float]] | None = None,
    starts: int = 4,
    seed: int = 0,
    use_cache: bool = True,
    cache_root: Path | None = None,
    substeps: int = 4,
) -> TabulatedTube:
    """Algorithm 5.2: α(t_s), s = 0 … ``steps``, for delay d and manoeuvrability μ.

    Args:
        model: Vehicle model (eq. 2.1; any :class:`VehicleModel`).
        dt: δ in s.
        steps: S, the number of plan samples tabulated (the horizon N).
        delay: d in steps (β = d μ, eq. 5.26).
        mu: μ per input component (scalar or (m,)), in input units.
        bounds: X by state name (default :data:`DEFAULT_STATE_BOUNDS`).
        starts: Random initial guesses per NLP (multi-start).
        seed: Seed of the initial guesses.
        use_cache: Read and write the disk cache.
        cache_root: Cache root (default :func:`controllers.tubes.cache.cache_dir`).
        substeps: RK4 substeps per δ.

    Raises:
        TubeError: for bad μ, d, δ, steps or X.
    """
    d = check_delay(delay)
    mu_arr = check_mu(mu, model.m)
    if not (np.isfinite(dt) and dt > 0):
        raise TubeError(f"sampling time dt must be finite and > 0 s, got {dt!r}")
    if steps < 1 or starts < 1:
        raise TubeError(f"steps and starts must be >= 1, got steps={steps}, starts={starts}")
    xb = state_bounds(model, bounds)
    key = tube_key(model, dt, steps, d, mu_arr, xb, starts, seed, substeps)
    if use_cache:
        axes = len(model.position_index)
        hit = cache.load(key, cache_root, lambda values: alpha_problem(values, steps, axes))
        if hit is not None:
            alpha = np.asarray(hit["alpha"], dtype=float)
            alpha.setflags(write=False)
            return TabulatedTube(float(dt), d, mu_arr, alpha, True)
    alpha = _solve_table(model, dt, steps, d * mu_arr, xb, starts, seed, substeps)
    if use_cache:
        cache.store(key, {"alpha": alpha.tolist()}, cache_root)
    return TabulatedTube(float(dt), d, mu_arr, alpha, False)


def alpha_problem(values: dict[str, Any], steps: int, axes: int) -> str | None:
    """What is wrong with a cached ``{"alpha": ...}`` table of ``steps`` + 1 rows, or ``None``.

    A usable table has shape (steps + 1, axes), finite entries, α ≥ 0 and α(0) = 0 (Alg. 5.2:
    the two trajectories start together). Anything else (a NaN radius gave solver failures, a
    radius of −1e6 tube violations, a wrong shape an IndexError mid-run) is recomputed.
    """
    if "alpha" not in values:
        return "no 'alpha' field"
    try:
        alpha = np.asarray(values["alpha"], dtype=float)
    except (TypeError, ValueError):
        return "'alpha' is not a table of numbers"
    if alpha.shape != (steps + 1, axes):
        return f"'alpha' has shape {alpha.shape}, expected {(steps + 1, axes)}"
    if not np.all(np.isfinite(alpha)):
        return "'alpha' holds NaN or inf"
    if np.any(alpha < 0):
        return f"'alpha' holds negative radii (min {float(alpha.min()):g})"
    if np.any(alpha[0] != 0):
        return "'alpha' does not start at 0 (α(0) = 0: both trajectories start together)"
    return None


def _solve_table(
    model: VehicleModel,
    dt: float,
    steps: int,
    du_max: np.ndarray,
    xb: np.ndarray,
    starts: int,
    seed: int,
    substeps: int,
) -> np.ndarray:
    """The maxima of (5.23) for s = 1 … steps and each position axis (row 0 is α(0) = 0)."""
    pos = list(model.position_index)
    alpha = np.zeros((steps + 1, len(pos)))
    if not np.any(du_max > 0):
        return alpha
    rng = np.random.default_rng(seed)
    pos_free = _position_free(model, xb)
    for s in range(1, steps + 1):
        solver, lbw, ubw, lbg, ubg = _build(model, dt, s, xb, pos_free, substeps)
        for a, _ in enumerate(pos):
            c = np.zeros(len(pos))
            c[a] = 1.0
            best = 0.0
            for _ in range(starts):
                w0 = _initial_guess(model, s, du_max, xb, pos_free, rng)
                sol = solver(
                    x0=w0, p=np.concatenate([c, du_max]), lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg
                )
                if solver.stats().get("success", False):
                    best = max(best, -float(sol["f"]))
            alpha[s, a] = best
    return alpha


_SOLVERS: dict[str, Any] = {}
"""Compiled NLPs of (5.23) per (model, X, δ, s): built once per process, reused for every d, μ."""


def _build(
    model: VehicleModel,
    dt: float,
    s: int,
    xb: np.ndarray,
    pos_free: bool,
    substeps: int,
) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The NLP of (5.23) for t_s = s δ: w = [x(0), u_0 (s·m), u (s·m)], p = [axis weight, d μ]."""
    import casadi as ca

    from controllers.shooting import discrete_dynamics

    n, m, npos = model.n, model.m, len(model.position_index)
    bounded = [i for i in range(n) if np.isfinite(xb[i]).any()]
    lbg_list: list[float] = []
    ubg_list: list[float] = []
    for _ in range(s):
        lbg_list += 2 * xb[bounded, 0].tolist() + [-np.inf] * (2 * m)
        ubg_list += 2 * xb[bounded, 1].tolist() + [0.0] * (2 * m)
    lbw = np.concatenate([xb[:, 0], np.tile(model.u_min, 2 * s)])
    ubw = np.concatenate([xb[:, 1], np.tile(model.u_max, 2 * s)])
    pos = list(model.position_index)
    if pos_free:
        lbw[pos] = ubw[pos] = 0.0
    key = json.dumps(
        [tube_key(model, dt, s, 0, np.zeros(m), xb, 1, 0, substeps), pos_free], sort_keys=True
    )
    solver = _SOLVERS.get(key)
    if solver is None:
        step = discrete_dynamics(model, dt, substeps)
        w = ca.SX.sym("w", n + 2 * s * m)
        p = ca.SX.sym("p", npos + m)
        c, du_max = p[:npos], p[npos:]
        x = w[:n]
        y = w[:n]
        g = []
        for h in range(s):
            u0 = w[n + h * m : n + (h + 1) * m]
            u1 = w[n + (s + h) * m : n + (s + h + 1) * m]
            x = step(x, u0)
            y = step(y, u1)
            g += [x[bounded], y[bounded], u1 - u0 - du_max, u0 - u1 - du_max]
        nlp = {"x": w, "p": p, "f": -ca.dot(c, y[pos] - x[pos]), "g": ca.vertcat(*g)}
        solver = _SOLVERS[key] = ca.nlpsol(
            f"tube_{model.name}_{s}", "ipopt", nlp, IPOPT_TUBE_OPTIONS
        )
    return solver, lbw, ubw, np.asarray(lbg_list), np.asarray(ubg_list)


def _initial_guess(
    model: VehicleModel,
    s: int,
    du_max: np.ndarray,
    xb: np.ndarray,
    pos_free: bool,
    rng: np.random.Generator,
) -> np.ndarray:
    """A random start: x(0) inside X (scaled in by half), u_0 in U, u = u_0 + a deviation."""
    lo = np.where(np.isfinite(xb[:, 0]), xb[:, 0], -1.0)
    hi = np.where(np.isfinite(xb[:, 1]), xb[:, 1], 1.0)
    mid, half = 0.5 * (lo + hi), 0.25 * (hi - lo)
    x0 = rng.uniform(mid - half, mid + half)
    if pos_free:
        x0[list(model.position_index)] = 0.0
    u0 = rng.uniform(model.u_min, model.u_max, size=(s, model.m))
    u1 = np.clip(u0 + rng.uniform(-du_max, du_max, size=(s, model.m)), model.u_min, model.u_max)
    return np.concatenate([x0, u0.ravel(), u1.ravel()])
