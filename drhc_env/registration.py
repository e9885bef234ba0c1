"""Register every shipped scenario with PettingZoo's registry as ``drhc/<scenario>-v0``."""

from __future__ import annotations

import pettingzoo

from drhc_env.scenarios import list_scenarios

ENV_ENTRY_POINT = "drhc_env.env:parallel_env"


def env_id(scenario: str) -> str:
    """The registry id of a scenario: ``drhc/<scenario>-v0``."""
    return f"drhc/{scenario}-v0"


def register_scenarios() -> list[str]:
    """Register all shipped scenarios (idempotent); return their ids."""
    ids = []
    for name in list_scenarios():
        eid = env_id(name)
        if eid not in pettingzoo.parallel_registry:
            pettingzoo.register("parallel", eid, ENV_ENTRY_POINT, kwargs={"scenario": name})
        ids.append(eid)
    return ids
