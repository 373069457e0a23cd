"""The speed–distance softmax network, SDSN (paper §3.2; docs/models.md §6–7).

From one step's box-selected scan points (their scan angles ``α`` and ranges ``d``) and the
pitch angle ``θ`` it classifies the target's distance (a fully connected net with dropout on
the step's features) and, from the last ``t`` steps accumulated by the ACL layer, its speed (a
bidirectional LSTM, dropout and a fully connected layer). Both end in a softmax over classes
and are trained with FCE (:func:`training.common.losses.fce_loss`).

## Step features (fixed length ``F = 2K + 12``)

The kept points, sorted by scan angle, are resampled by linear interpolation over their rank to
``K`` points (``num_points``): ``K`` angles (rad) then ``K`` ranges (m). Then the summary:

==  =====================  ====================================================================
 #  name                   meaning
==  =====================  ====================================================================
 0  ``valid``              1 if the box kept at least one point, else 0 (all other entries 0)
 1  ``log_count``          ``log(1 + n)``, ``n`` points kept
 2  ``range_min_m``        smallest ``d``
 3  ``range_median_m``     median ``d``
 4  ``range_max_m``        largest ``d``
 5  ``range_std_m``        standard deviation of ``d``
 6  ``angle_min_rad``      smallest ``α``
 7  ``angle_max_rad``      largest ``α``
 8  ``angle_median_rad``   median ``α``
 9  ``x_median_m``         median ground-frame ``x = d cos α cos θ`` (Eq. 1, lever arm left out)
10  ``y_median_m``         median ground-frame ``y = d sin α``
11  ``pitch_rad``          ``θ``
==  =====================  ====================================================================

The SDSN normalises features with a mean and a standard deviation fitted on the training set
(:meth:`SDSN.fit_normalizer`); they are buffers, saved in the checkpoint with the weights.

## Motion channels of the speed net

Normalised absolute positions hide a walker's motion: 1 m/s moves the target 5 cm a step, a
hundredth of the spread of ranges over 0.5–20 m. So the speed net also reads, for each step,
its ``x_median_m``, ``y_median_m`` and ``range_median_m`` minus their mean over the window's
valid steps (zero on invalid steps), scaled by their fitted standard deviation: the centred
trajectory, whose slope is the speed. The steps must be equally spaced in time (one per
control step, as in the training data).

A box also keeps the background seen past the body's edges and through the gaps between legs
and arms, and a median over a few such points jumps by metres from step to step. With
``motion_position="nearest"`` (the default) the trajectory is instead that of the target's
nearest cluster: the centroid of the step's ``K`` resampled points whose range lies within
``cluster_m`` of ``range_min_m`` (the person stands in front of its background), its ground-frame
``x = d cos α cos θ``, ``y = d sin α`` and its mean range. In the simulator's held-out data this
cut the 95th percentile of a window's speed error (Theil–Sen slope of the positions, 0.5 s)
from 12.7 m/s to 1.7 m/s. ``motion_position="median"`` keeps the medians above.

With ``velocity_channels`` (default on) the speed net also reads, on every step, the window's
robust velocity: the Theil–Sen slopes ``v_x, v_y`` (the median over all pairs of valid steps
``i < j`` of ``(p_j − p_i) / ((j − i) step_s)``) of that trajectory and ``|v|``, each divided by
:data:`VELOCITY_SCALE_M_S` (zero with fewer than two valid steps). The LSTM still decides the
class; the slopes spare it from learning a robust regression from a few thousand tracks.

## Box geometry (optional)

With ``box_features`` the step also carries its box, after the summary: ``u₁/W, v₁/H, u₂/W,
v₂/H, (u₂ − u₁)/W, (v₂ − v₁)/H`` (:data:`BOX_FEATURES`, image ``W × H``; zeros on a step that
kept no point). The paper's features are the points and the pitch only; the box adds what the
image knows about the target's distance (its size, and where its feet are at that pitch), which
tells apart the target's points from those of someone in front of it inside the same box.

## Box track and the camera's velocity (optional)

With ``box_track`` the box's geometry stays on every step the target has a box, not only on
the steps whose scan kept points, and a ``box_seen`` flag follows it (:data:`BOX_TRACK_FEATURES`;
zero rows stay zero). The scan plane crosses a target for a few steps per sweep, the camera sees
it on every step: with ``velocity_channels`` the speed net then also reads the window's
camera-and-lidar velocity (:meth:`SDSN.camera_velocity`): the lidar's valid steps give the
target's horizontal distance and its rate (:meth:`SDSN.track`), the box centre's bearing
``atan((W/2 − u) / f)`` (the scan angle's sign: left positive) on every box step places the target at that distance, and the Theil–Sen
slopes of those positions give ``v_x, v_y`` and ``|v|``. In the simulator's held-out data the
lidar's own trajectory misjudges the speed most when the scan plane met the target on only a
few, adjacent steps; the bearing is what the camera measures best (a box's centre moves little
with its jitter).

With ``velocity_head`` the speed net's fully connected layer also reads those velocity channels
(the same on every step) directly, beside the LSTM's last states: a softmax over logits linear in
``|v|`` already cuts ``|v|`` into ordered classes, which the LSTM otherwise has to learn to carry
through its gates from a few thousand tracks.

## Distance context (optional)

The paper's distance net reads one step. With ``distance_context`` it also reads four track
channels (:data:`DISTANCE_CONTEXT`): the track's distance carried to the newest step (the median
over the window's valid steps of each step's nearest-cluster distance moved on by the track's
radial speed, over :data:`DISTANCE_SCALE_M`), the newest step's distance minus it (m), that
radial speed (over :data:`VELOCITY_SCALE_M_S`) and the window's fraction of valid steps. A step
whose kept points are mostly background (the scan plane passed through the legs, or beside the
body inside the box) then still has the steps before it.

## Classes

A :class:`ClassEdges` ``e₀ < e₁ < … < e_n`` makes ``n`` classes ``[e_k, e_{k+1})``; values below
``e₀`` fall in class 0 and values from ``e_n`` up in class ``n − 1`` (they are clamped).
Distance (default, m): 0.5, 3, 6, 10, 15, 20, the lidar's 0.5–20 m reach in five bands. Speed
(default, m/s): 0, 0.5, 2, 4, 6: standing (< 0.5), walking (about 1), running (about 3), fast
(about 5); the paper's test speeds 0, 1, 3 and 5 m/s each sit inside one class, away from its
edges. The planners use a class's bounds (the lower distance bound and the upper speed bound),
see docs/models.md §2–3; speeds above 6 m/s (the simulator allows up to 8) share the last class,
whose upper bound 6 m/s then understates them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

from lidar_pitch_device import validate as v
from policies.perception.boxsel import box_select

DEFAULT_DISTANCE_EDGES_M: tuple[float, ...] = (0.5, 3.0, 6.0, 10.0, 15.0, 20.0)
DEFAULT_SPEED_EDGES_M_S: tuple[float, ...] = (0.0, 0.5, 2.0, 4.0, 6.0)

SUMMARY_FEATURES: tuple[str, ...] = (
    "valid",
    "log_count",
    "range_min_m",
    "range_median_m",
    "range_max_m",
    "range_std_m",
    "angle_min_rad",
    "angle_max_rad",
    "angle_median_rad",
    "x_median_m",
    "y_median_m",
    "pitch_rad",
)

#: Summary features whose centred trajectory the speed net also reads (module docstring).
MOTION_FEATURES: tuple[str, ...] = ("x_median_m", "y_median_m", "range_median_m")

#: Where the speed net's trajectory comes from (:class:`SdsnConfig`'s ``motion_position``).
MOTION_POSITIONS: tuple[str, ...] = ("nearest", "median")

#: The velocity channels are divided by this (m/s).
VELOCITY_SCALE_M_S = 5.0

#: The distance net's track channels (``distance_context``) divide distances by this (m).
DISTANCE_SCALE_M = 10.0

#: The distance net's track channels with ``distance_context`` (module docstring).
DISTANCE_CONTEXT: tuple[str, ...] = ("track_distance", "newest_minus_track", "radial_speed", "valid_fraction")

#: :meth:`SDSN.track`'s ``(rho, valid, radial, now)``.
Track = tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]

#: Box features appended after the summary with ``box_features`` (module docstring).
BOX_FEATURES: tuple[str, ...] = ("box_u1", "box_v1", "box_u2", "box_v2", "box_width", "box_height")

#: With ``box_track`` a flag follows the box features: 1 on a step with a box (module docstring).
BOX_TRACK_FEATURES: tuple[str, ...] = ("box_seen",)


@dataclass(frozen=True)
class ClassEdges:
    """Class edges ``e₀ < … < e_n`` of a quantity: ``n`` classes ``[e_k, e_{k+1})`` (module docstring).

    :param edges: at least three (two classes) strictly increasing, finite, non-negative values.
    """

    edges: tuple[float, ...]

    def __post_init__(self) -> None:
        edges = tuple(float(e) for e in self.edges)
        v.require(len(edges) >= 3, "edges", f"needs at least 3 edges (2 classes), got {len(edges)}")
        for e in edges:
            v.non_negative(e, "edges")
        v.require(
            all(a < b for a, b in zip(edges, edges[1:], strict=False)), "edges", f"must increase strictly, got {edges}"
        )
        object.__setattr__(self, "edges", edges)

    @property
    def num_classes(self) -> int:
        """``n``."""
        return len(self.edges) - 1

    def classes_of(self, values: np.ndarray | Sequence[float]) -> np.ndarray:
        """Class indices ``int64`` of an array of values (clamped to ``[0, n − 1]``)."""
        x = np.asarray(values, dtype=np.float64)
        v.require(bool(np.all(np.isfinite(x))), "values", "must be finite")
        k = np.searchsorted(np.asarray(self.edges), x, side="right") - 1
        return np.clip(k, 0, self.num_classes - 1).astype(np.int64)

    def class_of(self, value: float) -> int:
        """The class of one value (clamped to ``[0, n − 1]``)."""
        return int(self.classes_of(np.asarray([value]))[0])

    def bounds(self, k: int) -> tuple[float, float]:
        """``(e_k, e_{k+1})`` of class ``k``."""
        v.require(
            isinstance(k, (int, np.integer)) and 0 <= k < self.num_classes,
            "k",
            f"must lie in [0, {self.num_classes}), got {k!r}",
        )
        return self.edges[k], self.edges[k + 1]


@dataclass(frozen=True)
class SdsnConfig:
    """The SDSN's classes, feature encoding and layers; stored as plain JSON with its weights.

    The paper's Table 4 (its training parameters) was lost: the sizes here are ours.

    :param distance_classes: distance class edges (m).
    :param speed_classes: speed class edges (m/s).
    :param num_points: ``K``, points a step is resampled to.
    :param sequence_steps: ``t``, steps the ACL layer keeps for the LSTM (one per control step,
        0.05 s by default: 10 steps span 0.5 s).
    :param distance_hidden: widths of the distance net's hidden layers.
    :param lstm_hidden: hidden size of each direction of the bidirectional LSTM.
    :param lstm_layers: stacked LSTM layers.
    :param dropout: dropout probability after every hidden layer (and between LSTM layers).
    :param motion_position: the speed net's trajectory: ``nearest`` (the nearest cluster's
        centroid) or ``median`` (the kept points' medians); see the module docstring.
    :param cluster_m: range band above ``range_min_m`` that makes the nearest cluster.
    :param velocity_channels: also feed the speed net the window's Theil–Sen velocity.
    :param step_s: time between two steps of a window (the control period, s).
    :param box_features: append the box's geometry to each step (module docstring).
    :param box_track: keep the box's geometry on every step with a box, not only on steps that
        kept scan points, with a ``box_seen`` flag, and (with ``velocity_channels``) give the
        speed net the camera's lateral velocity (module docstring). Needs ``box_features``.
    :param velocity_head: the speed net's fully connected layer also reads the window's
        velocity channels directly, beside the LSTM's states (module docstring).
    :param distance_context: the distance net also reads the window's track channels
        (:data:`DISTANCE_CONTEXT`, module docstring), not only the newest step.
    :param image_size_px: ``(W, H)`` of the camera image the boxes are in.
    :param horizontal_fov_deg: the camera's horizontal field of view (its focal length in
        pixels is ``W / 2 / tan(fov / 2)``; the principal point is the image's centre).
    """

    distance_classes: ClassEdges = field(default_factory=lambda: ClassEdges(DEFAULT_DISTANCE_EDGES_M))
    speed_classes: ClassEdges = field(default_factory=lambda: ClassEdges(DEFAULT_SPEED_EDGES_M_S))
    num_points: int = 16
    sequence_steps: int = 10
    distance_hidden: tuple[int, ...] = (128, 64)
    lstm_hidden: int = 64
    lstm_layers: int = 1
    dropout: float = 0.2
    motion_position: str = "nearest"
    cluster_m: float = 0.5
    velocity_channels: bool = True
    step_s: float = 0.05
    box_features: bool = False
    box_track: bool = False
    velocity_head: bool = False
    distance_context: bool = False
    image_size_px: tuple[int, int] = (320, 240)
    horizontal_fov_deg: float = 70.0

    def __post_init__(self) -> None:
        for name in ("distance_classes", "speed_classes"):
            v.require(isinstance(getattr(self, name), ClassEdges), name, "must be ClassEdges")
        for name in ("num_points", "sequence_steps", "lstm_hidden", "lstm_layers"):
            val = getattr(self, name)
            v.require(isinstance(val, int) and val >= 1, name, f"must be a positive integer, got {val!r}")
        object.__setattr__(self, "distance_hidden", tuple(self.distance_hidden))
        for w in self.distance_hidden:
            v.require(isinstance(w, int) and w >= 1, "distance_hidden", f"widths must be positive integers, got {w!r}")
        v.require(0.0 <= self.dropout < 1.0, "dropout", f"must lie in [0, 1), got {self.dropout!r}")
        v.one_of(self.motion_position, MOTION_POSITIONS, "motion_position")
        v.positive(self.cluster_m, "cluster_m")
        v.positive(self.step_s, "step_s")
        object.__setattr__(self, "image_size_px", tuple(int(x) for x in self.image_size_px))
        v.require(len(self.image_size_px) == 2 and min(self.image_size_px) >= 1, "image_size_px", "needs (W, H) > 0")
        v.require(not self.box_track or self.box_features, "box_track",
                  "needs box_features (turn both off: --no-box-features --no-box-track)")
        v.require(not self.velocity_head or self.velocity_channels, "velocity_head",
                  "needs velocity_channels (drop --velocity-head with --no-velocity-channels)")
        v.require(0.0 < self.horizontal_fov_deg < 180.0, "horizontal_fov_deg",
                  f"must lie in (0, 180), got {self.horizontal_fov_deg!r}")

    @property
    def focal_px(self) -> float:
        """The camera's focal length in pixels, from its width and horizontal field of view."""
        return self.image_size_px[0] / 2 / math.tan(math.radians(self.horizontal_fov_deg) / 2)

    @property
    def box_dim(self) -> int:
        """Columns after the summary: 0, 6 (``box_features``) or 7 (and ``box_track``)."""
        return (len(BOX_FEATURES) if self.box_features else 0) + (len(BOX_TRACK_FEATURES) if self.box_track else 0)

    @property
    def feature_dim(self) -> int:
        """``F = 2K + 12`` (``+ 6`` with ``box_features``, ``+ 7`` with ``box_track``)."""
        return 2 * self.num_points + len(SUMMARY_FEATURES) + self.box_dim

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict for checkpoints."""
        d = asdict(self)
        d["distance_classes"] = list(self.distance_classes.edges)
        d["speed_classes"] = list(self.speed_classes.edges)
        d["distance_hidden"] = list(self.distance_hidden)
        d["image_size_px"] = list(self.image_size_px)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SdsnConfig:
        """Inverse of :meth:`to_dict`."""
        d = dict(d)
        d["distance_classes"] = ClassEdges(tuple(d["distance_classes"]))
        d["speed_classes"] = ClassEdges(tuple(d["speed_classes"]))
        d["distance_hidden"] = tuple(d["distance_hidden"])
        return cls(**d)


# --- features ---------------------------------------------------------------------------------


def encode_step(angles_rad: np.ndarray, ranges_m: np.ndarray, pitch_rad: float, num_points: int = 16) -> np.ndarray:
    """One step's fixed-length features ``float32 (2K + 12,)`` from a box's kept points.

    :param angles_rad: ``(n,)`` scan angles ``α`` of the kept points (any order, ``n >= 0``).
    :param ranges_m: ``(n,)`` their ranges ``d``.
    :param pitch_rad: the pitch ``θ`` at this step.
    :param num_points: ``K``.
    """
    a = np.asarray(angles_rad, dtype=np.float64).reshape(-1)
    d = np.asarray(ranges_m, dtype=np.float64).reshape(-1)
    v.require(a.shape == d.shape, "angles_rad/ranges_m", f"lengths differ: {a.shape} and {d.shape}")
    v.finite(float(pitch_rad), "pitch_rad")
    out = np.zeros(2 * num_points + len(SUMMARY_FEATURES), dtype=np.float32)
    n = len(a)
    if n == 0:
        return out
    order = np.argsort(a, kind="stable")
    a, d = a[order], d[order]
    rank = np.linspace(0.0, n - 1.0, num_points)
    out[:num_points] = np.interp(rank, np.arange(n), a)
    out[num_points : 2 * num_points] = np.interp(rank, np.arange(n), d)
    # x = d cos α cos θ,  y = d sin α   (Eq. 1)
    x = d * np.cos(a) * math.cos(pitch_rad)
    y = d * np.sin(a)
    out[2 * num_points :] = (
        1.0,
        math.log1p(n),
        d.min(),
        np.median(d),
        d.max(),
        d.std(),
        a.min(),
        a.max(),
        np.median(a),
        np.median(x),
        np.median(y),
        pitch_rad,
    )
    return out


def box_step_features(
    matrix: np.ndarray,
    ranges_m: np.ndarray,
    angles_rad: np.ndarray,
    pitch_rad: float,
    boxes: np.ndarray,
    deflation_px: float = 0.0,
    num_points: int = 16,
) -> np.ndarray:
    """The box-selected layer followed by :func:`encode_step`: ``float32 (B, F)``, one row per box."""
    kept = box_select(matrix, ranges_m, angles_rad, boxes, deflation_px)
    a, d = np.asarray(angles_rad).reshape(-1), np.asarray(ranges_m).reshape(-1)
    rows = [encode_step(a[i], d[i], pitch_rad, num_points) for i in kept]
    return np.stack(rows) if rows else np.zeros((0, 2 * num_points + len(SUMMARY_FEATURES)), dtype=np.float32)


def box_features(boxes: np.ndarray, valid: np.ndarray, image_size_px: tuple[int, int]) -> np.ndarray:
    """``float32 (B, 6)`` :data:`BOX_FEATURES` of corner boxes (zero rows where not ``valid``;
    ``NaN`` boxes, no box, give zeros)."""
    b = np.nan_to_num(np.asarray(boxes, dtype=np.float64).reshape(-1, 4))
    w, h = image_size_px
    out = np.stack([b[:, 0] / w, b[:, 1] / h, b[:, 2] / w, b[:, 3] / h, (b[:, 2] - b[:, 0]) / w,
                    (b[:, 3] - b[:, 1]) / h], axis=1)
    return np.where(np.asarray(valid, dtype=bool).reshape(-1, 1), out, 0.0).astype(np.float32)


def with_box_features(step_features: np.ndarray, boxes: np.ndarray, config: SdsnConfig) -> np.ndarray:
    """Step features as ``config`` wants them: :func:`box_features` appended if configured.

    :param step_features: ``(..., 2K + 12)`` :func:`encode_step` rows.
    :param boxes: ``(..., 4)`` the steps' boxes (pixels; ``NaN`` where a step had no box).
    :param config: ``box_features`` keeps the box on steps that kept points (``valid``);
        ``box_track`` on every step with a box, followed by the ``box_seen`` flag.
    """
    f = np.asarray(step_features, dtype=np.float32)
    if not config.box_features:
        return f
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    if config.box_track:
        keep = np.isfinite(b).all(axis=1)
    else:
        keep = f[..., 2 * config.num_points + SUMMARY_FEATURES.index("valid")].reshape(-1) > 0.5
    flat = box_features(b, keep, config.image_size_px)
    if config.box_track:
        flat = np.concatenate([flat, keep[:, None].astype(np.float32)], axis=1)
    return np.concatenate([f, flat.reshape(*f.shape[:-1], config.box_dim)], axis=-1)


class AccumulationLayer:
    """The ACL layer (§3.2.1, Fig. 5): keeps the last ``t`` steps' features of one target.

    Before ``t`` steps have been pushed, :meth:`sequence` pads the front with zero rows
    (``valid = 0``), as does a step whose box kept no point.

    :param steps: ``t``.
    :param feature_dim: ``F``.
    """

    def __init__(self, steps: int, feature_dim: int) -> None:
        v.require(steps >= 1 and feature_dim >= 1, "steps", "steps and feature_dim must be >= 1")
        self.steps = steps
        self.feature_dim = feature_dim
        self._buffer = np.zeros((steps, feature_dim), dtype=np.float32)
        self._count = 0

    def reset(self) -> None:
        """Forget every step."""
        self._buffer[:] = 0.0
        self._count = 0

    def push(self, features: np.ndarray) -> None:
        """Append one step's ``(F,)`` features, dropping the oldest."""
        f = np.asarray(features, dtype=np.float32).reshape(-1)
        v.require(f.shape == (self.feature_dim,), "features", f"must be ({self.feature_dim},), got {f.shape}")
        self._buffer = np.roll(self._buffer, -1, axis=0)
        self._buffer[-1] = f
        self._count += 1

    @property
    def ready(self) -> bool:
        """Whether ``t`` steps have been pushed since the last reset."""
        return self._count >= self.steps

    @property
    def steps_pushed(self) -> int:
        """How many steps have been pushed since the last reset (read-only; may exceed ``t``)."""
        return self._count

    def sequence(self) -> np.ndarray:
        """``float32 (t, F)``, oldest step first."""
        return self._buffer.copy()


# --- the networks -----------------------------------------------------------------------------


class DistanceNet(nn.Module):
    """Fully connected layers with ReLU and dropout on one step's features → distance logits."""

    def __init__(self, feature_dim: int, hidden: Sequence[int], num_classes: int, dropout: float) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c = feature_dim
        for w in hidden:
            layers += [nn.Linear(c, w), nn.ReLU(inplace=True), nn.Dropout(dropout)]
            c = w
        layers.append(nn.Linear(c, num_classes))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class SpeedNet(nn.Module):
    """Bidirectional LSTM, dropout, fully connected → speed logits, on ``(B, t, F)`` sequences.

    The logits read the last hidden state of both directions (forward: after the newest step,
    backward: after the oldest) and, with ``head_inputs > 0``, ``(B, head_inputs)`` window-level
    values passed to :meth:`forward` beside the sequence.
    """

    def __init__(self, feature_dim: int, hidden: int, layers: int, num_classes: int, dropout: float,
                 head_inputs: int = 0) -> None:
        super().__init__()
        self.lstm = nn.LSTM(
            feature_dim,
            hidden,
            num_layers=layers,
            batch_first=True,
            bidirectional=True,
            dropout=dropout if layers > 1 else 0.0,
        )
        self.dropout = nn.Dropout(dropout)
        self.head_inputs = head_inputs
        self.fc = nn.Linear(2 * hidden + head_inputs, num_classes)

    def forward(self, x: torch.Tensor, head: torch.Tensor | None = None) -> torch.Tensor:
        _, (h, _) = self.lstm(x)
        last = self.dropout(torch.cat([h[-2], h[-1]], dim=1))  # the top layer's forward and backward states
        if self.head_inputs:
            last = torch.cat([last, head], dim=1)
        return self.fc(last)


@dataclass(frozen=True)
class SdsnPrediction:
    """The SDSN's classes and softmax probabilities, one row per sequence.

    :param distance_class: ``int64 (B,)``.
    :param speed_class: ``int64 (B,)``.
    :param distance_prob: ``float32 (B, n_d)``.
    :param speed_prob: ``float32 (B, n_s)``.
    """

    distance_class: np.ndarray
    speed_class: np.ndarray
    distance_prob: np.ndarray
    speed_prob: np.ndarray


class SDSN(nn.Module):
    """The speed–distance softmax network (paper §3.2): a distance net and a speed net.

    :param config: classes, encoding and layer sizes (default :class:`SdsnConfig`).

    ``forward(seq)`` takes raw (unnormalised) step features ``(B, t, F)``, oldest step first,
    normalises them inside and returns ``(distance_logits (B, n_d), speed_logits (B, n_s))``;
    the distance net reads the newest step ``seq[:, -1]`` (meaningless when that step kept no
    point: check its ``valid`` feature first).
    """

    def __init__(self, config: SdsnConfig | None = None) -> None:
        super().__init__()
        self.config = config if config is not None else SdsnConfig()
        c = self.config
        self.register_buffer("feature_mean", torch.zeros(c.feature_dim))
        self.register_buffer("feature_std", torch.ones(c.feature_dim))
        self.register_buffer("motion_std", torch.ones(len(MOTION_FEATURES)))
        base = 2 * c.num_points
        self._valid_index = base + SUMMARY_FEATURES.index("valid")
        self._motion_index = [base + SUMMARY_FEATURES.index(n) for n in MOTION_FEATURES]
        self._box_index = base + len(SUMMARY_FEATURES)
        self._camera_velocity = c.box_track and c.velocity_channels
        d_in = c.feature_dim + (len(DISTANCE_CONTEXT) if c.distance_context else 0)
        self.distance_net = DistanceNet(d_in, c.distance_hidden, c.distance_classes.num_classes, c.dropout)
        velocity = (3 if c.velocity_channels else 0) + (3 if self._camera_velocity else 0)
        self.speed_net = SpeedNet(
            c.feature_dim + len(MOTION_FEATURES) + velocity, c.lstm_hidden, c.lstm_layers,
            c.speed_classes.num_classes, c.dropout, head_inputs=velocity if c.velocity_head else 0,
        )

    @torch.no_grad()
    def fit_normalizer(self, sequences: torch.Tensor | np.ndarray) -> None:
        """Fit the feature and motion-channel statistics on training sequences ``(N, t, F)``.

        Only valid steps (``valid = 1``) count; a quantity that does not vary gets a standard
        deviation of 1.
        """
        seq = torch.as_tensor(np.asarray(sequences), dtype=torch.float32)
        v.require(
            seq.ndim == 3 and seq.shape[2] == self.config.feature_dim,
            "sequences",
            f"must be (N, t, {self.config.feature_dim}), got {tuple(seq.shape)}",
        )
        valid = seq[..., self._valid_index] > 0.5
        v.require(bool(valid.any()), "sequences", "hold no valid step")
        self.feature_mean.copy_(seq[valid].mean(dim=0))
        self.feature_std.copy_(_std_or_one(seq[valid]))
        self.motion_std.fill_(1.0)
        self.motion_std.copy_(_std_or_one(self.motion_channels(seq)[valid]))

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """``(x − mean) / std`` with the fitted statistics."""
        return (x - self.feature_mean) / self.feature_std

    def positions(self, seq: torch.Tensor) -> torch.Tensor:
        """``(B, t, 3)`` per step ``x``, ``y`` (m, ground frame) and range of the tracked target.

        The nearest cluster's centroid or the medians, per ``config.motion_position`` (module
        docstring); meaningless on invalid steps.
        """
        c = self.config
        if c.motion_position == "median":
            return seq[..., self._motion_index]
        k, base = c.num_points, 2 * c.num_points
        angles, ranges = seq[..., :k], seq[..., k:base]
        pitch = seq[..., base + SUMMARY_FEATURES.index("pitch_rad")]
        r_min = seq[..., base + SUMMARY_FEATURES.index("range_min_m")]
        w = (ranges <= r_min[..., None] + c.cluster_m).to(seq.dtype)
        n = w.sum(dim=-1).clamp(min=1.0)
        # x = d cos α cos θ,  y = d sin α   (Eq. 1), averaged over the cluster
        x = (ranges * torch.cos(angles) * w).sum(dim=-1) / n * torch.cos(pitch)
        y = (ranges * torch.sin(angles) * w).sum(dim=-1) / n
        r = (ranges * w).sum(dim=-1) / n
        return torch.stack([x, y, r], dim=-1)

    def motion_channels(self, seq: torch.Tensor) -> torch.Tensor:
        """``(B, t, 3)`` centred trajectory of the raw sequence (module docstring), scaled."""
        valid = (seq[..., self._valid_index] > 0.5).to(seq.dtype)[..., None]
        p = self.positions(seq)
        mean = (p * valid).sum(dim=1, keepdim=True) / valid.sum(dim=1, keepdim=True).clamp(min=1.0)
        return (p - mean) * valid / self.motion_std

    def forward(self, seq: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        v.require(
            seq.ndim == 3 and seq.shape[2] == self.config.feature_dim,
            "seq",
            f"must be (B, t, {self.config.feature_dim}), got {tuple(seq.shape)}",
        )
        x = self.normalize(seq)
        track = self.track(seq) if self.config.distance_context or self._camera_velocity else None  # once for both
        return self.distance_logits(seq, x, track), self.speed_logits(seq, x, track)

    def distance_logits(self, seq: torch.Tensor, normalized: torch.Tensor | None = None,
                        track: Track | None = None) -> torch.Tensor:
        """The distance net alone on raw sequences ``(B, t, F)`` → ``(B, n_d)``."""
        return self.distance_net(self.distance_inputs(seq, normalized, track))

    def speed_logits(self, seq: torch.Tensor, normalized: torch.Tensor | None = None,
                     track: Track | None = None) -> torch.Tensor:
        """The speed net alone on raw sequences ``(B, t, F)`` → ``(B, n_s)``."""
        speed_in = self.speed_inputs(seq, normalized, track)
        head = speed_in[:, -1, -self.speed_net.head_inputs :] if self.speed_net.head_inputs else None
        return self.speed_net(speed_in, head)

    def distance_inputs(self, seq: torch.Tensor, normalized: torch.Tensor | None = None,
                        track: Track | None = None) -> torch.Tensor:
        """What the distance net reads: the newest step's normalised features and, with
        ``distance_context``, the track channels (module docstring), ``(B, F [+ 4])``.
        ``normalized`` and ``track`` (:meth:`track`) are computed from ``seq`` when not given."""
        x = self.normalize(seq) if normalized is None else normalized
        if not self.config.distance_context:
            return x[:, -1]
        rho, valid, radial, track = self.track(seq) if track is None else track
        newest = torch.where(valid[:, -1], rho[:, -1], track)
        context = torch.stack([track / DISTANCE_SCALE_M, newest - track, radial / VELOCITY_SCALE_M_S,
                               valid.to(seq.dtype).mean(dim=1)], dim=1)
        return torch.cat([x[:, -1], context], dim=1)

    def speed_inputs(self, seq: torch.Tensor, normalized: torch.Tensor | None = None,
                     track: Track | None = None) -> torch.Tensor:
        """What the speed net reads: normalised features, motion channels and, if configured,
        the velocity channels (module docstring), ``(B, t, F + 3 [+ 3])``."""
        x = self.normalize(seq) if normalized is None else normalized
        parts = [x, self.motion_channels(seq)]
        if self.config.velocity_channels:
            vel = self.window_velocity(seq) / VELOCITY_SCALE_M_S
            parts.append(vel[:, None, :].expand(-1, seq.shape[1], -1))
        if self._camera_velocity:
            vel = self.camera_velocity(seq, track) / VELOCITY_SCALE_M_S
            parts.append(vel[:, None, :].expand(-1, seq.shape[1], -1))
        return torch.cat(parts, dim=2)

    def window_velocity(self, seq: torch.Tensor) -> torch.Tensor:
        """``(B, 3)``: Theil–Sen ``v_x, v_y`` (m/s) of the window's trajectory and ``|v|``."""
        valid = seq[..., self._valid_index] > 0.5
        p = self.positions(seq)
        v = torch.stack([_theil_sen(p[..., 0], valid, self.config.step_s),
                         _theil_sen(p[..., 1], valid, self.config.step_s)], dim=1)
        return torch.cat([v, torch.linalg.vector_norm(v, dim=1, keepdim=True)], dim=1)

    def track(self, seq: torch.Tensor) -> Track:
        """The window's radial track from its valid steps: ``(rho, valid, radial, now)``.

        ``rho (B, t)``: each step's horizontal distance of the nearest cluster (``√(x² + y²)``,
        meaningless on invalid steps); ``radial (B,)``: its Theil–Sen slope over the valid steps
        (m/s); ``now (B,)``: the median over the valid steps of ``rho`` carried to the newest step
        with that slope (0 without valid steps).
        """
        valid = seq[..., self._valid_index] > 0.5
        p = self.positions(seq)
        rho = torch.sqrt(p[..., 0] ** 2 + p[..., 1] ** 2)
        radial = _theil_sen(rho, valid, self.config.step_s)
        carried = torch.where(valid, rho + radial[:, None] * self._lag(seq), torch.full_like(rho, float("nan")))
        now = torch.nan_to_num(torch.nanmedian(carried, dim=1).values, nan=0.0)
        return rho, valid, radial, now

    def _lag(self, seq: torch.Tensor) -> torch.Tensor:
        """``(t,)`` time from each step of a window to its newest (s)."""
        t = seq.shape[1]
        return (t - 1 - torch.arange(t, dtype=seq.dtype, device=seq.device)) * self.config.step_s

    def camera_velocity(self, seq: torch.Tensor, track: Track | None = None) -> torch.Tensor:
        """``(B, 3)`` with ``box_track``: ``v_x, v_y`` (m/s) of the camera-and-lidar track, and ``|v|``.

        On every step with a box (every camera step, not only those the scan plane crossed the
        target on) the box centre's bearing ``β = atan((W/2 − u) / f)`` (positive to the left, as
        the lidar's scan angle) and the :meth:`track`'s distance at that step,
        ``ρ(t) = max(0, now − radial · lag)``, place the target at ``(ρ cos β, ρ sin β)``, in the
        frame of :meth:`window_velocity`; the velocities are the Theil–Sen slopes of those positions over the
        steps with a box. The lidar gives the range, the camera the bearing on every step (a
        speed is 0 where a window has fewer than two such steps).
        """
        c = self.config
        b = self._box_index
        seen = seq[..., b + len(BOX_FEATURES)] > 0.5
        w = c.image_size_px[0]
        u = (seq[..., b] + seq[..., b + 2]) * (w / 2)  # box centre (px)
        bearing = torch.atan((w / 2 - u) / c.focal_px)  # the image's u grows to the right, the lidar's y to the left
        _, _, radial, now = self.track(seq) if track is None else track
        # the track's distance at each step; clamped: a steep slope from a few adjacent valid steps
        # must not carry the target through the scanner over a 2-s window
        rho_t = (now[:, None] - radial[:, None] * self._lag(seq)[None, :]).clamp(min=0.0)
        vx = _theil_sen(rho_t * torch.cos(bearing), seen, c.step_s)
        vy = _theil_sen(rho_t * torch.sin(bearing), seen, c.step_s)
        return torch.stack([vx, vy, torch.sqrt(vx**2 + vy**2)], dim=1)

    def predict(self, sequences: np.ndarray) -> SdsnPrediction:
        """Classes and probabilities for ``(t, F)`` or ``(B, t, F)`` feature sequences (eval mode).

        Runs under ``torch.inference_mode`` with dropout off; the result always has a batch
        axis (``B = 1`` for a single sequence).
        """
        seq = torch.as_tensor(np.asarray(sequences, dtype=np.float32))
        if seq.ndim == 2:
            seq = seq[None]
        was_training = self.training
        self.eval()
        try:
            with torch.inference_mode():
                dl, sl = self(seq)
                dp, sp = torch.softmax(dl, dim=1), torch.softmax(sl, dim=1)
        finally:
            self.train(was_training)
        return SdsnPrediction(
            distance_class=dp.argmax(1).numpy(),
            speed_class=sp.argmax(1).numpy(),
            distance_prob=dp.numpy(),
            speed_prob=sp.numpy(),
        )


def _std_or_one(x: torch.Tensor) -> torch.Tensor:
    std = x.std(dim=0, unbiased=False)
    return torch.where(std > 1e-6, std, torch.ones_like(std))


def _theil_sen(values: torch.Tensor, ok: torch.Tensor, step_s: float) -> torch.Tensor:
    """``(B,)`` Theil–Sen slopes (per second) of ``(B, t)`` equally spaced values.

    The median over all pairs ``i < j`` of steps flagged ``ok`` of ``(x_j − x_i) / ((j − i) step_s)``;
    0 where fewer than two steps are flagged.
    """
    t = values.shape[1]
    i, j = torch.triu_indices(t, t, offset=1, device=values.device)
    dt = (j - i).to(values.dtype) * step_s
    slopes = (values[:, j] - values[:, i]) / dt[None, :]
    pair_ok = ok[:, i] & ok[:, j]
    med = torch.nanmedian(torch.where(pair_ok, slopes, torch.full_like(slopes, float("nan"))), dim=1).values
    return torch.nan_to_num(med, nan=0.0)


def combine_targets(distance_classes: Sequence[int], speed_classes: Sequence[int]) -> tuple[int, int] | None:
    """Several targets (§3.2.1): act on the minimum distance class and the maximum speed class.

    :returns: ``(min distance class, max speed class)``, or ``None`` without targets.
    """
    v.require(len(distance_classes) == len(speed_classes), "speed_classes", "needs one class per target")
    if len(distance_classes) == 0:
        return None
    return int(min(distance_classes)), int(max(speed_classes))
