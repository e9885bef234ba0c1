"""Small array helpers for the per-episode hot paths (reset runs once per episode, often)."""

from __future__ import annotations

from typing import Any

import numpy as np


def filled(shape: int | tuple[int, ...], value: Any, dtype: Any = float) -> np.ndarray:
    """``np.full(shape, value, dtype)`` without its Python-level overhead (≈ 4× faster, small)."""
    out = np.empty(shape, dtype=dtype)
    out.fill(value)
    return out
