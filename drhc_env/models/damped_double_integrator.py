"""The damped double integrator of eqs. 2.36 / 4.7 / 7.44."""

from __future__ import annotations

import numpy as np

from drhc_env.models.base import LTIModel


class DampedDoubleIntegrator(LTIModel):
    """Planar point mass with unit velocity damping (eqs. 2.36, 4.7, 7.44).

    ẋ₁ = x₂, ẋ₂ = −x₂ + u₁, ẋ₃ = x₄, ẋ₄ = −x₄ + u₂, with state ``[x, ẋ, y, ẏ]``
    (m, m/s, m, m/s) and input ``[u₁, u₂]`` in m/s². The thesis saturates 0 ≤ u ≤ 10 and
    ‖v‖ ≤ 10 m/s (§2.2.6); both are constructor arguments.
    """

    name = "damped_double_integrator"
    state_names = ("x", "vx", "y", "vy")
    state_units = ("m", "m/s", "m", "m/s")
    input_names = ("u1", "u2")
    input_units = ("m/s^2", "m/s^2")
    position_index = (0, 2)

    def __init__(
        self,
        u_min: np.ndarray | None = None,
        u_max: np.ndarray | None = None,
        speed_max: float = 10.0,
        damping: float = 1.0,
    ) -> None:
        super().__init__(
            np.zeros(2) if u_min is None else u_min,
            np.full(2, 10.0) if u_max is None else u_max,
            speed_max,
        )
        c = float(damping)
        self.A = np.array([[0, 1, 0, 0], [0, -c, 0, 0], [0, 0, 0, 1], [0, 0, 0, -c]], dtype=float)
        self.B = np.array([[0, 0], [1, 0], [0, 0], [0, 1]], dtype=float)

    def planar_velocity(self, x: np.ndarray) -> np.ndarray:
        """Return (ẋ, ẏ)."""
        return np.asarray(x)[..., [1, 3]]

    def state_from_motion(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Return ``[x, ẋ, y, ẏ]``."""
        p = np.asarray(position, dtype=float)
        v = np.asarray(velocity, dtype=float)
        return np.stack([p[..., 0], v[..., 0], p[..., 1], v[..., 1]], axis=-1)
