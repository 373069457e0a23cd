"""Cached pose tables: every segment's frame, per gait-cycle sample, in the person frame.

A *pose source* is a gait loop (walk, run) or the standing pose, as packed *rows* of segment
frames (the forward kinematics done once). A row packs, for the ``S`` segments::

    [ segment origins (S x 3) | segment rotations (S x 4, xyzw) ]

in the person frame (x forward, y left, z up, origin on the ground under the path point), in
the skeleton's own metres (height :data:`~.body.SKELETON_HEIGHT_M`). Between two samples of a
table rows are interpolated linearly (rotations renormalised after); the tables are upsampled
so that this stays within 0.1 mm of the exact kinematics (limb lengths). Blends of sources (walk and run,
gait and standing) go through :func:`blend_rows`, which redoes the kinematics so that limbs
keep their lengths.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from lidar_pitch_env.people import _quat as quat
from lidar_pitch_env.people.body import (
    SEGMENT,
    SEGMENT_LINK,
    SEGMENT_NAMES,
    SOLE_BELOW_ANKLE_M,
    build_shapes,
    person_skeleton,
)
from lidar_pitch_env.people.clips import load_clip
from lidar_pitch_env.people.skeleton import LINK, LINK_NAMES

NUM_SEGMENTS = len(SEGMENT_NAMES)
POS = slice(0, 3 * NUM_SEGMENTS)
ROT = slice(3 * NUM_SEGMENTS, 7 * NUM_SEGMENTS)
ROW_LENGTH = ROT.stop
_SEGMENT_LINK = np.array(SEGMENT_LINK)

# the standing pose: arms a little out and bent, feet a little apart (deg)
STAND_SHOULDER_OUT_DEG = 3.0
STAND_ELBOW_BEND_DEG = 10.0
STAND_HIP_OUT_DEG = 2.0


@dataclass(frozen=True)
class PoseSource:
    """One pose source: ``n + 1`` packed rows over a gait cycle (the last closes the loop), or
    one row (standing).

    :param name: ``walk``, ``run`` or ``stand``.
    :param rows: ``(n + 1, ROW_LENGTH)``.
    """

    name: str
    rows: np.ndarray

    @property
    def samples(self) -> int:
        return len(self.rows) - 1

    def row(self, phase: float) -> np.ndarray:
        """The packed row at gait phase ``phase`` (cycles), rotations not yet renormalised."""
        if self.samples == 0:
            return self.rows[0]
        s = (phase % 1.0) * self.samples
        k = min(int(s), self.samples - 1)
        a = self.rows[k]
        return a + (s - k) * (self.rows[k + 1] - a)


def pack(root_position: np.ndarray, root_rotation: np.ndarray, joint_rotations: np.ndarray) -> np.ndarray:
    """Forward kinematics of joint-space poses ``(..., )`` into packed rows ``(..., ROW_LENGTH)``."""
    link_pos, link_rot = person_skeleton().forward_kinematics(root_position, root_rotation, joint_rotations)
    seg_pos = link_pos[..., SEGMENT_LINK, :]
    seg_rot = link_rot[..., SEGMENT_LINK, :]
    lead = seg_pos.shape[:-2]
    return np.concatenate([seg_pos.reshape(*lead, -1), seg_rot.reshape(*lead, -1)], axis=-1)


def blend_rows(rows: list[np.ndarray], weights: list[float]) -> np.ndarray:
    """A packed row blending ``rows`` (weights summing to 1), limbs kept at their lengths.

    Every link's orientation in the person frame is blended (normalised weighted sum, signs
    aligned to the first row); the root origin is the weighted mean; the link origins follow
    by forward kinematics.
    """
    n_links = len(LINK_NAMES)
    rot = [r[ROT][: 4 * n_links].reshape(n_links, 4) for r in rows]
    total = weights[0] * rot[0]
    root = weights[0] * rows[0][:3]
    for w, q, r in zip(weights[1:], rot[1:], rows[1:], strict=True):
        sign = np.where(np.einsum("ij,ij->i", q, rot[0]) < 0.0, -w, w)
        total = total + sign[:, None] * q
        root = root + w * r[:3]
    link_rot = quat.normalize(total)
    link_pos = person_skeleton().positions(root, link_rot)
    return np.concatenate([link_pos[_SEGMENT_LINK].ravel(), link_rot[_SEGMENT_LINK].ravel()])


def _sole_corners() -> np.ndarray:
    """The four sole corners of a foot box in the foot frame (skeleton m)."""
    foot = build_shapes(person_skeleton())[SEGMENT["right_foot"]]
    c, e = foot.frame_position, foot.half_extents
    return np.array([[c[0] + sx * e[0], c[1] + sy * e[1], c[2] - e[2]] for sx in (-1, 1) for sy in (-1, 1)])


def lowest_sole_z(rows: np.ndarray) -> np.ndarray:
    """Height of the lowest sole corner of both feet per row (skeleton m)."""
    corners = _sole_corners()
    low = np.full(rows.shape[:-1], np.inf)
    for name in ("right_foot", "left_foot"):
        s = SEGMENT[name]
        pos = rows[..., 3 * s : 3 * s + 3]
        rot = rows[..., ROT][..., 4 * s : 4 * s + 4]
        z = pos[..., None, 2] + quat.rotate(rot[..., None, :], corners)[..., 2]
        low = np.minimum(low, z.min(axis=-1))
    return low


@functools.cache
def stand() -> PoseSource:
    """The standing pose: upright, arms down and a little out, elbows slightly bent."""
    joints = np.tile(quat.IDENTITY, (len(LINK_NAMES), 1))
    x_axis, y_axis = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    for side, sign in (("right", -1.0), ("left", 1.0)):
        joints[LINK[f"{side}_shoulder"]] = quat.from_axis_angle(x_axis, sign * np.radians(STAND_SHOULDER_OUT_DEG))
        joints[LINK[f"{side}_elbow"]] = quat.from_axis_angle(-y_axis, np.radians(STAND_ELBOW_BEND_DEG))
        joints[LINK[f"{side}_hip"]] = quat.from_axis_angle(x_axis, sign * np.radians(STAND_HIP_OUT_DEG))
    off = person_skeleton().offsets_m
    root = np.array([0.0, 0.0, SOLE_BELOW_ANKLE_M - off[LINK["right_knee"], 2] - off[LINK["right_ankle"], 2]])
    rot = quat.IDENTITY.copy()
    root[2] -= lowest_sole_z(pack(root, rot, joints))  # feet flat on the ground
    return PoseSource("stand", pack(root, rot, joints)[None])


def _ground_lift(lowest_z: np.ndarray, half_window: int) -> np.ndarray:
    """A smooth lift, never below ``-lowest_z``, that takes the feet out of the ground.

    A circular max filter then a circular mean filter (both ``2 half_window + 1`` wide): every
    mean covers only maxima that include its own sample, so the lift never falls short.
    """
    need = np.maximum(0.0, -lowest_z)
    shifts = range(-half_window, half_window + 1)
    envelope = np.max([np.roll(need, k) for k in shifts], axis=0)
    return np.mean([np.roll(envelope, k) for k in shifts], axis=0)


@functools.cache
def gait(name: str) -> PoseSource:
    """A gait loop (``walk`` or ``run``), lifted where a foot would sink into the ground.

    The clips' feet sink up to 7 mm (walk) and 7 cm (run, at heel strike) into the ground
    (the shoes here are longer than the URDF's); the root is lifted smoothly by just enough.
    Flight phases of the run stay as recorded.
    """
    clip = load_clip(name)
    root = clip.root_position_m.copy()
    low = lowest_sole_z(pack(root, clip.root_rotation, clip.joint_rotations))[:-1]
    root[:-1, 2] += _ground_lift(low, half_window=max(1, clip.samples // 32))
    root[-1] = root[0]
    return PoseSource(name, pack(root, clip.root_rotation, clip.joint_rotations))
