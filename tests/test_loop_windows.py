"""SDSN windows from the cascade's closed loop (training.loop_windows): the exact input the SDSN
classified, labelled as the in-loop study scores it, resumable, and trainable by train.py sdsn."""

from __future__ import annotations

import json

import numpy as np
import pytest

from training.loop_windows import collect, load_windows

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def windows(tmp_path_factory):
    out = tmp_path_factory.mktemp("loop") / "w"
    collect(out, "models/detector.pt", "models/sdsn.pt", ("paper-3ms",), (100,), (101,), episode_s=3.0,
            progress=False)
    return out


def test_the_windows_are_the_sdsns_own_input_and_labelled_by_the_truth(windows):
    from policies.perception import load_sdsn

    sdsn = load_sdsn()
    for split in ("train", "val"):
        w = load_windows(windows, split)
        assert len(w["sequences"]) > 10
        assert w["sequences"].shape[1:] == (sdsn.config.sequence_steps, sdsn.config.feature_dim)
        pred = sdsn.predict(w["sequences"])  # the recorded windows give back the classes the cascade acted on
        np.testing.assert_array_equal(pred.speed_class, w["predicted_speed_class"])
        np.testing.assert_array_equal(pred.distance_class, w["predicted_distance_class"])
        assert set(np.unique(w["speed_class"]).tolist()) == {2}  # paper-3ms: a 3 m/s walker, class 2-4 m/s
    meta = json.loads((windows / "meta.json").read_text())
    assert meta["kind"] == "loop-windows" and meta["complete"] and meta["seeds"] == {"train": [100], "val": [101]}


def test_a_rerun_resumes_from_the_saved_episodes_and_refuses_other_weights(windows, tmp_path, monkeypatch):
    import training.loop_windows as lw

    before = load_windows(windows, "train")
    monkeypatch.setattr(lw, "episode_windows", lambda job: pytest.fail("an episode was run again"))
    collect(windows, "models/detector.pt", "models/sdsn.pt", ("paper-3ms",), (100,), (101,), episode_s=3.0,
            progress=False)
    np.testing.assert_array_equal(load_windows(windows, "train")["sequences"], before["sequences"])
    other = tmp_path / "other.pt"
    other.write_bytes(open("models/sdsn.pt", "rb").read() + b"\0")
    with pytest.raises(ValueError, match="other weights"):
        collect(windows, "models/detector.pt", other, ("paper-3ms",), (100,), (101,), progress=False)
    with pytest.raises(ValueError, match="share a seed"):
        collect(tmp_path / "x", "models/detector.pt", "models/sdsn.pt", ("paper-3ms",), (100,), (100,))


def test_train_py_sdsn_fine_tunes_on_loop_windows(windows, tmp_path):
    from policies.perception.checkpoint import load_sdsn_checkpoint
    from training.sdsn import SdsnOptions, train

    run = train(SdsnOptions(data=str(windows), init="models/sdsn.pt", epochs=1, runs=str(tmp_path), progress=False,
                            tensorboard=False))
    ckpt = load_sdsn_checkpoint(run.model_path)
    assert ckpt.meta["train_windows"] == len(load_windows(windows, "train")["sequences"])
    # --also-data joins another folder's splits (here the same windows again: twice as many)
    run = train(SdsnOptions(data=str(windows), also_data=(str(windows),), init="models/sdsn.pt", epochs=1,
                            runs=str(tmp_path), name="twice", progress=False))
    assert load_sdsn_checkpoint(run.model_path).meta["train_windows"] == 2 * ckpt.meta["train_windows"]
