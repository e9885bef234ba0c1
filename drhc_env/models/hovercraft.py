"""The miniature hovercraft of eq. 4.12 with the parameters of Table 4.1."""

from __future__ import annotations

from typing import Any

import numpy as np

from drhc_env.models.backend import Ops
from drhc_env.models.base import VehicleModel

TABLE_4_1 = {"a1": 1.40, "a2": 0.45, "a3": 14.9, "a4": -2.47, "c1": -0.25, "c2": -0.34, "c3": -9.11}
"""Identified hovercraft parameters (Table 4.1)."""


class Hovercraft(VehicleModel):
    """Three-DOF hovercraft driven by two propellers (eq. 4.12, after Aguiar et al. [148]).

    State ``[u, v, r, ψ, x, y]``: surge and sway speed in the body frame (m/s), yaw rate (rad/s),
    yaw (rad) and inertial position (m). Input ``[F_r, F_l]``: right and left thrust in N,
    saturated at −10 ≤ F ≤ 10 (§4.2.2)::

        u̇ = c₁u + v r + a₁F_r + a₂F_l      ψ̇ = r
        v̇ = c₂v − u r                      ẋ = u cos ψ − v sin ψ
        ṙ = c₃r + a₃F_r + a₄F_l            ẏ = u sin ψ + v cos ψ
    """

    name = "hovercraft"
    state_names = ("u", "v", "r", "psi", "x", "y")
    state_units = ("m/s", "m/s", "rad/s", "rad", "m", "m")
    input_names = ("F_r", "F_l")
    input_units = ("N", "N")
    position_index = (4, 5)

    def __init__(
        self,
        u_min: np.ndarray | None = None,
        u_max: np.ndarray | None = None,
        speed_max: float = float("inf"),
        **parameters: float,
    ) -> None:
        super().__init__(
            np.full(2, -10.0) if u_min is None else u_min,
            np.full(2, 10.0) if u_max is None else u_max,
            speed_max,
        )
        unknown = set(parameters) - set(TABLE_4_1)
        if unknown:
            raise ValueError(
                f"hovercraft: unknown parameter(s) {sorted(unknown)}; allowed: {sorted(TABLE_4_1)}"
            )
        self.params = {**TABLE_4_1, **{k: float(v) for k, v in parameters.items()}}

    def rhs(self, x: Any, u: Any, ops: Ops) -> Any:
        """Eq. 4.12."""
        p = self.params
        su, sv, r, psi, _, _ = ops.split(x, 6)
        fr, fl = ops.split(u, 2)
        c, s = ops.cos(psi), ops.sin(psi)
        return ops.stack(
            [
                p["c1"] * su + sv * r + p["a1"] * fr + p["a2"] * fl,
                p["c2"] * sv - su * r,
                p["c3"] * r + p["a3"] * fr + p["a4"] * fl,
                r,
                su * c - sv * s,
                su * s + sv * c,
            ]
        )

    def planar_velocity(self, x: np.ndarray) -> np.ndarray:
        """Return the inertial velocity (ẋ, ẏ)."""
        x = np.asarray(x)
        su, sv, psi = x[..., 0], x[..., 1], x[..., 3]
        c, s = np.cos(psi), np.sin(psi)
        return np.stack([su * c - sv * s, su * s + sv * c], axis=-1)

    def state_from_motion(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Surge along the velocity, no sway or yaw rate; heading 0 when at rest."""
        p = np.asarray(position, dtype=float)
        v = np.asarray(velocity, dtype=float)
        speed = np.hypot(v[..., 0], v[..., 1])
        heading = np.where(speed > 1e-9, np.arctan2(v[..., 1], v[..., 0]), 0.0)
        zero = np.zeros_like(speed)
        return np.stack([speed, zero, zero, heading, p[..., 0], p[..., 1]], axis=-1)
