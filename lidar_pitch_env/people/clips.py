"""DeepMimic motion clips (``pybullet_data/data/motions/humanoid3d_*.txt``) made into gait loops.

A clip file is JSON ``{"Loop": "wrap", "Frames": [...]}``; a frame holds 44 numbers: its duration
(s), the root position (3, m, Y-up), the root rotation (quaternion, w first), then per joint of
:data:`~lidar_pitch_env.people.skeleton.CLIP_LINKS` a quaternion (w first) or, for the knees and
elbows, one angle (rad) about the joint axis. The last frame closes the loop: it repeats the
first pose, advanced by one cycle.

:func:`load_clip` turns a clip into a closed, drift-free loop in the person frame (Z-up, x the
direction of travel, origin on the ground under the start of the root):

1. Z-up: every position and rotation changes basis (see :mod:`.skeleton`).
2. Travel along +x: the loop's root displacement ``d`` (first to last frame) sets the travel
   direction; the whole clip turns by ``-atan2(d_y, d_x)`` about z.
3. Drift stripped: the root keeps ``x(t) - d t / T`` (its surge, sway and bob about the mean
   path); the scenario's own path supplies the advance.
4. Loop closed: mocap loops do not close exactly (the walk turns 7 deg in a cycle). Each joint's
   error ``e = q(T) q(0)^-1`` is undone linearly in time, ``q'(t) = slerp(1, e^-1, t/T) q(t)``.
5. Phase aligned: ``u = 0`` is the right foot's most forward reach (about heel strike), so walk
   and run share one gait phase and can be blended.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet_data

from lidar_pitch_env.people import _quat as quat
from lidar_pitch_env.people.skeleton import CLIP_LINKS, LINK, LINK_NAMES, load_skeleton, quat_y_up_to_z_up

MOTIONS_DIR = Path(pybullet_data.getDataPath()) / "data" / "motions"
CLIP_FILES = {"walk": "humanoid3d_walk.txt", "run": "humanoid3d_run.txt"}
FRAME_VALUES = 44


@dataclass(frozen=True)
class Clip:
    """One gait cycle of the skeleton, life size (the skeleton's own metres), Z-up.

    Arrays are sampled at ``n`` equal steps of the cycle phase ``u = k / n`` plus the closing
    sample ``k = n`` (equal to ``k = 0``), so that linear interpolation wraps without a seam.

    :param name: ``walk`` or ``run``.
    :param period_s: cycle duration as recorded.
    :param distance_m: root advance in one cycle as recorded (one stride: two steps).
    :param root_position_m: ``(n + 1, 3)`` root origin about the mean path (x surge, y sway,
        z height above the ground).
    :param root_rotation: ``(n + 1, 4)`` root orientation (xyzw).
    :param joint_rotations: ``(n + 1, L, 4)`` joint rotations (xyzw), identity for fixed joints.
    """

    name: str
    period_s: float
    distance_m: float
    root_position_m: np.ndarray
    root_rotation: np.ndarray
    joint_rotations: np.ndarray

    @property
    def speed_m_s(self) -> float:
        """Recorded walking speed of the skeleton (its own height, about 1.62 m)."""
        return self.distance_m / self.period_s

    @property
    def samples(self) -> int:
        """``n``: samples per cycle (without the closing one)."""
        return len(self.root_rotation) - 1


def read_frames(path: Path) -> np.ndarray:
    """The ``(F, 44)`` frame table of a DeepMimic clip file."""
    frames = np.asarray(json.loads(path.read_text())["Frames"], dtype=float)
    if frames.ndim != 2 or frames.shape[1] != FRAME_VALUES:
        raise ValueError(f"{path.name}: expected frames of {FRAME_VALUES} values, got shape {frames.shape}")
    return frames


def _wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def _decode(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Times (s), root positions, root rotations and joint rotations, all Z-up."""
    skeleton = load_skeleton()
    times = np.concatenate([[0.0], np.cumsum(frames[:-1, 0])])
    root_pos = np.stack([frames[:, 1], -frames[:, 3], frames[:, 2]], axis=-1)
    root_rot = quat_y_up_to_z_up(_wxyz_to_xyzw(frames[:, 4:8]))
    joints = np.tile(quat.IDENTITY, (len(frames), len(LINK_NAMES), 1))
    col = 8
    for link in CLIP_LINKS:
        if skeleton.joint_types[link] == "revolute":
            joints[:, link] = quat.from_axis_angle(skeleton.axes[link], frames[:, col])
            col += 1
        else:
            joints[:, link] = quat_y_up_to_z_up(_wxyz_to_xyzw(frames[:, col : col + 4]))
            col += 4
    return times, root_pos, quat.normalize(root_rot), quat.normalize(joints)


def _sample(times: np.ndarray, rot: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Slerp rotations ``(F, ..., 4)`` recorded at ``times`` to times ``t``."""
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    s = (t - times[k]) / (times[k + 1] - times[k])
    s = s.reshape(s.shape + (1,) * (rot.ndim - 2))
    return quat.slerp(rot[k], rot[k + 1], np.broadcast_to(s, rot[k].shape[:-1]))


def _continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs along axis 0 so neighbouring quaternions lie in one hemisphere (for lerp)."""
    q = q.copy()
    for k in range(1, len(q)):
        flip = np.sum(q[k] * q[k - 1], axis=-1) < 0
        q[k][flip] *= -1.0
    return q


@functools.cache
def load_clip(name: str, upsample: int = 16) -> Clip:
    """Load, straighten, close and phase-align a gait clip (cached).

    :param name: ``walk`` or ``run``.
    :param upsample: samples per recorded frame interval (finer samples keep the linear
        interpolation at run time within 0.1 mm of the exact kinematics).
    """
    if name not in CLIP_FILES:
        raise ValueError(f"name: must be one of {tuple(CLIP_FILES)}, got {name!r}")
    frames = read_frames(MOTIONS_DIR / CLIP_FILES[name])
    times, root_pos, root_rot, joints = _decode(frames)
    period = float(times[-1])
    travel = root_pos[-1] - root_pos[0]
    travel[2] = 0.0
    distance = float(np.linalg.norm(travel))

    # 2. travel along +x
    turn = quat.yaw(-np.arctan2(travel[1], travel[0]))
    root_pos = quat.rotate(turn, root_pos - root_pos[0] * np.array([1.0, 1.0, 0.0]))
    root_rot = quat.multiply(turn, root_rot)
    # 3. strip the drift along the (now +x) travel
    root_pos[:, 0] -= distance * times / period
    # 4. close the loop: undo each rotation's error linearly in time
    fraction = times / period
    for rot in (root_rot[:, None, :], joints):
        undo = quat.conjugate(quat.multiply(rot[-1], quat.conjugate(rot[0])))  # e^-1
        identity = np.broadcast_to(quat.IDENTITY, rot.shape)
        rot[:] = quat.multiply(quat.slerp(identity, np.broadcast_to(undo, rot.shape), fraction[:, None]), rot)
    root_pos[-1] = root_pos[0]

    # resample n equal phase steps (+ the closing one)
    n = upsample * (len(times) - 1)
    t = np.linspace(0.0, period, n + 1)
    pos_s = np.stack([np.interp(t, times, root_pos[:, i]) for i in range(3)], axis=-1)
    rot_s = _sample(times, root_rot, t)
    joints_s = _sample(times, joints, t)

    # 5. phase alignment: u = 0 where the right ankle reaches farthest forward of the root
    skeleton = load_skeleton()
    link_pos, _ = skeleton.forward_kinematics(pos_s, rot_s, joints_s)
    reach = link_pos[:-1, LINK["right_ankle"], 0] - link_pos[:-1, 0, 0]
    shift = int(np.argmax(reach))
    order = np.r_[np.arange(shift, n), np.arange(0, shift + 1)]
    return Clip(
        name=name,
        period_s=period,
        distance_m=distance,
        root_position_m=pos_s[order],
        root_rotation=_continuous(rot_s[order]),
        joint_rotations=_continuous(joints_s[order]),
    )
