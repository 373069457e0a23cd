"""YOLOv3-tiny (paper §3.1), our own torch code following darknet's ``yolov3-tiny.cfg``.

The layer list, index for index as in darknet (``C`` classes, ``A = 3`` anchors a head,
filters shown at width multiplier 1):

====  ==========  =======  ===========  ============================================
 #    layer       filters  size/stride  notes
====  ==========  =======  ===========  ============================================
 0    conv        16       3/1          every conv but the two outputs: BN + LeakyReLU 0.1
 1    maxpool              2/2
 2    conv        32       3/1
 3    maxpool              2/2
 4    conv        64       3/1
 5    maxpool              2/2
 6    conv        128      3/1
 7    maxpool              2/2
 8    conv        256      3/1          stage-5 features, routed to head 2
 9    maxpool              2/2
 10   conv        512      3/1
 11   maxpool              2/1          padded right and bottom: size kept (stride 32)
 12   conv        1024     3/1
 13   conv        256      1/1
 14   conv        512      3/1
 15   conv        A(5+C)   1/1          output 1, linear (no BN), stride 32
 16   yolo                              anchors 3, 4, 5
 17   route                             layer 13
 18   conv        128      1/1
 19   upsample             ×2
 20   route                             layers 19, 8 (concatenated)
 21   conv        256      3/1
 22   conv        A(5+C)   1/1          output 2, linear (no BN), stride 16
 23   yolo                              anchors 0, 1, 2
====  ==========  =======  ===========  ============================================

The network's output is the two heads' raw maps ``(B, A(5+C), S/32, S/32)`` and
``(B, A(5+C), S/16, S/16)``; channel ``a(5+C) + k`` holds, for anchor ``a`` of the head,
``k = 0..3``: ``t_x, t_y, t_w, t_h``, ``k = 4``: the objectness logit, then the ``C`` class
logits. Boxes decode as ``b_x = (σ(t_x) + c_x) s``, ``b_w = p_w e^{t_w}`` (anchor ``p_w``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from lidar_pitch_device import validate as v
from policies.perception.boxes import cxcywh_to_xyxy

#: Anchors per head (darknet ``num=6`` split over two heads).
ANCHORS_PER_HEAD = 3

#: Anchor indices of the coarse (stride 32) head and the fine (stride 16) head.
ANCHOR_MASKS: tuple[tuple[int, int, int], tuple[int, int, int]] = ((3, 4, 5), (0, 1, 2))

#: Output strides of the two heads, in the order the network returns them.
HEAD_STRIDES: tuple[int, int] = (32, 16)

#: Default person anchors as fractions of the (square, letterboxed) network input side.
#: Derived for the project's camera (320×240 px, 70° horizontal field: focal length
#: ``160 / tan 35° ≈ 228.5 px``): a standing or walking person about 1.75 m tall and 0.7 m
#: wide (w/h ≈ 0.4) at 16, 10.5, 7, 4.7, 3.2 and 2.2 m is 24 … 183 px tall in the image
#: (heights in steps of 1.5×); letterboxing 320 px wide into the input side ``S`` divides by 320.
#: Recompute them from a data set with :func:`kmeans_anchors`.
DEFAULT_PERSON_ANCHORS_REL: tuple[tuple[float, float], ...] = (
    (10.0 / 320, 24.0 / 320),
    (14.5 / 320, 36.0 / 320),
    (21.5 / 320, 54.0 / 320),
    (32.5 / 320, 81.0 / 320),
    (49.0 / 320, 122.0 / 320),
    (73.0 / 320, 183.0 / 320),
)

#: The objectness bias at initialisation: ``σ(b) = π = 0.01`` (RetinaNet's prior), so that the
#: many background anchors do not swamp the first steps of training from scratch.
OBJECTNESS_PRIOR = 0.01

FreezePart = Literal["none", "output", "backbone"]
FREEZE_PARTS: tuple[str, ...] = ("none", "output", "backbone")


def person_anchors(input_size_px: int) -> tuple[tuple[float, float], ...]:
    """The default person anchors ``(w, h)`` in pixels of a square network input of this side."""
    return tuple((round(w * input_size_px, 2), round(h * input_size_px, 2)) for w, h in DEFAULT_PERSON_ANCHORS_REL)


def scaled_filters(filters: int, width: float) -> int:
    """Filter count under a width multiplier: ``round(filters · width)`` to a multiple of 8, at least 8."""
    return max(8, round(filters * width / 8) * 8)


@dataclass(frozen=True)
class YoloConfig:
    """Architecture of the YOLOv3-tiny detector; stored as plain JSON with its weights.

    :param input_size_px: side ``S`` of the square network input, a multiple of 32 (images are
        letterboxed into it, see :func:`policies.perception.detect.letterbox`).
    :param width: multiplier of every filter count (see :func:`scaled_filters`); darknet's is 1.
    :param num_classes: ``C``; 1 (a person) by default.
    :param anchors_px: six anchors ``(w, h)`` in input pixels, smallest first (indices 0–2 go
        to the stride-16 head, 3–5 to the stride-32 head). ``None``: :func:`person_anchors`.
    :param leaky_slope: slope of the LeakyReLU (darknet: 0.1).
    """

    input_size_px: int = 256
    width: float = 0.5
    num_classes: int = 1
    anchors_px: tuple[tuple[float, float], ...] | None = None
    leaky_slope: float = 0.1

    def __post_init__(self) -> None:
        v.require(
            isinstance(self.input_size_px, int) and self.input_size_px >= 32 and self.input_size_px % 32 == 0,
            "input_size_px",
            f"must be a positive multiple of 32, got {self.input_size_px!r}",
        )
        v.positive(self.width, "width")
        v.require(self.width <= 4.0, "width", f"must be at most 4, got {self.width!r}")
        v.require(
            isinstance(self.num_classes, int) and self.num_classes >= 1,
            "num_classes",
            f"must be a positive integer, got {self.num_classes!r}",
        )
        v.require(0.0 <= self.leaky_slope < 1.0, "leaky_slope", f"must lie in [0, 1), got {self.leaky_slope!r}")
        anchors = person_anchors(self.input_size_px) if self.anchors_px is None else self.anchors_px
        anchors = tuple((float(w), float(h)) for w, h in anchors)
        v.require(len(anchors) == 6, "anchors_px", f"needs six (w, h) anchors, got {len(anchors)}")
        for w, h in anchors:
            v.positive(w, "anchors_px")
            v.positive(h, "anchors_px")
        object.__setattr__(self, "anchors_px", anchors)

    @property
    def outputs_per_anchor(self) -> int:
        """``5 + C``: box (4), objectness (1) and class scores."""
        return 5 + self.num_classes

    @property
    def anchors(self) -> tuple[tuple[float, float], ...]:
        """The six anchors, resolved (never ``None``)."""
        return self.anchors_px  # type: ignore[return-value]

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (lists, numbers) for checkpoints."""
        d = asdict(self)
        d["anchors_px"] = [list(a) for a in self.anchors]
        json.dumps(d)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> YoloConfig:
        """Inverse of :meth:`to_dict`."""
        d = dict(d)
        if d.get("anchors_px") is not None:
            d["anchors_px"] = tuple(tuple(a) for a in d["anchors_px"])
        return cls(**d)


