"""The shipped perception weights (``<repo>/models/``) behind ready-to-use objects.

::

    from policies.perception import load_detector, load_sdsn

    detector = load_detector()             # models/detector.pt (focal BCE)
    boxes = detector.detect(obs["image"])  # float32 (K, 5): x1, y1, x2, y2, score (pixels)
    sdsn = load_sdsn()                     # models/sdsn.pt (FCE)

Every file is read with ``torch.load(weights_only=True)`` (no pickled code); see
``models/README.md`` for the commands and seeds that made them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lidar_pitch_device import validate as v
from policies.perception.checkpoint import DetectorCheckpoint, load_detector_checkpoint, load_sdsn_checkpoint
from policies.perception.detect import Detector
from policies.perception.sdsn import (
    SDSN,
    AccumulationLayer,
    SdsnConfig,
    SdsnPrediction,
    box_step_features,
    with_box_features,
)

#: ``<repo>/models``, resolved from this package's location (``<repo>/policies/perception``).
MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
DEFAULT_DETECTOR = MODELS_DIR / "detector.pt"
DEFAULT_SDSN = MODELS_DIR / "sdsn.pt"


def _existing(path: str | Path | None, default: Path) -> Path:
    p = Path(path) if path is not None else default
    v.require(p.is_file(), "path", f"{p} does not exist (train it: see models/README.md)")
    return p


def detector_from_checkpoint(ckpt: DetectorCheckpoint, **detector_kwargs: Any) -> Detector:
    """A :class:`Detector` at the checkpoint's chosen ``meta["inference_size_px"]`` and
    ``meta["inference_flip"]`` (:mod:`training.detector_size`); an ``input_size_px``
    or ``flip`` passed overrides that one setting only. Without a chosen setting: the training
    square, unmirrored."""
    size = ckpt.meta.get("inference_size_px")
    detector_kwargs.setdefault("input_size_px", tuple(size) if size is not None else None)
    detector_kwargs.setdefault("flip", bool(ckpt.meta.get("inference_flip", False)))
    return Detector(ckpt.model, **detector_kwargs)


def load_detector(path: str | Path | None = None, **detector_kwargs: Any) -> Detector:
    """The trained YOLOv3-tiny as a :class:`~policies.perception.detect.Detector`.

    ``detect(image)`` takes the env's camera frame (``uint8 (H, W, 3)``) and returns
    ``float32 (K, 5)`` rows ``[x1, y1, x2, y2, score]`` in that image's pixels.

    :param path: a checkpoint of ``python train.py detector``; ``None``: ``models/detector.pt``.
    :param detector_kwargs: passed to :class:`Detector` (``score_threshold``, ``nms_iou``,
        ``input_size_px``...); the input size defaults to the checkpoint's chosen
        ``inference_size_px`` (:mod:`training.detector_size`).
    """
    source = _existing(path, DEFAULT_DETECTOR)
    detector = detector_from_checkpoint(load_detector_checkpoint(source), **detector_kwargs)
    detector.source_path = source  # the weights it came from (Policy.weight_files)
    return detector


@dataclass
class SdsnPredictor:
    """A trained SDSN with the box-selected layer's settings it was trained with.

    :param model: the network (eval mode).
    :param deflation_px: ``u_d`` of the box-selected layer (Eq. 6) used for its training data.
    :param meta: the checkpoint's metadata (loss, seed, dataset, validation accuracies...).
    """

    model: SDSN
    deflation_px: float
    meta: dict[str, Any]

    @property
    def config(self) -> SdsnConfig:
        """Classes, ``K``, ``t`` and layer sizes."""
        return self.model.config

    def step_features(
        self, matrix: np.ndarray, ranges_m: np.ndarray, angles_rad: np.ndarray, pitch_rad: float, boxes: np.ndarray
    ) -> np.ndarray:
        """The box-selected layer and step encoding, ``float32 (B, F)``, one row per box.

        :param matrix: the lidar-to-pixel ``M`` (``env.unwrapped.lidar_to_pixel``).
        :param ranges_m: the scan's ranges (m; ``inf`` or ``nan`` for no return).
        :param angles_rad: the beams' scan angles (``env.unwrapped.lidar.beam_angles_rad``).
        :param pitch_rad: the scan's pitch (``obs["pitch"][1] · π/2``).
        :param boxes: ``(B, 4+)`` detector boxes in image pixels.
        """
        b = np.asarray(boxes, dtype=np.float64)
        b = b.reshape(0, 4) if b.size == 0 else b[:, :4]
        feats = box_step_features(matrix, ranges_m, angles_rad, pitch_rad, b, self.deflation_px,
                                  self.config.num_points)
        return with_box_features(feats, b, self.config)

    def accumulator(self) -> AccumulationLayer:
        """A fresh ACL layer for one target (``t`` steps of ``F`` features)."""
        return AccumulationLayer(self.config.sequence_steps, self.config.feature_dim)

    def predict(self, sequences: np.ndarray) -> SdsnPrediction:
        """Distance and speed classes of ``(t, F)`` or ``(B, t, F)`` feature sequences."""
        return self.model.predict(sequences)

    def distance_bounds(self, k: int) -> tuple[float, float]:
        """``(lower, upper)`` bounds (m) of distance class ``k``."""
        return self.config.distance_classes.bounds(k)

    def speed_bounds(self, k: int) -> tuple[float, float]:
        """``(lower, upper)`` bounds (m/s) of speed class ``k``."""
        return self.config.speed_classes.bounds(k)


def load_sdsn(path: str | Path | None = None) -> SdsnPredictor:
    """The trained SDSN and its box-selected layer's settings.

    :param path: a checkpoint of ``python train.py sdsn``; ``None``: ``models/sdsn.pt``.
    """
    source = _existing(path, DEFAULT_SDSN)
    ckpt = load_sdsn_checkpoint(source)
    sdsn = SdsnPredictor(model=ckpt.model, deflation_px=float(ckpt.meta.get("deflation_px", 0.0)), meta=ckpt.meta)
    sdsn.source_path = source  # the weights it came from (Policy.weight_files)
    return sdsn
