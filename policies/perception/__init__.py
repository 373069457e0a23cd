"""Runtime perception of the cascade (the paper's MTRS, §3): YOLOv3-tiny, the box-selected layer
and the SDSN, with the shipped weights. Training lives in :mod:`training` (never imported here).

- :mod:`~policies.perception.yolo`: the detector's architecture, anchors, and head decoding.
- :mod:`~policies.perception.detect`: letterbox, decoding, NMS and :class:`Detector`.
- :mod:`~policies.perception.boxes`: box helpers and the one IoU.
- :mod:`~policies.perception.boxsel`: the box-selected layer (``docs/models.md`` §7).
- :mod:`~policies.perception.sdsn`: step features, the ACL layer and the SDSN.
- :mod:`~policies.perception.checkpoint`: self-contained checkpoints (``weights_only=True``).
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
from policies.perception.yolo import YoloConfig, YoloV3Tiny, kmeans_anchors, person_anchors

__all__ = [
    "SDSN",
    "AccumulationLayer",
    "ClassEdges",
    "Detector",
    "DetectorCheckpoint",
    "Letterbox",
    "SdsnCheckpoint",
    "SdsnConfig",
    "SdsnPrediction",
    "SdsnPredictor",
    "YoloConfig",
    "YoloV3Tiny",
    "batched_nms",
    "box_select",
    "box_select_mask",
    "box_step_features",
    "combine_targets",
    "decode",
    "encode_step",
    "input_shape",
    "kmeans_anchors",
    "letterbox",
    "load_detector",
    "load_detector_checkpoint",
    "load_sdsn",
    "load_sdsn_checkpoint",
    "nms",
    "person_anchors",
    "project_scan",
    "projection_matrix",
    "save_detector",
    "save_sdsn",
]
