"""The perception training commands (train.py detector, sdsn, detector-size): run folders, resume,
determinism, shared options, one-line errors before any work, the chosen inference setting."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

import lidar_pitch_env  # noqa: F401  (registers LidarPitch-v0)
import train as train_cli
from policies.perception import SDSN, YoloConfig, YoloV3Tiny, load_detector, save_detector
from policies.perception.checkpoint import load_detector_checkpoint, load_sdsn_checkpoint
from training.detector_size import choose

torch.set_num_threads(2)

DETECTOR_ARGS = ["--stage1-epochs", "1", "--stage2-epochs", "1", "--input-size", "64", "--width", "0.375",
                 "--batch-size", "2", "--anchors", "default", "--no-progress", "--threads", "2"]


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, weights_only=True)["state_dict"]


@pytest.mark.slow  # a dataset, then train.py runs
def test_train_detector_writes_run_folder_and_resumes(tiny_data: Path, tmp_path: Path, capsys) -> None:
    runs = tmp_path / "runs"
    common = ["detector", "--data", str(tiny_data), "--runs", str(runs), *DETECTOR_ARGS]
    train_cli.main([*common, "--name", "whole"])
    whole = runs / "whole-0"
    for f in ("config.json", "log.jsonl", "state.pt", "model.pt"):
        assert (whole / f).is_file(), f
    assert len((whole / "log.jsonl").read_text().splitlines()) == 2
    assert json.loads((whole / "config.json").read_text())["options"]["loss"] == "focal"
    # the same run in two pieces: stop after one epoch, then resume
    train_cli.main([*common, "--name", "pieces", "--stop-after", "1"])
    pieces = runs / "pieces-0"
    assert (pieces / "state.pt").is_file() and not (pieces / "model.pt").exists()
    train_cli.main([*common, "--name", "pieces", "--resume"])
    a, b = _weights(whole / "model.pt"), _weights(pieces / "model.pt")
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)
    assert len((pieces / "log.jsonl").read_text().splitlines()) == 2
    # bad input ends the command with one line on stderr and exit status 1 (experiments.cli.dispatch)
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:  # one line on stderr, exit status 1
        train_cli.main([*common, "--name", "whole"])
    message = str(exit_info.value.code)
    assert "already holds a run" in message and "\n" not in message


@pytest.mark.slow  # a dataset, then train.py runs
def test_train_sdsn_tiny_run_is_deterministic(tiny_data: Path, tmp_path: Path, tiny_dataset_config) -> None:
    runs = tmp_path / "runs"
    args = ["sdsn", "--data", str(tiny_data), "--runs", str(runs), "--epochs", "2", "--batch-size", "16",
            "--min-valid-steps", "1", "--sequence-steps", "5", "--no-progress", "--loss", "plain"]
    train_cli.main([*args, "--name", "a"])
    train_cli.main([*args, "--name", "b"])
    ckpt = load_sdsn_checkpoint(runs / "a-0" / "model.pt")
    assert isinstance(ckpt.model, SDSN)
    assert ckpt.meta["loss"] == "plain" and ckpt.meta["deflation_px"] == tiny_dataset_config.deflation_px
    assert ckpt.config.sequence_steps == 5
    assert len((runs / "a-0" / "log.jsonl").read_text().splitlines()) == 2
    a, b = _weights(runs / "a-0" / "model.pt"), _weights(runs / "b-0" / "model.pt")
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)


@pytest.mark.parametrize("kind", ["detector", "sdsn"])
def test_training_clis_share_the_run_options(kind):
    """Both trainings take the same run-folder, seed, thread, export and resume options."""
    import argparse

    from training import detector as fit_detector
    from training import sdsn as fit_sdsn

    module = fit_detector if kind == "detector" else fit_sdsn
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    args = parser.parse_args(["--data", "d", "--runs", "r", "--seed", "3", "--threads", "1", "--export", "x.pt",
                              "--no-progress", "--resume", "--stop-after", "2", "--loss", "plain"])
    opts = module.options_from_args(args)
    assert (opts.data, opts.runs, opts.seed, opts.threads, opts.export, opts.progress, opts.loss) == (
        "d", "r", 3, 1, "x.pt", False, "plain")
    assert args.resume and args.stop_after == 2 and args.name is None
    with pytest.raises(SystemExit):
        parser.parse_args(["--loss", "nonsense"])


def test_training_clis_reject_bad_options_before_any_work(tmp_path: Path) -> None:
    """A bad option combination stops with a one-line error naming it, and writes no run folder."""
    runs = tmp_path / "runs"
    with pytest.raises(SystemExit, match="box_track: needs box_features"):
        train_cli.main(["sdsn", "--data", str(tmp_path), "--runs", str(runs), "--no-box-features", "--no-progress"])
    with pytest.raises(SystemExit, match="zoom: must lie in"):
        train_cli.main(["detector", "--data", str(tmp_path), "--runs", str(runs), "--zoom", "1.5", "--no-progress"])
    assert not runs.exists()


@pytest.mark.slow  # a dataset, then train.py runs
def test_detector_size_records_the_chosen_setting_and_load_detector_uses_it(tiny_data: Path, tmp_path: Path) -> None:
    """``train.py detector-size`` measures every candidate on a validation split, writes the best
    into the checkpoints' meta (weights untouched), and :func:`load_detector` then runs at it."""
    torch.manual_seed(0)
    paths = []
    for name in ("a.pt", "b.pt"):
        model = YoloV3Tiny(YoloConfig(input_size_px=64, width=0.25))
        paths.append(save_detector(tmp_path / name, model, meta={"kind": "detector"}))
    before = _weights(paths[0])
    paths[0].chmod(0o644)
    assert load_detector(paths[0]).input_size_px == (64, 64) and not load_detector(paths[0]).flip
    args = ["detector-size", *map(str, paths), "--data", str(tiny_data), "--split", "val", "--widths", "64", "128",
            "--latency-frames", "2", "--no-progress", "--max-latency-ms", "1000"]
    train_cli.main(args)
    for p in paths:
        meta = load_detector_checkpoint(p).meta
        rows = meta["inference_size_selection"]["rows"]
        # widths 64 and 128 of a 320×240 frame: 64×64 (48 rounded up) and the rectangle 128×96
        assert [(r["size_px"], r["flip"]) for r in rows] == [([64, 64], False), ([64, 64], True),
                                                            ([128, 96], False), ([128, 96], True)]
        best = choose(rows, 1000.0)
        assert meta["inference_size_px"] == best["size_px"] and meta["inference_flip"] == best["flip"]
        assert meta["kind"] == "detector"
        det = load_detector(p)
        assert det.input_size_px == tuple(meta["inference_size_px"]) and det.flip == meta["inference_flip"]
        assert load_detector(p, input_size_px=128, flip=False).input_size_px == (128, 128)  # the caller decides
    after = _weights(paths[0])
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert paths[0].stat().st_mode & 0o777 == 0o644  # the rewrite keeps the file's permissions
    with pytest.raises(SystemExit, match="does not exist"):
        train_cli.main(["detector-size", str(tmp_path / "missing.pt"), "--data", str(tiny_data)])
    with pytest.raises(SystemExit, match="no setting runs under"):
        train_cli.main([*args[:-2], "--max-latency-ms", "0.001", "--dry-run"])


@pytest.mark.parametrize("program", ["train", "evaluate"])
def test_every_command_builds_its_options(program: str) -> None:
    """Each train.py / evaluate.py command's options build into one parser (two options of one name, as a
    merge once left ``--workers`` twice in ``evaluate.py perception``, stop argparse before ``--help``)."""
    import argparse
    import importlib

    commands = importlib.import_module(program).COMMANDS
    for name, (module, _) in commands.items():
        parser = argparse.ArgumentParser(prog=f"{program}.py {name}")
        importlib.import_module(module).add_arguments(parser)
        assert parser.format_help().startswith("usage:"), name
