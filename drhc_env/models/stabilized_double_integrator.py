"""The inner-loop-stabilized double integrator of §5.4.3."""

from __future__ import annotations

import numpy as np

from drhc_env.models.base import LTIModel

INNER_LOOP_GAIN = np.array([[0.1, 0.0, 1.0, 0.0], [0.0, 0.25, 0.0, 2.5]])
"""The inner-loop gain K of §5.4.3 (poles at −0.0513 and −1.9487, each twice)."""


class StabilizedDoubleIntegrator(LTIModel):
    """Damped double integrator ξ̇ = v, v̇ = −v + diag(1, 0.4) u under the inner loop u = −Kx + w.

    State ``[ξx, ξy, vx, vy]`` (m, m, m/s, m/s) — the ordering under which the K of §5.4.3 places
    the poles at −0.0513 and −1.9487. The decision input is the outer command ``w`` (m/s²), so the
    closed loop is ẋ = (A − B K) x + B w: stable, as the Gramian tube of Ch. 5 requires. The thesis
    gives no bound on w; scenarios set one.
    """

    name = "stabilized_double_integrator"
    state_names = ("x", "y", "vx", "vy")
    state_units = ("m", "m", "m/s", "m/s")
    input_names = ("w1", "w2")
    input_units = ("m/s^2", "m/s^2")
    position_index = (0, 1)

    def __init__(
        self,
        u_min: np.ndarray | None = None,
        u_max: np.ndarray | None = None,
        speed_max: float = float("inf"),
        gain: np.ndarray | None = None,
    ) -> None:
        super().__init__(
            np.full(2, -10.0) if u_min is None else u_min,
            np.full(2, 10.0) if u_max is None else u_max,
            speed_max,
        )
        self.open_loop_A = np.array(
            [[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -1, 0], [0, 0, 0, -1]], dtype=float
        )
        self.B = np.array([[0, 0], [0, 0], [1, 0], [0, 0.4]], dtype=float)
        self.K = INNER_LOOP_GAIN.copy() if gain is None else np.asarray(gain, dtype=float)
        if self.K.shape != (2, 4):
            raise ValueError(f"{self.name}: gain K must have shape (2, 4), got {self.K.shape}")
        self.A = self.open_loop_A - self.B @ self.K

    def planar_velocity(self, x: np.ndarray) -> np.ndarray:
        """Return (vx, vy)."""
        return np.asarray(x)[..., [2, 3]]

    def state_from_motion(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Return ``[ξx, ξy, vx, vy]``."""
        p = np.asarray(position, dtype=float)
        v = np.asarray(velocity, dtype=float)
        return np.concatenate([p[..., :2], v[..., :2]], axis=-1)
