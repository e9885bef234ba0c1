"""Delayed, lossy, bandwidth-limited, fault-prone messaging between vehicles."""

from __future__ import annotations

from drhc_env.network.faults import FAULT_KINDS, DeviceStatus, FaultEvent, FaultSchedule
from drhc_env.network.lane import MessageLane
from drhc_env.network.loss import BernoulliLoss, GilbertElliottLoss, LossModel, NoLoss
from drhc_env.network.message import Message
from drhc_env.network.network import LinkSettings, Network, default_packet_bytes

__all__ = [
    "FAULT_KINDS",
    "BernoulliLoss",
    "DeviceStatus",
    "FaultEvent",
    "FaultSchedule",
    "GilbertElliottLoss",
    "LinkSettings",
    "LossModel",
    "Message",
    "MessageLane",
    "Network",
    "NoLoss",
    "default_packet_bytes",
]
