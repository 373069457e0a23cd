"""evaluate.py perception-weights: the in-loop comparison of new against old weights resumes from its
episode log, reruns only what changed weights invalidate, and pairs the seeds both sets ran."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import experiments.perception_weights as pw


def _fake_episode(calls: list):
    def loop_episode(job):
        name, _, _, scenario, seed, _ = job
        calls.append((name, scenario, seed))
        q = float(seed) + (1.0 if name == "new" else 0.0)
        return {"weights": name, "scenario": scenario, "seed": seed, "reward": 0.0,
                "scores": {"scan_quality": q, "tap": 0.5, "integrity": 0.5, "density": 1.0},
                "q": q, "q_tid": 0.25, "tap_density": 0.5, "rows": np.array([[0, 0, 1, 1, 2, 2, 2]], np.int64),
                "unmatched": 0, "expected": 1, "covered": 1}
    return loop_episode


def _weights(root: Path) -> dict[str, tuple[Path, Path]]:
    out = {}
    for name in ("new", "old"):
        (root / name).mkdir(exist_ok=True)
        for f in ("detector.pt", "sdsn.pt"):
            (root / name / f).write_bytes(name.encode())
        out[name] = (root / name / "detector.pt", root / name / "sdsn.pt")
    return out


def test_loop_part_resumes_and_reruns_only_the_changed_weights(tmp_path: Path, monkeypatch) -> None:
    calls: list = []
    monkeypatch.setattr(pw, "loop_episode", _fake_episode(calls))
    weights = _weights(tmp_path)
    s = pw.loop_part(weights, ["paper-3ms"], [1, 2], None, tmp_path)
    assert sorted(calls) == [("new", "paper-3ms", 1), ("new", "paper-3ms", 2), ("old", "paper-3ms", 1),
                             ("old", "paper-3ms", 2)]
    d = s["paired"]["new"]["paper-3ms"]["q"]
    assert d["mean_diff"] == pytest.approx(1.0) and d["wins"] == 2 and s["seeds"] == [1, 2]
    calls.clear()
    pw.loop_part(weights, ["paper-3ms"], [1, 2], None, tmp_path)
    assert calls == []  # all in loop.jsonl
    weights["new"][0].write_bytes(b"retrained")
    pw.loop_part(weights, ["paper-3ms"], [1, 2, 3], None, tmp_path)
    assert sorted(calls) == [("new", "paper-3ms", 1), ("new", "paper-3ms", 2), ("new", "paper-3ms", 3),
                             ("old", "paper-3ms", 3)]
    assert "In the loop" in pw.report_md({"weights": {"new": "a", "old": "b"}, "loop": s})


def test_bad_parts_stop_with_one_line(tmp_path: Path) -> None:
    import argparse

    p = argparse.ArgumentParser()
    pw.add_arguments(p)
    with pytest.raises(ValueError, match="--parts: unknown nonsense"):
        pw.run(p.parse_args(["--new", str(tmp_path), "--parts", "sdsn,nonsense"]))


def test_error_breakdown_sorts_misses_and_false_positives() -> None:
    """Recall split by the edge, and each unmatched detection as badly placed, duplicate or background."""
    from tests.test_perception_deployment import _split

    inner, edge = [100.0, 50.0, 140.0, 150.0], [0.0, 60.0, 30.0, 160.0]
    split = _split([[inner, edge], [inner]], [0, 1])
    dets = [np.array([[*inner, 0.9], [101.0, 51.0, 141.0, 151.0, 0.8],  # a hit and its duplicate
                      [0.0, 60.0, 20.0, 100.0, 0.5],  # on the cut person, badly placed (IoU ~0.27)
                      [250.0, 10.0, 300.0, 60.0, 0.3]]),  # background, under the 0.4 threshold
            np.array([[*inner, 0.35]])]
    e = pw.error_breakdown(dets, split, thresholds=(0.25, 0.4))
    low, high = e["0.25"], e["0.4"]
    assert low["recall"] == {"truncated": 0.0, "not_truncated": 1.0}
    assert high["recall"] == {"truncated": 0.0, "not_truncated": 0.5}
    assert low["false_positives_per_frame"] == {"badly_placed": 0.5, "duplicate": 0.5, "background": 0.5}
    assert high["false_positives_per_frame"] == {"badly_placed": 0.5, "duplicate": 0.5, "background": 0.0}