# --- the layer list ---------------------------------------------------------------------------


@dataclass(frozen=True)
class LayerSpec:
    """One darknet layer.

    :param kind: ``conv``, ``maxpool``, ``route``, ``upsample`` or ``yolo``.
    :param filters: output channels of a conv.
    :param size: kernel size (conv, maxpool).
    :param stride: stride (conv, maxpool); upsampling factor (upsample).
    :param batch_norm: conv with BN and LeakyReLU (else linear with bias: the outputs).
    :param layers: absolute indices a route concatenates.
    :param mask: anchor indices of a yolo layer.
    """

    kind: str
    filters: int = 0
    size: int = 0
    stride: int = 1
    batch_norm: bool = True
    layers: tuple[int, ...] = ()
    mask: tuple[int, ...] = field(default=())


def darknet_layers(config: YoloConfig) -> tuple[LayerSpec, ...]:
    """The 24 layers of ``yolov3-tiny.cfg`` with this config's widths and outputs."""

    def f(n: int) -> int:
        return scaled_filters(n, config.width)

    out = ANCHORS_PER_HEAD * config.outputs_per_anchor
    specs: list[LayerSpec] = []
    for i, n in enumerate((16, 32, 64, 128, 256, 512)):
        specs.append(LayerSpec("conv", f(n), 3, 1))
        specs.append(LayerSpec("maxpool", size=2, stride=2 if i < 5 else 1))
    specs += [
        LayerSpec("conv", f(1024), 3, 1),  # 12
        LayerSpec("conv", f(256), 1, 1),  # 13
        LayerSpec("conv", f(512), 3, 1),  # 14
        LayerSpec("conv", out, 1, 1, batch_norm=False),  # 15: output 1
        LayerSpec("yolo", mask=ANCHOR_MASKS[0]),  # 16
        LayerSpec("route", layers=(13,)),  # 17
        LayerSpec("conv", f(128), 1, 1),  # 18
        LayerSpec("upsample", stride=2),  # 19
        LayerSpec("route", layers=(19, 8)),  # 20
        LayerSpec("conv", f(256), 3, 1),  # 21
        LayerSpec("conv", out, 1, 1, batch_norm=False),  # 22: output 2
        LayerSpec("yolo", mask=ANCHOR_MASKS[1]),  # 23
    ]
    return tuple(specs)


