"""The detector's input-size selection (training.detector_size): the frame-aspect rectangle and the choice
under a latency budget."""

from __future__ import annotations

import pytest

from training.detector_size import choose, rect_size


def test_rect_size_keeps_the_frame_aspect() -> None:
    assert rect_size(320, (240, 320)) == (320, 256)  # 240 rounded up to 256
    assert rect_size(384, (240, 320)) == (384, 288)  # exactly 4:3
    assert rect_size(416, (240, 320)) == (416, 320)  # 312 -> 320


def test_choose_inference_setting_under_the_latency_budget() -> None:
    rows = [
        {"size_px": [320, 256], "flip": False, "ap50": {"a": 0.90, "b": 0.88}, "latency_ms": {"a": 9.0, "b": 9.5}},
        {"size_px": [384, 288], "flip": False, "ap50": {"a": 0.93, "b": 0.92}, "latency_ms": {"a": 12.0, "b": 11.0}},
        {"size_px": [384, 288], "flip": True, "ap50": {"a": 0.94, "b": 0.93}, "latency_ms": {"a": 19.0, "b": 26.0}},
        {"size_px": [448, 352], "flip": False, "ap50": {"a": 0.95, "b": 0.90}, "latency_ms": {"a": 16.0, "b": 16.0}},
    ]
    # the flipped row is the best but one detector runs it over 25 ms; 448 and 384 tie on mean AP
    # (0.925): the faster one wins
    assert choose(rows, 25.0, tolerance=0.0)["size_px"] == [384, 288] and not choose(rows, 25.0, 0.0)["flip"]
    assert choose(rows, 30.0, tolerance=0.0)["flip"]
    # within a tolerance of the best the fastest is taken: 384 (0.925) is within 0.011 of the flip (0.935)
    assert not choose(rows, 30.0, tolerance=0.011)["flip"]
    assert choose(rows, 30.0, tolerance=0.05)["size_px"] == [320, 256]  # 0.89 is within 0.05 of 0.935
    with pytest.raises(ValueError, match="no setting"):
        choose(rows, 5.0)
