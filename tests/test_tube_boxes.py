"""Tube boxes as drawn by render, --plot and --gif (eq. 5.8)."""

from __future__ import annotations

import numpy as np

from drhc_env.tube_boxes import tube_boxes


def test_boxes_of_vehicles_with_a_tube_and_a_position() -> None:
    centres = np.array([[0.0, 0.0], [10.0, 5.0], [np.nan, 0.0], [3.0, 3.0]])
    alpha = np.array([[1.0, 2.0], [0.0, 0.0], [1.0, 1.0], [0.5, 0.0]])
    boxes, idx = tube_boxes(centres, alpha)
    np.testing.assert_array_equal(idx, [0, 3])  # no tube (1), no position (2)
    np.testing.assert_array_equal(boxes[0], [[-1, -2], [1, -2], [1, 2], [-1, 2]])
    np.testing.assert_array_equal(boxes[1], [[2.5, 3], [3.5, 3], [3.5, 3], [2.5, 3]])
    empty, none = tube_boxes(centres, np.zeros((4, 2)))
    assert empty.shape == (0, 4, 2) and none.size == 0
