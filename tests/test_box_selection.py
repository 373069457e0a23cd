"""The box-selected layer (policies.perception.boxsel): scan points projected by the lidar-to-pixel matrix,
kept inside a deflated box, and their per-box step features. Cases worked by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from policies.perception import (
    box_select,
    box_select_mask,
    box_step_features,
    project_scan,
)
from policies.perception.sdsn import SUMMARY_FEATURES

# Camera looking along the lidar's x, 0.1 m above the scan plane, f = 100 px, centre (160, 120):
# R: x_c = −y_L, y_c = −z_L, z_c = x_L; t = (0, 0.1, 0). M = K [R | t]:
#   u = (160 x − 100 y) / x = 160 − 100 y / x,   v = (120 x + 10) / x = 120 + 10 / x,   z_c = x
M_HAND = np.array([[160.0, -100.0, 0.0, 0.0], [120.0, 0.0, -100.0, 10.0], [1.0, 0.0, 0.0, 0.0]])


def _scan(points_xy: list[tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
    xy = np.array(points_xy, dtype=float)
    return np.hypot(xy[:, 0], xy[:, 1]), np.arctan2(xy[:, 1], xy[:, 0])


def test_project_scan_hand_matrix() -> None:
    ranges, angles = _scan([(5.0, 0.0), (5.0, 1.0), (-5.0, 0.0)])
    uv, depth = project_scan(M_HAND, ranges, angles)
    np.testing.assert_allclose(uv[:2], [[160.0, 122.0], [140.0, 122.0]])
    np.testing.assert_allclose(depth, [5.0, 5.0, -5.0])
    assert np.isnan(uv[2]).all()


def test_box_select_hand_points() -> None:
    points = [
        (5.0, 0.0),  # 0: (160, 122) inside
        (5.0, 1.0),  # 1: (140, 122) on the left edge
        (5.0, -1.0),  # 2: (180, 122) on the right edge
        (5.0, 0.5),  # 3: (150, 122) inside, 10 px from the left edge
        (2.0, 0.0),  # 4: (160, 125) inside
        (0.2, 0.0),  # 5: (160, 170) below the box
        (-5.0, 0.0),  # 6: behind the camera; (160, 118) if the depth were not checked
        (5.0, 3.0),  # 7: (100, 122) left of the box
    ]
    ranges, angles = _scan(points)
    box = np.array([[140.0, 100.0, 180.0, 140.0, 0.9]])
    assert box_select(M_HAND, ranges, angles, box)[0].tolist() == [0, 1, 2, 3, 4]
    # u_d = 5 px drops the edge points, keeps the one 10 px inside
    assert box_select(M_HAND, ranges, angles, box, deflation_px=5.0)[0].tolist() == [0, 3, 4]
    assert box_select(M_HAND, ranges, angles, box, deflation_px=15.0)[0].tolist() == [0, 4]
    # vectorised over boxes; a second box around point 7 only
    two = np.array([[140.0, 100.0, 180.0, 140.0], [90.0, 110.0, 110.0, 130.0]])
    mask = box_select_mask(M_HAND, ranges, angles, two, 2.0)
    assert mask.shape == (2, 8)
    assert np.flatnonzero(mask[1]).tolist() == [7]
    # no return (nan or 0 range) is never kept
    assert box_select(M_HAND, np.array([np.nan, 0.0]), np.zeros(2), box)[0].size == 0


def test_box_step_features_one_row_per_box() -> None:
    ranges, angles = _scan([(5.0, 0.0), (5.0, 0.5), (5.0, 3.0)])
    boxes = np.array([[140.0, 100.0, 180.0, 140.0], [0.0, 0.0, 10.0, 10.0]])
    feats = box_step_features(M_HAND, ranges, angles, 0.1, boxes, deflation_px=0.0, num_points=4)
    assert feats.shape == (2, 8 + len(SUMMARY_FEATURES))
    summary = dict(zip(SUMMARY_FEATURES, feats[0, 8:], strict=True))
    assert summary["valid"] == 1.0 and summary["log_count"] == pytest.approx(math.log(3.0))
    assert summary["pitch_rad"] == pytest.approx(0.1)
    assert not feats[1].any()  # the empty box
