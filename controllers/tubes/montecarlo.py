"""Monte Carlo checks of the tubes (thesis Fig. 5.14): random admissible input deviations.

* LTI (Lemmas 5.1–5.2): the deviation Δx of eq. 5.12 driven by piecewise-constant Δu with
  |Δu| ≤ d μ component-wise over the d delay steps (so ∫Δu′Δu ≤ d³ δ μ′μ = β(d), eq. 5.17),
  sampled on a grid finer than δ; half of the samples are bang-bang (|Δu| = d μ), the extreme
  points of the input set.
* Reachable sets for an energy budget β (Fig. 5.14): inputs u(·) over [0, T] scaled to
  ∫u′u = β exactly.
* Nonlinear (Alg. 5.2): two trajectories from one x(0) ∈ X, inputs u_0(·) ∈ U and
  u = u_0 + Δu ∈ U with |Δu| ≤ d μ, integrated by the simulator's own stepper; samples that
  leave X (outside the set the tube was computed for) are discarded.
"""

from __future__ import annotations

import numpy as np

from drhc_env.models import LTIModel, VehicleModel
from drhc_env.models.integrate import zoh_matrices


def lti_delay_deviations(
    model: LTIModel,
    dt: float,
    delay: int,
    mu: np.ndarray,
    samples: int,
    rng: np.random.Generator,
    sub: int = 10,
) -> np.ndarray:
    """Position deviations |Δξ(t)| (samples, delay·sub + 1, p) over [0, d δ] (eq. 5.12)."""
    pieces = delay * sub
    bound = delay * np.asarray(mu, dtype=float)
    du = rng.uniform(-1.0, 1.0, size=(samples, pieces, model.m))
    bang = rng.random(samples) < 0.5
    du[bang] = np.sign(du[bang])
    du *= bound
    res: np.ndarray = np.abs(_lti_positions(model, dt / sub, du))
    return res


def lti_energy_endpoints(
    model: LTIModel,
    horizon: float,
    beta: float,
    samples: int,
    rng: np.random.Generator,
    pieces: int = 50,
) -> np.ndarray:
    """Positions (samples, p) at t = T from x(0) = 0 under inputs with ∫u′u dt = β (Fig. 5.14)."""
    h = horizon / pieces
    u = rng.normal(size=(samples, pieces, model.m))
    # Smooth half of them (random low-frequency inputs reach further than white noise).
    smooth = rng.random(samples) < 0.5
    u[smooth] = np.cumsum(u[smooth], axis=1)
    energy = (u**2).sum(axis=(1, 2)) * h
    u *= np.sqrt(beta / energy)[:, None, None]
    out: np.ndarray = _lti_positions(model, h, u)[:, -1]
    return out


def _lti_positions(model: LTIModel, h: float, u: np.ndarray) -> np.ndarray:
    """Positions (samples, pieces + 1, p) from x(0) = 0 under piecewise-constant u (ZOH, step h)."""
    ad, bd = zoh_matrices(model.A, model.B, h)
    samples, pieces, _ = u.shape
    x = np.zeros((samples, model.n))
    out = np.zeros((samples, pieces + 1, len(model.position_index)))
    for k in range(pieces):
        x = x @ ad.T + u[:, k] @ bd.T
        out[:, k + 1] = x[:, list(model.position_index)]
    return out


def nonlinear_deviations(
    model: VehicleModel,
    dt: float,
    steps: int,
    delay: int,
    mu: np.ndarray,
    xb: np.ndarray,
    samples: int,
    rng: np.random.Generator,
    input_scale: float = 0.1,
) -> tuple[np.ndarray, int]:
    """Max position deviation per step over the admissible samples, and how many were kept.

    The nominal inputs u_0 are drawn from the box U shrunk about its centre by ``input_scale``
    (full-range random thrust leaves the hovercraft's X within a step or two); the deviation
    Δu spans the whole ±d μ.

    Returns:
        (steps + 1, p) the largest |ξ(y(t_s)) − ξ(x(t_s))| seen, and the number of samples that
        stayed in X.
    """
    stepper = model.make_stepper(dt)
    lo = np.where(np.isfinite(xb[:, 0]), xb[:, 0], -1.0)
    hi = np.where(np.isfinite(xb[:, 1]), xb[:, 1], 1.0)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    x = rng.uniform(mid - half, mid + half, size=(samples, model.n))
    x[:, list(model.position_index)] = 0.0
    y = x.copy()
    bound = delay * np.asarray(mu, dtype=float)
    pos = list(model.position_index)
    dev = np.zeros((samples, steps + 1, len(pos)))
    inside = np.ones(samples, dtype=bool)
    for s in range(steps):
        centre, span = 0.5 * (model.u_min + model.u_max), 0.5 * (model.u_max - model.u_min)
        u0 = centre + input_scale * span * rng.uniform(-1.0, 1.0, size=(samples, model.m))
        du = rng.uniform(-1.0, 1.0, size=(samples, model.m))
        du = np.where(rng.random((samples, 1)) < 0.5, np.sign(du), du) * bound
        u1 = np.clip(u0 + du, model.u_min, model.u_max)
        x = stepper(x, u0)
        y = stepper(y, u1)
        for z in (x, y):
            inside &= np.all((z >= xb[:, 0]) & (z <= xb[:, 1]), axis=1)
        dev[:, s + 1] = np.abs(y[:, pos] - x[:, pos])
    kept = dev[inside]
    out: np.ndarray = kept.max(axis=0) if len(kept) else np.zeros((steps + 1, len(pos)))
    return out, int(inside.sum())