class ConvBlock(nn.Module):
    """Darknet ``convolutional``: conv (same padding) + BN + LeakyReLU, or a linear conv with bias."""

    def __init__(self, c_in: int, c_out: int, size: int, stride: int, batch_norm: bool, slope: float) -> None:
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, size, stride, padding=size // 2, bias=not batch_norm)
        self.bn = nn.BatchNorm2d(c_out, momentum=0.03, eps=1e-4) if batch_norm else None
        self.act = nn.LeakyReLU(slope, inplace=True) if batch_norm else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv(x)
        if self.bn is not None:
            x = self.bn(x)
        if self.act is not None:
            x = self.act(x)
        return x

    @torch.no_grad()
    def fuse_bn(self) -> None:
        """Fold the BN into the conv for inference (``w' = w γ/σ``, ``b' = β − μ γ/σ``)."""
        if self.bn is None:
            return
        bn = self.bn
        scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
        fused = nn.Conv2d(
            self.conv.in_channels,
            self.conv.out_channels,
            self.conv.kernel_size,
            self.conv.stride,
            self.conv.padding,
            bias=True,
        )
        fused.weight.copy_(self.conv.weight * scale[:, None, None, None])
        fused.bias.copy_(bn.bias - bn.running_mean * scale)
        self.conv = fused
        self.bn = None


class MaxPoolSame(nn.Module):
    """Darknet ``maxpool``; with stride 1 it pads right and bottom so the size is kept.

    Darknet takes the max over the window's in-image cells only, which equals replicating the
    last row and column before pooling.
    """

    def __init__(self, size: int, stride: int) -> None:
        super().__init__()
        self.size, self.stride = size, stride
        self.pad = size - stride

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.pad > 0:
            x = F.pad(x, (0, self.pad, 0, self.pad), mode="replicate")
        return F.max_pool2d(x, self.size, self.stride)


class Upsample(nn.Module):
    """Darknet ``upsample``: nearest neighbour by an integer factor."""

    def __init__(self, factor: int) -> None:
        super().__init__()
        self.factor = factor

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.interpolate(x, scale_factor=self.factor, mode="nearest")


class Marker(nn.Module):
    """A layer without weights (route, yolo): its work is done in :meth:`YoloV3Tiny.forward`."""

    def __init__(self, spec: LayerSpec) -> None:
        super().__init__()
        self.spec = spec


