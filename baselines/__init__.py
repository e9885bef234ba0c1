"""Learned plug-ins (stable-baselines3): adapters, training envs, shipped PPO models.

Importing this package registers the Gymnasium env ``drhc/BandwidthAllocation-v0``; it does not
import torch or SB3 (those load when a learned policy is built or trained; extra ``rl``).
"""

from __future__ import annotations

from baselines.allocation_env import ENV_ID, BandwidthAllocationEnv, register

register()

__all__ = ["ENV_ID", "BandwidthAllocationEnv", "register"]
