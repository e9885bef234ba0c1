"""Tube radii for a vehicle's controller: offline or cached, nothing but a lookup online.

LTI models: the ellipsoid of :func:`~controllers.tubes.lti.lti_tube` is computed once per
(A, B, T) in the process; α(d) = √(d³ δ μ′μ) · unit radius is one multiply (§5.2.1: "d can be
decomposed from β and multiplied by the computed bound when determined online"). Nonlinear
models: the Alg. 5.2 table per (d, μ) from the disk cache (computed once, then reused).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.tubes.errors import TubeError, check_delay, check_mu
from controllers.tubes.lti import EllipsoidTube, lti_tube
from drhc_env.models import LTIModel, VehicleModel

_LTI_TUBES: dict[tuple[bytes, bytes, float, str], EllipsoidTube] = {}


def shared_lti_tube(model: LTIModel, horizon: float, method: str = "auto") -> EllipsoidTube:
    """The model's tube ellipsoid, computed once per process for (A, B, T, method)."""
    key = (model.A.tobytes(), model.B.tobytes(), float(horizon), method)
    tube = _LTI_TUBES.get(key)
    if tube is None:
        tube = _LTI_TUBES[key] = lti_tube(
            model.A, model.B, model.position_index, method, horizon=horizon
        )
    return tube


class TubeRadii:
    """α^j for a neighbour seen with delay d and manoeuvrability μ (eq. 5.9 / Alg. 5.2).

    Args:
        model: The (homogeneous) fleet's model.
        dt: δ in s.
        horizon_steps: N (plans have N + 1 samples).
        method: LTI tube method (``"auto"``, ``"lmi"``, ``"gramian"``).
        **nonlinear: Extra arguments of :func:`~controllers.tubes.nonlinear.nonlinear_tube`.
    """

    def __init__(
        self,
        model: VehicleModel,
        dt: float,
        horizon_steps: int,
        method: str = "auto",
        **nonlinear: Any,
    ) -> None:
        self.model, self.dt, self.nh = model, float(dt), int(horizon_steps)
        self._nl_kwargs = nonlinear
        self._tables: dict[tuple[int, bytes], np.ndarray] = {}
        self.lti: EllipsoidTube | None = None
        if isinstance(model, LTIModel):
            self.lti = shared_lti_tube(model, self.nh * self.dt, method)
        elif method not in ("auto",):
            raise TubeError(f"tube method {method!r} applies to LTI models only")

    def table(self, d: int, mu: np.ndarray) -> np.ndarray:
        """α at every plan sample s = 0 … N (N + 1, p) for delay d and μ (memoized; read-only)."""
        key = (d, np.asarray(mu, dtype=float).tobytes())
        tab = self._tables.get(key)
        if tab is not None:
            return tab
        d = check_delay(d)
        mu = check_mu(mu, self.model.m)
        if self.lti is not None:
            tab = np.tile(self.lti.delay_radius(d, mu, self.dt), (self.nh + 1, 1))
        else:
            from controllers.tubes.nonlinear import nonlinear_tube

            res = nonlinear_tube(self.model, self.dt, self.nh, d, mu, **self._nl_kwargs)
            tab = res.alpha.copy()
        tab.setflags(write=False)  # shared by every caller (and kept by the tube monitors)
        self._tables[key] = tab
        return tab

    def now(self, d: int, mu: np.ndarray) -> np.ndarray:
        """α (p,) at t_k for a plan sent d steps ago: the table's sample s = d."""
        tab = self.table(d, mu)
        out: np.ndarray = tab[min(int(d), len(tab) - 1)]
        return out
