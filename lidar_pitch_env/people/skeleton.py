"""The DeepMimic humanoid skeleton of ``pybullet_data/humanoid/humanoid.urdf`` and its kinematics.

The URDF is Y-up and modelled four times life size. Here it is read once (its joint offsets,
types and axes), scaled to life size (x 0.25) and turned Z-up by the change of basis
``C = R_x(+90 deg)``, ``(x, y, z)_Y-up -> (x, -z, y)_Z-up``, applied to every offset, axis and
rotation. In the result every link frame of the zero pose is parallel to the person frame:
x forward, y left, z up. The zero pose stands upright, arms hanging, legs straight.

Forward kinematics (per link ``j`` with parent ``p(j)``, offset ``o_j`` and joint rotation
``q_j``)::

    R_j = R_p(j) q_j,        x_j = x_p(j) + R_p(j) o_j

is vectorised over any leading axes (frames): rotations one tree depth at a time, origins in
one sum over each link's chain of ancestors.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet_data

from lidar_pitch_env.people import _quat as quat

URDF_PATH = Path(pybullet_data.getDataPath()) / "humanoid" / "humanoid.urdf"
URDF_SCALE = 0.25  # the URDF is four times life size

#: Links in URDF order; joint ``j`` (same name) connects link ``j`` to its parent.
LINK_NAMES: tuple[str, ...] = (
    "root",
    "chest",
    "neck",
    "right_hip",
    "right_knee",
    "right_ankle",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
    "left_hip",
    "left_knee",
    "left_ankle",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
)
LINK = {name: i for i, name in enumerate(LINK_NAMES)}

#: The links driven by a motion clip, in the clip's column order (the others are fixed).
CLIP_LINKS: tuple[int, ...] = tuple(
    LINK[n]
    for n in (
        "chest",
        "neck",
        "right_hip",
        "right_knee",
        "right_ankle",
        "right_shoulder",
        "right_elbow",
        "left_hip",
        "left_knee",
        "left_ankle",
        "left_shoulder",
        "left_elbow",
    )
)


def y_up_to_z_up(v: np.ndarray) -> np.ndarray:
    """Change of basis ``C``: Y-up ``(x, y, z)`` -> Z-up ``(x, -z, y)`` (vectors, last axis)."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 0], -v[..., 2], v[..., 1]], axis=-1)


def quat_y_up_to_z_up(q_xyzw: np.ndarray) -> np.ndarray:
    """Conjugate rotations by ``C`` (``C q C^-1``): the vector part changes basis, w stays."""
    q = np.asarray(q_xyzw, dtype=float)
    return np.concatenate([y_up_to_z_up(q[..., :3]), q[..., 3:]], axis=-1)


@dataclass(frozen=True)
class Skeleton:
    """Tree of links (life size, Z-up, metres) read from the humanoid URDF.

    :param parents: parent link per link (-1 for the root).
    :param offsets_m: joint origin in the parent's link frame, ``(L, 3)``.
    :param joint_types: URDF joint type per link (``fixed``, ``spherical``, ``revolute``).
    :param axes: joint axis per link (revolute joints), ``(L, 3)``.
    """

    parents: tuple[int, ...]
    offsets_m: np.ndarray
    joint_types: tuple[str, ...]
    axes: np.ndarray

    @functools.cached_property
    def levels(self) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        """Links grouped by tree depth (depth >= 1): ``(link indices, parent indices)`` each."""
        depth = [0] * len(self.parents)
        for j, p in enumerate(self.parents):
            depth[j] = 0 if p < 0 else depth[p] + 1
        out = []
        for d in range(1, max(depth) + 1):
            idx = np.array([j for j in range(len(depth)) if depth[j] == d])
            out.append((idx, np.array([self.parents[j] for j in idx])))
        return tuple(out)

    @functools.cached_property
    def _parent_index(self) -> np.ndarray:
        """Parent per link, the root standing in as its own parent (its offset is zero)."""
        return np.array([max(p, 0) for p in self.parents])

    @functools.cached_property
    def chains(self) -> np.ndarray:
        """``(L, L)`` 0/1 matrix: ``[j, a] = 1`` where link ``a >= 1`` is ``j`` or an ancestor of ``j``."""
        n = len(self.parents)
        chains = np.zeros((n, n))
        for j in range(n):
            a = j
            while a > 0:
                chains[j, a] = 1.0
                a = self.parents[a]
        return chains

    def positions(self, root_position: np.ndarray, rotations: np.ndarray) -> np.ndarray:
        """Link origins ``(..., L, 3)`` from the root origin and every link's orientation.

        ``x_j = x_root + sum over the chain a of j of R_p(a) o_a``: one rotation per link, then
        one sum over the chain matrix (no recursion).
        """
        rotations = np.asarray(rotations, dtype=float)
        parent_rot = rotations[..., self._parent_index, :]
        steps = quat.rotate(parent_rot, self.offsets_m)
        return np.asarray(root_position, dtype=float)[..., None, :] + self.chains @ steps

    def forward_kinematics(
        self, root_position: np.ndarray, root_rotation: np.ndarray, joint_rotations: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Link frames from the root frame and the joint rotations.

        :param root_position: ``(..., 3)`` root link origin (m).
        :param root_rotation: ``(..., 4)`` root link orientation (xyzw).
        :param joint_rotations: ``(..., L, 4)`` rotation of each link in its joint (xyzw);
            entry 0 (the root) is ignored.
        :returns: link origins ``(..., L, 3)`` and orientations ``(..., L, 4)``.
        """
        joint_rotations = np.asarray(joint_rotations, dtype=float)
        rot = np.empty(joint_rotations.shape)
        rot[..., 0, :] = root_rotation
        for idx, par in self.levels:
            rot[..., idx, :] = quat.multiply(rot[..., par, :], joint_rotations[..., idx, :])
        return self.positions(root_position, rot), rot


def _floats(text: str | None) -> np.ndarray:
    return np.array([float(s) for s in (text or "0 0 0").split()])


@functools.cache
def load_skeleton(path: Path = URDF_PATH) -> Skeleton:
    """Read the humanoid URDF's joints into a life-size Z-up :class:`Skeleton` (cached)."""
    # The shipped file ends in a NUL byte, which XML parsers refuse.
    root = ET.fromstring(path.read_text().replace("\x00", ""))
    joints = {j.get("name"): j for j in root.findall("joint")}
    parents, offsets, types, axes = [], [], [], []
    for name in LINK_NAMES:
        joint = joints[name]
        parent = joint.find("parent").get("link")
        parents.append(LINK.get(parent, -1))
        origin = joint.find("origin")
        offsets.append(_floats(origin.get("xyz") if origin is not None else None) * URDF_SCALE)
        types.append(joint.get("type"))
        axis = joint.find("axis")
        axes.append(_floats(axis.get("xyz")) if axis is not None else np.array([0.0, 0.0, 1.0]))
    return Skeleton(
        parents=tuple(parents),
        offsets_m=y_up_to_z_up(np.array(offsets)),
        joint_types=tuple(types),
        axes=y_up_to_z_up(np.array(axes)),
    )
