"""What ``drhc-bench tube SCENARIO`` prints: M, β and α of the scenario's vehicles.

Registered as the entry point ``drhc_env.tubes: report`` so that ``drhc_env`` (which never imports
``controllers``, and whose core dependencies include neither CVXPY nor CasADi) finds it by group.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.tubes.errors import TubeError, check_delay, check_mu
from controllers.tubes.lti import beta_delay, lti_tube
from drhc_env.models import LTIModel, VehicleModel

DEFAULT_MU_FRACTION = 0.025
"""Default manoeuvrability μ: this fraction of each input's range (the thesis gives none for
§5.3.5–5.3.6; on tube_lti_6 (U = [−10, 10]², μ = 0.5 m/s²) the tube at d = 8 is 6.4 m and the
expanded formation keeps every neighbour pair ≥ 6.9 m apart after the fault)."""


def default_mu(model: VehicleModel) -> np.ndarray:
    """μ per input component: :data:`DEFAULT_MU_FRACTION` of the range of U (input units)."""
    span = np.where(np.isfinite(model.u_max - model.u_min), model.u_max - model.u_min, 1.0)
    out: np.ndarray = DEFAULT_MU_FRACTION * span
    return out


def scenario_delays(config: Any) -> dict[int, int]:
    """Delay d (steps) on each vehicle's links.

    The fault delay for faulty vehicles, else the network's fixed delay (1 if none).
    """
    base = int(config.network.delay or 1)
    out = dict.fromkeys(range(config.n_vehicles), base)
    for f in config.faults:
        if f.delay is not None:
            out[f.vehicle] = max(out[f.vehicle], int(f.delay))
    return out


def tube_report(config: Any, delay: int | None = None, mu: float | None = None) -> dict[str, Any]:
    """M (diagonal), β and α for every vehicle of the scenario ``config``.

    Args:
        config: A validated :class:`~drhc_env.scenarios.ScenarioConfig`.
        delay: d in steps for every vehicle (default: :func:`scenario_delays`).
        mu: μ on every input component (default :func:`default_mu`).

    Raises:
        TubeError: for a negative or non-finite μ or delay, or a tube that cannot be computed.
    """
    model = config.make_model()
    dt = float(config.timing.dt)
    steps = int(config.timing.horizon_steps)
    mu_arr = default_mu(model) if mu is None else check_mu(mu, model.m)
    delays = scenario_delays(config)
    if delay is not None:
        d = check_delay(delay)
        delays = dict.fromkeys(delays, d)
    out: dict[str, Any] = {
        "scenario": config.name,
        "model": model.name,
        "dt": dt,
        "horizon": steps * dt,
        "mu": mu_arr.tolist(),
        "position_states": [model.state_names[i] for i in model.position_index],
    }
    vehicles: dict[str, Any] = {}
    if isinstance(model, LTIModel):
        tube = lti_tube(model.A, model.B, model.position_index, "auto", horizon=steps * dt)
        out.update(
            method=tube.method,
            gramian_horizon=tube.horizon,
            state_order=list(model.state_names),
            M_diagonal=tube.diagonal().tolist(),
            M_is_diagonal=bool(np.allclose(tube.shape, np.diag(tube.diagonal()))),
        )
        for i, d in delays.items():
            beta = beta_delay(d, mu_arr, dt)
            vehicles[f"vehicle_{i + 1}"] = {
                "delay": d,
                "beta": beta,
                "alpha": tube.radius(beta).tolist(),
            }
    else:
        from controllers.tubes.nonlinear import nonlinear_tube

        out.update(method="alg_5_2", times=[s * dt for s in range(steps + 1)])
        tables: dict[int, Any] = {}
        for i, d in delays.items():
            if d not in tables:
                tables[d] = nonlinear_tube(model, dt, steps, d, mu_arr)
            tab = tables[d]
            vehicles[f"vehicle_{i + 1}"] = {
                "delay": d,
                "beta": (d * mu_arr).tolist(),  # |u − u_0| ≤ d μ (eq. 5.26)
                "alpha_now": tab.radius_at(d).tolist(),
                "alpha": tab.alpha.tolist(),
                "from_cache": tab.from_cache,
            }
    if not vehicles:
        raise TubeError(f"scenario {config.name!r} has no vehicles")
    out["vehicles"] = vehicles
    return out
