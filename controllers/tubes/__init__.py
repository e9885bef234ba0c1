"""Reachable-set tubes of thesis Ch. 5.

LTI ellipsoids (Lemmas 5.1–5.2) and the offline nonlinear tube of Algorithm 5.2 (with its on-disk
cache).
"""

from __future__ import annotations

from controllers.tubes.errors import TubeError
from controllers.tubes.lti import (
    EllipsoidTube,
    beta_delay,
    controllability_gramian,
    lmi_diagonal_shape,
    lti_tube,
)

__all__ = [
    "EllipsoidTube",
    "TubeError",
    "beta_delay",
    "controllability_gramian",
    "lmi_diagonal_shape",
    "lti_tube",
]
