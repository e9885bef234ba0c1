"""The message a vehicle broadcasts: its predicted trajectory, stamped with the send step."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Message:
    """A plan x^{i,i}_{t_k}(·) sent by vehicle ``sender`` at step ``sent_step`` to ``receiver``.

    Attributes:
        sender: Sending vehicle (0-based).
        receiver: Receiving vehicle (0-based).
        sent_step: Step k at which the plan was computed and sent.
        payload: Predicted states on t_k, t_k + δ, …, t_k + T, shape (N + 1, n).
        size_bytes: Packet size K_ij in bytes.
    """

    sender: int
    receiver: int
    sent_step: int
    payload: np.ndarray
    size_bytes: float

    def age(self, step: int) -> int:
        """Age d = k − sent_step of this plan at step ``step``."""
        return step - self.sent_step
