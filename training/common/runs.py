"""Run folders for the perception trainings: configuration, logs, resumable state, checkpoint.

``runs/<name>-<seed>/`` holds:

=====================  ==============================================================================
file                   content
=====================  ==============================================================================
``config.json``        every option of the run, the dataset's ``meta.json`` summary, the command line,
                       torch's version and thread count, the simulator fingerprint
``log.jsonl``          one JSON object per epoch (stage, epoch, mean losses, learning rate, seconds,
                       validation metrics)
``state.pt``           the resumable state after the last finished epoch: weights, optimiser state,
                       the index of the next epoch and the logs so far (``torch.load(weights_only=True)``)
``model.pt``           the self-contained checkpoint (:mod:`policies.perception.checkpoint`), written
                       when the run finishes
``tb/``                TensorBoard scalars, with ``--tensorboard`` (needs the ``tensorboard`` package)
=====================  ==============================================================================

Determinism: each epoch seeds its own generators from ``(seed, epoch index)``
(:func:`epoch_seed`), so a run resumed from ``state.pt`` at an epoch boundary continues exactly
as an uninterrupted one, and the same seed on the same thread count gives the same weights.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from lidar_pitch_device import validate as v


def epoch_seed(seed: int, epoch_index: int) -> int:
    """A 63-bit seed for epoch ``epoch_index`` of a run seeded ``seed`` (SplitMix-style hash)."""
    x = (seed * 0x9E3779B97F4A7C15 + epoch_index * 0xBF58476D1CE4E5B9 + 0x94D049BB133111EB) % (1 << 64)
    x ^= x >> 31
    x = (x * 0xBF58476D1CE4E5B9) % (1 << 64)
    x ^= x >> 27
    return x % (1 << 63)


def set_threads(threads: int) -> None:
    """Fix torch's intra-op threads (results are bit-identical only at the same count)."""
    v.require(isinstance(threads, int) and threads >= 1, "threads", f"must be a positive integer, got {threads!r}")
    torch.set_num_threads(threads)


@dataclass(frozen=True)
class RunFolder:
    """Paths of one run (module docstring).

    :param path: ``runs/<name>-<seed>``.
    """

    path: Path

    @property
    def config_path(self) -> Path:
        return self.path / "config.json"

    @property
    def log_path(self) -> Path:
        return self.path / "log.jsonl"

    @property
    def state_path(self) -> Path:
        return self.path / "state.pt"

    @property
    def model_path(self) -> Path:
        return self.path / "model.pt"

    def read_config(self) -> dict[str, Any]:
        """The saved ``config.json``."""
        return json.loads(self.config_path.read_text())


def environment_info() -> dict[str, Any]:
    """Versions and the thread count, recorded with each run."""
    return {
        "python": platform.python_version(),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "platform": platform.platform(),
        "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
    }


def prepare_run(root: str | Path, name: str, seed: int, config: dict[str, Any], resume: bool) -> RunFolder:
    """Make (or, with ``resume``, reopen) ``root/<name>-<seed>`` and write its ``config.json``.

    A fresh run refuses a folder that already holds a ``state.pt`` (pass ``resume`` or another
    name); a resumed one must have the same configuration (the ``run`` entries may differ).
    """
    run = RunFolder(Path(root) / f"{name}-{seed}")
    if resume:
        v.require(run.state_path.exists(), "resume", f"{run.state_path} does not exist: nothing to resume")
        saved = run.read_config()
        v.require(
            saved.get("options") == config.get("options"),
            "resume",
            f"the options differ from those saved in {run.config_path}; start a new run instead",
        )
        return run
    v.require(
        not run.state_path.exists(),
        "name",
        f"{run.path} already holds a run; pass --resume to continue it, or remove the folder",
    )
    run.path.mkdir(parents=True, exist_ok=True)
    run.log_path.unlink(missing_ok=True)
    _write_json(run.config_path, config)
    return run


def _write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def append_log(run: RunFolder, record: dict[str, Any]) -> None:
    """Append one JSON line to ``log.jsonl``."""
    with run.log_path.open("a") as f:
        f.write(json.dumps(record) + "\n")