class YoloV3Tiny(nn.Module):
    """YOLOv3-tiny (Redmon & Farhadi 2018; paper §3.1), darknet layer for darknet layer.

    :param config: the architecture (input size, width, classes, anchors).

    ``forward(x)`` takes ``(B, 3, S, S)`` RGB in ``[0, 1]`` and returns the two raw head maps,
    stride 32 first (see the module docstring for the channel layout and decoding).
    """

    def __init__(self, config: YoloConfig | None = None) -> None:
        super().__init__()
        self.config = config if config is not None else YoloConfig()
        self.specs = darknet_layers(self.config)
        self.layers = nn.ModuleList(self._build())
        # outputs that a later route reads
        self._keep = {i for s in self.specs for i in s.layers}
        self.frozen_part: str = "none"
        self._init_weights()

    # -- construction ---------------------------------------------------------------------------

    def _build(self) -> list[nn.Module]:
        channels: list[int] = []
        modules: list[nn.Module] = []
        c = 3
        for i, s in enumerate(self.specs):
            if s.kind == "conv":
                modules.append(ConvBlock(c, s.filters, s.size, s.stride, s.batch_norm, self.config.leaky_slope))
                c = s.filters
            elif s.kind == "maxpool":
                modules.append(MaxPoolSame(s.size, s.stride))
            elif s.kind == "upsample":
                modules.append(Upsample(s.stride))
            elif s.kind == "route":
                modules.append(Marker(s))
                c = sum(channels[j] for j in s.layers)
            elif s.kind == "yolo":
                modules.append(Marker(s))
                c = channels[i - 1]
            else:  # pragma: no cover - darknet_layers makes only the kinds above
                raise ValueError(f"layer {i}: unknown kind {s.kind!r}")
            channels.append(c)
        return modules

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, a=self.config.leaky_slope, nonlinearity="leaky_relu")
        bias_obj = math.log(OBJECTNESS_PRIOR / (1.0 - OBJECTNESS_PRIOR))
        with torch.no_grad():
            for i in self.output_layer_indices:
                conv = self.layers[i].conv
                nn.init.normal_(conv.weight, std=0.01)
                b = conv.bias.view(ANCHORS_PER_HEAD, self.config.outputs_per_anchor)
                b.zero_()
                b[:, 4] = bias_obj

    # -- structure ------------------------------------------------------------------------------

    @property
    def output_layer_indices(self) -> tuple[int, ...]:
        """Indices of the two output convs (15 and 22): "the last two layers" of §5.1.1."""
        return tuple(i - 1 for i, s in enumerate(self.specs) if s.kind == "yolo")

    @property
    def strides(self) -> tuple[int, ...]:
        """Output strides of the heads, in the order :meth:`forward` returns them."""
        return HEAD_STRIDES

    @property
    def anchor_masks(self) -> tuple[tuple[int, ...], ...]:
        """Anchor indices of each head, in the order :meth:`forward` returns them."""
        return tuple(s.mask for s in self.specs if s.kind == "yolo")

    def head_anchors(self, head: int) -> torch.Tensor:
        """``(3, 2)`` anchors ``(w, h)`` in input pixels of head ``head`` (0: stride 32)."""
        return torch.tensor([self.config.anchors[a] for a in self.anchor_masks[head]], dtype=torch.float32)

    # -- forward --------------------------------------------------------------------------------

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        v.require(
            x.ndim == 4 and x.shape[1] == 3 and x.shape[2] % 32 == 0 and x.shape[3] % 32 == 0,
            "x",
            f"must be (B, 3, H, W) with H, W multiples of 32, got {tuple(x.shape)}",
        )
        saved: dict[int, torch.Tensor] = {}
        heads: list[torch.Tensor] = []
        for i, (s, layer) in enumerate(zip(self.specs, self.layers, strict=True)):
            if s.kind == "route":
                x = torch.cat([saved[j] for j in s.layers], dim=1) if len(s.layers) > 1 else saved[s.layers[0]]
            elif s.kind == "yolo":
                heads.append(x)
            else:
                x = layer(x)
            if i in self._keep:
                saved[i] = x
        return heads[0], heads[1]

    # -- two-stage schedule (§5.1.1) ------------------------------------------------------------

    def freeze(self, part: FreezePart) -> None:
        """Freeze a part of the network; the rest is trainable.

        ``output``: the two output convs (layers 15, 22), as §5.1.1 words stage 1 ("the last
        two layers of the network are frozen"); ``backbone``: every layer *but* the two output
        convs (keras-yolo3's ``freeze_body=2``, the transfer-learning recipe that wording most
        likely describes); ``none``: all layers trainable. Frozen BN layers also keep their
        running statistics (they stay in eval mode under :meth:`train`).
        """
        v.one_of(part, FREEZE_PARTS, "part")
        outputs = set(self.output_layer_indices)
        for i, layer in enumerate(self.layers):
            frozen = (part == "output" and i in outputs) or (part == "backbone" and i not in outputs)
            for p in layer.parameters():
                p.requires_grad_(not frozen)
        self.frozen_part = part
        self.train(self.training)

    def train(self, mode: bool = True) -> YoloV3Tiny:
        super().train(mode)
        if mode:
            for layer in self.layers:
                if isinstance(layer, ConvBlock) and layer.bn is not None and not layer.conv.weight.requires_grad:
                    layer.bn.eval()
        return self

    @property
    def is_fused(self) -> bool:
        """Whether :meth:`fuse_bn` has folded the BN layers (such a model cannot train)."""
        return any(
            isinstance(layer, ConvBlock) and layer.bn is None and spec.batch_norm
            for spec, layer in zip(self.specs, self.layers, strict=True)
        )

    def fuse_bn(self) -> YoloV3Tiny:
        """Fold every BN into its conv (inference only; the model is put in eval mode)."""
        self.eval()
        for layer in self.layers:
            if isinstance(layer, ConvBlock):
                layer.fuse_bn()
        return self


# --- anchors from data ------------------------------------------------------------------------


def _wh_iou(wh: np.ndarray, centroids: np.ndarray) -> np.ndarray:
    # IoU of boxes and centroids sharing a centre: min(w) min(h) / (w h + w' h' − min(w) min(h))
    inter = np.minimum(wh[:, None, 0], centroids[None, :, 0]) * np.minimum(wh[:, None, 1], centroids[None, :, 1])
    union = wh[:, None, 0] * wh[:, None, 1] + centroids[None, :, 0] * centroids[None, :, 1] - inter
    return inter / union


