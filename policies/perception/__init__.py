"""The MTRS perception cascade (paper §3): YOLOv3-tiny, the box-selected layer and the SDSN.

- :mod:`~policies.perception.yolo`: the detector's architecture, anchors, freezing.
- :mod:`~policies.perception.yolo_loss`: target assignment and the detector loss (models.md §6).
- :mod:`~policies.perception.detect`: letterbox, decoding, NMS and :class:`Detector`.
- :mod:`~policies.perception.metrics`: VOC average precision.
- :mod:`~policies.perception.losses`: FBCE and FCE.
- :mod:`~policies.perception.boxsel`: the box-selected layer (models.md §7).
- :mod:`~policies.perception.sdsn`: step features, the ACL layer and the SDSN.
- :mod:`~policies.perception.train`: epoch loops for both networks.
- :mod:`~policies.perception.checkpoint`: self-contained checkpoints (``weights_only=True``).
- :mod:`~policies.perception.bench`: latency and training-step timing
  (``python -m policies.perception.bench``).
- :mod:`~policies.perception.dataset`: datasets from the simulator (``python train.py dataset``).
- :mod:`~policies.perception.fit_detector`, :mod:`~policies.perception.fit_sdsn`: resumable
  trainings in run folders (``python train.py detector``, ``python train.py sdsn``).
- :mod:`~policies.perception.inference_size`: the detector's input size and mirroring at
  inference, chosen on validation data (``python train.py detector-size``).
- :mod:`~policies.perception.runs`: run folders, logs and resumable state.
- :mod:`~policies.perception.pretrained`: :func:`load_detector` and :func:`load_sdsn`, the
  shipped weights in ``models/``.
"""

from policies.perception.boxsel import box_select, box_select_mask, project_scan, projection_matrix
from policies.perception.checkpoint import (
    DetectorCheckpoint,
    SdsnCheckpoint,
    load_detector_checkpoint,
    load_sdsn_checkpoint,
    save_detector,
    save_sdsn,
)
from policies.perception.detect import Detector, Letterbox, batched_nms, decode, input_shape, letterbox, nms
from policies.perception.losses import fce_loss, focal_bce, focal_bce_with_logits
from policies.perception.metrics import average_precision
from policies.perception.pretrained import SdsnPredictor, load_detector, load_sdsn
from policies.perception.sdsn import (
    SDSN,
    AccumulationLayer,
    ClassEdges,
    SdsnConfig,
    SdsnPrediction,
    box_step_features,
    combine_targets,
    encode_step,
)
from policies.perception.train import (
    DetectionDataset,
    DetectorTrainConfig,
    EpochLog,
    SdsnDataset,
    SdsnTrainConfig,
    StageConfig,
    paper_stages,
    train_detector,
    train_sdsn,
)
from policies.perception.yolo import YoloConfig, YoloV3Tiny, kmeans_anchors, person_anchors
from policies.perception.yolo_loss import YoloLossConfig, YoloLossTerms, build_targets, yolo_loss

__all__ = [
    "SDSN",
    "AccumulationLayer",
    "ClassEdges",
    "DetectionDataset",
    "Detector",
    "DetectorCheckpoint",
    "DetectorTrainConfig",
    "EpochLog",
    "Letterbox",
    "SdsnCheckpoint",
    "SdsnConfig",
    "SdsnDataset",
    "SdsnPrediction",
    "SdsnPredictor",
    "SdsnTrainConfig",
    "StageConfig",
    "YoloConfig",
    "YoloLossConfig",
    "YoloLossTerms",
    "YoloV3Tiny",
    "average_precision",
    "batched_nms",
    "box_select",
    "box_select_mask",
    "box_step_features",
    "build_targets",
    "combine_targets",
    "decode",
    "encode_step",
    "fce_loss",
    "focal_bce",
    "focal_bce_with_logits",
    "input_shape",
    "kmeans_anchors",
    "letterbox",
    "load_detector",
    "load_detector_checkpoint",
    "load_sdsn",
    "load_sdsn_checkpoint",
    "nms",
    "paper_stages",
    "person_anchors",
    "project_scan",
    "projection_matrix",
    "save_detector",
    "save_sdsn",
    "train_detector",
    "train_sdsn",
    "yolo_loss",
]
