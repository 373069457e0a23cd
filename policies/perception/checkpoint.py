"""Self-contained checkpoints: weights plus the architecture as plain data, loaded with
``torch.load(weights_only=True)`` (no pickled objects).

A checkpoint is a dict ``{"format", "version", "config", "state_dict", "meta"}``; ``config``
and ``meta`` hold only JSON-able values (checked on save), and the state dict carries every
buffer the model needs, the SDSN's feature normalisation included.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from lidar_pitch_device import validate as v
from policies.perception.sdsn import SDSN, SdsnConfig
from policies.perception.yolo import YoloConfig, YoloV3Tiny

DETECTOR_FORMAT = "lidar-pitch/yolov3-tiny"
SDSN_FORMAT = "lidar-pitch/sdsn"
VERSION = 1


@dataclass(frozen=True)
class DetectorCheckpoint:
    """A loaded detector: the model (eval mode), its architecture and the saved ``meta``."""

    model: YoloV3Tiny
    config: YoloConfig
    meta: dict[str, Any]


@dataclass(frozen=True)
class SdsnCheckpoint:
    """A loaded SDSN: the model (eval mode), its configuration and the saved ``meta``."""

    model: SDSN
    config: SdsnConfig
    meta: dict[str, Any]


def _json_roundtrip(value: dict[str, Any], field: str) -> dict[str, Any]:
    try:
        return json.loads(json.dumps(value))
    except (TypeError, ValueError) as err:
        raise ValueError(f"{field}: must be JSON-able ({err})") from err


def _save(
    path: str | Path, fmt: str, config: dict[str, Any], model: torch.nn.Module, meta: dict[str, Any] | None
) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": fmt,
        "version": VERSION,
        "config": _json_roundtrip(config, "config"),
        "state_dict": {k: t.detach().cpu().clone() for k, t in model.state_dict().items()},
        "meta": _json_roundtrip(meta or {}, "meta"),
    }
    torch.save(payload, path)
    return path


def _load(path: str | Path, fmt: str) -> dict[str, Any]:
    payload = torch.load(Path(path), map_location="cpu", weights_only=True)
    v.require(isinstance(payload, dict) and payload.get("format") == fmt, "path", f"{path} is not a {fmt} checkpoint")
    v.require(
        payload.get("version") == VERSION,
        "path",
        f"{path}: checkpoint version {payload.get('version')!r}, expected {VERSION}",
    )
    return payload


def save_detector(
    path: str | Path, model: YoloV3Tiny, config: YoloConfig | None = None, meta: dict[str, Any] | None = None
) -> Path:
    """Save a detector's weights and architecture (and JSON-able ``meta``: run, metrics, seed...).

    :param path: the file to write (folders are made).
    :param model: the detector; its BN must not be fused (a fused model has another layout).
    :param config: its architecture; ``None`` takes ``model.config``.
    :param meta: JSON-able extras.
    """
    config = config if config is not None else model.config
    v.require(config == model.config, "config", "differs from the model's own config")
    v.require(not model.is_fused, "model", "has fused BN layers: save the unfused model")
    return _save(path, DETECTOR_FORMAT, config.to_dict(), model, meta)


def load_detector_checkpoint(path: str | Path) -> DetectorCheckpoint:
    """Load :func:`save_detector`'s file with ``weights_only=True``; the model is in eval mode."""
    payload = _load(path, DETECTOR_FORMAT)
    config = YoloConfig.from_dict(payload["config"])
    model = YoloV3Tiny(config)
    model.load_state_dict(payload["state_dict"])
    return DetectorCheckpoint(model=model.eval(), config=config, meta=payload["meta"])


def save_sdsn(path: str | Path, model: SDSN, meta: dict[str, Any] | None = None) -> Path:
    """Save an SDSN's weights, feature normalisation and configuration (class edges included)."""
    return _save(path, SDSN_FORMAT, model.config.to_dict(), model, meta)


def load_sdsn_checkpoint(path: str | Path) -> SdsnCheckpoint:
    """Load :func:`save_sdsn`'s file with ``weights_only=True``; the model is in eval mode."""
    payload = _load(path, SDSN_FORMAT)
    config = SdsnConfig.from_dict(payload["config"])
    model = SDSN(config)
    model.load_state_dict(payload["state_dict"])
    return SdsnCheckpoint(model=model.eval(), config=config, meta=payload["meta"])


def export_checkpoint(src: str | Path, dst: str | Path, dtype: str = "float32") -> Path:
    """Copy a checkpoint, its floating-point tensors stored as ``dtype`` (``float16`` halves the file).

    Loading casts them back into the model's ``float32`` parameters (``load_state_dict`` copies
    with a cast); ``meta["weights_dtype"]`` records what was stored.
    """
    v.one_of(dtype, ("float32", "float16"), "dtype")
    payload = torch.load(Path(src), map_location="cpu", weights_only=True)
    v.require(isinstance(payload, dict) and "state_dict" in payload, "src", f"{src} is not a checkpoint")
    target = getattr(torch, dtype)
    payload["state_dict"] = {
        k: (t.to(target) if t.is_floating_point() else t) for k, t in payload["state_dict"].items()
    }
    payload["meta"] = {**payload.get("meta", {}), "weights_dtype": dtype}
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    torch.save(payload, dst)
    return dst


def update_meta(path: str | Path, updates: dict[str, Any]) -> Path:
    """Merge JSON-able ``updates`` into a checkpoint's ``meta``, leaving its weights as they are.

    The file is read with ``weights_only=True`` and replaced atomically (a crash leaves the old
    file whole).
    """
    path = Path(path)
    payload = torch.load(path, map_location="cpu", weights_only=True)
    v.require(isinstance(payload, dict) and "state_dict" in payload, "path", f"{path} is not a checkpoint")
    payload["meta"] = _json_roundtrip({**payload.get("meta", {}), **updates}, "meta")
    mode = path.stat().st_mode & 0o777
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    os.close(fd)
    try:
        torch.save(payload, tmp)
        os.chmod(tmp, mode)  # mkstemp makes the file private: keep the original's permissions
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