def kmeans_anchors(
    box_sizes: np.ndarray | Sequence[Sequence[float]],
    k: int = 6,
    *,
    seed: int = 0,
    iterations: int = 300,
) -> tuple[tuple[float, float], ...]:
    """YOLOv2's anchor clustering: k-means on box sizes with the distance ``1 − IoU``.

    Centroids start from a k-means++ draw (by ``1 − IoU``) and move to the median of their
    cluster (robust to the long tail of near, cropped people). Deterministic for a seed.

    :param box_sizes: ``(N, 2)`` widths and heights ``(w, h)`` in input pixels, ``N >= k``.
    :param k: number of anchors (6 for YOLOv3-tiny).
    :param seed: seed of the initial draw.
    :param iterations: at most this many updates (it stops when the assignment is stable).
    :returns: ``k`` anchors ``(w, h)``, smallest area first (the order :class:`YoloConfig` wants).
    """
    wh = np.asarray(box_sizes, dtype=np.float64)
    v.require(wh.ndim == 2 and wh.shape[1] == 2, "box_sizes", f"must be (N, 2), got {wh.shape}")
    v.require(isinstance(k, int) and k >= 1, "k", f"must be a positive integer, got {k!r}")
    v.require(wh.shape[0] >= k, "box_sizes", f"needs at least k={k} boxes, got {wh.shape[0]}")
    v.require(bool(np.all(np.isfinite(wh)) and np.all(wh > 0)), "box_sizes", "sizes must be finite and > 0")
    rng = np.random.default_rng(seed)
    centroids = wh[[rng.integers(len(wh))]]
    while len(centroids) < k:
        d = 1.0 - _wh_iou(wh, centroids).max(axis=1)
        total = d.sum()
        i = rng.choice(len(wh), p=d / total) if total > 0 else rng.integers(len(wh))
        centroids = np.vstack([centroids, wh[i]])
    assign = np.full(len(wh), -1)
    for _ in range(iterations):
        new_assign = np.argmax(_wh_iou(wh, centroids), axis=1)
        if np.array_equal(new_assign, assign):
            break
        assign = new_assign
        for j in range(k):
            members = wh[assign == j]
            if len(members):
                centroids[j] = np.median(members, axis=0)
    order = np.argsort(centroids[:, 0] * centroids[:, 1])
    return tuple((round(float(w), 2), round(float(h), 2)) for w, h in centroids[order])


def mean_best_iou(box_sizes: np.ndarray, anchors: Sequence[Sequence[float]]) -> float:
    """Mean over boxes of the best anchor IoU (how well a set of anchors fits a data set)."""
    wh = np.asarray(box_sizes, dtype=np.float64)
    return float(_wh_iou(wh, np.asarray(anchors, dtype=np.float64)).max(axis=1).mean())


# --- decoding the heads' raw output (inference and the loss share it) -------------------------

#: ``t_w, t_h`` are clamped to this before ``exp`` when decoding (``e^8 ≈ 3000×`` the anchor).
MAX_LOG_WH = 8.0


def head_view(raw: torch.Tensor, config: YoloConfig) -> torch.Tensor:
    """A head's raw map ``(B, A(5+C), G, G)`` as ``(B, A, G, G, 5+C)``."""
    b, _, gh, gw = raw.shape
    return raw.view(b, ANCHORS_PER_HEAD, config.outputs_per_anchor, gh, gw).permute(0, 1, 3, 4, 2)


def decode_head(p: torch.Tensor, anchors: torch.Tensor, stride: int) -> torch.Tensor:
    """Boxes ``(B, A, G, G, 4)`` in input pixels (corners) from a head view ``p (B, A, G, G, 5+C)``.

    ``b_x = (σ(t_x) + c_x) s``, ``b_y = (σ(t_y) + c_y) s``, ``b_w = p_w e^{t_w}``, ``b_h = p_h e^{t_h}``.
    """
    gh, gw = p.shape[2], p.shape[3]
    gy, gx = torch.meshgrid(
        torch.arange(gh, dtype=p.dtype, device=p.device),
        torch.arange(gw, dtype=p.dtype, device=p.device),
        indexing="ij",
    )
    cx = (torch.sigmoid(p[..., 0]) + gx) * stride
    cy = (torch.sigmoid(p[..., 1]) + gy) * stride
    wh = torch.exp(p[..., 2:4].clamp(max=MAX_LOG_WH)) * anchors.to(p).view(1, -1, 1, 1, 2)
    return cxcywh_to_xyxy(torch.cat([cx[..., None], cy[..., None], wh], dim=-1))