def read_log(run: RunFolder) -> list[dict[str, Any]]:
    """The records of ``log.jsonl`` (empty without one)."""
    if not run.log_path.exists():
        return []
    return [json.loads(line) for line in run.log_path.read_text().splitlines() if line.strip()]


def save_state(run: RunFolder, state: dict[str, Any]) -> None:
    """Write ``state.pt`` atomically (tensors, numbers, strings, lists and dicts only)."""
    tmp = run.state_path.with_name(".state.pt.tmp")
    torch.save(state, tmp)
    os.replace(tmp, run.state_path)


def load_state(run: RunFolder) -> dict[str, Any]:
    """Read ``state.pt`` with ``weights_only=True``."""
    return torch.load(run.state_path, map_location="cpu", weights_only=True)


def truncate_log(run: RunFolder, epochs_done: int) -> None:
    """Keep the first ``epochs_done`` records of ``log.jsonl`` (a resumed run rewrites the rest)."""
    records = read_log(run)[:epochs_done]
    tmp = run.log_path.with_name(".log.jsonl.tmp")
    tmp.write_text("".join(json.dumps(r) + "\n" for r in records))
    os.replace(tmp, run.log_path)


class ScalarWriter:
    """TensorBoard scalars if asked for and installed; otherwise nothing.

    :param run: the run folder (scalars go to ``tb/``).
    :param enabled: ``--tensorboard``.
    """

    def __init__(self, run: RunFolder, enabled: bool) -> None:
        self._writer = None
        if enabled:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:  # pragma: no cover - depends on the installation
                print("tensorboard is not installed: logging to log.jsonl only", file=sys.stderr)
            else:
                self._writer = SummaryWriter(str(run.path / "tb"))

    def add(self, record: dict[str, Any], step: int) -> None:
        """Every number of a log record, under its key."""
        if self._writer is None:
            return
        for key, value in _flatten(record).items():
            self._writer.add_scalar(key, value, step)
        self._writer.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, float]:
    out: dict[str, float] = {}
    for k, val in d.items():
        key = f"{prefix}{k}"
        if isinstance(val, dict):
            out.update(_flatten(val, key + "/"))
        elif isinstance(val, (int, float)) and not isinstance(val, bool):
            out[key] = float(val)
    return out


def add_run_arguments(parser, defaults: Any, kind: str, loss_help: str, losses: tuple[str, ...]) -> None:
    """The options every perception training shares (data, run folder, seed, loss), first."""
    parser.add_argument("--data", default=defaults.data, help="dataset folder (python train.py dataset)")
    parser.add_argument("--runs", default=defaults.runs, help="folder of run folders")
    parser.add_argument("--name", default=None, help=f"run name (default {kind}-<loss>)")
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--loss", choices=losses, default=defaults.loss, help=loss_help)


def add_run_control_arguments(parser, defaults: Any) -> None:
    """The options every perception training shares (threads, logs, export, progress, resume), last."""
    parser.add_argument("--threads", type=int, default=defaults.threads)
    parser.add_argument("--tensorboard", action="store_true")
    parser.add_argument("--export", default=None, help="copy the final checkpoint to this path")
    parser.add_argument("--no-progress", action="store_false", dest="progress")
    parser.add_argument("--resume", action="store_true", help="continue runs/<name>-<seed> from its state.pt")
    parser.add_argument("--stop-after", type=int, default=None, metavar="N",
                        help="stop after N epochs of this call (continue later with --resume)")


def options_from_namespace(cls: type, args: Any, command: str) -> Any:
    """A training's options dataclass ``cls`` from parsed arguments (the attributes it has).

    A value or combination the options reject stops the command with a one-line error naming
    it (``train.py <command>: error: ...``) before any data is read or any folder is made.
    """
    fields = {f.name for f in dataclasses.fields(cls)}
    try:
        return cls(**{k: val for k, val in vars(args).items() if k in fields})
    except ValueError as err:
        raise SystemExit(f"train.py {command}: error: {err}") from None

