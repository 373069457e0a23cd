"""A person: a motion pattern, a gait from motion capture, and a solid body in PyBullet.

Frames: the ground frame has the scanner at the origin, x forward, y left, z up; headings are
measured from +x, counter-clockwise. A person's *person frame* sits on the ground under its
path point, x along its heading. Poses are pure functions of time (numpy only); only
:meth:`Person.spawn`, :meth:`Person.apply` and :meth:`Person.remove` touch PyBullet.
"""

from __future__ import annotations

import functools
import math
import weakref
from dataclasses import dataclass

import numpy as np
import pybullet as pb

from lidar_pitch_device._jit import jit
from lidar_pitch_env.config import PersonConfig
from lidar_pitch_env.people import _quat as quat
from lidar_pitch_env.people import poses
from lidar_pitch_env.people.body import (
    SEGMENT,
    SEGMENT_NAMES,
    SKELETON_HEIGHT_M,
    Shape,
    build_shapes,
    draw_colours,
    person_skeleton,
    shoulder_width_m,
)
from lidar_pitch_env.people.clips import load_clip
from lidar_pitch_env.people.motion import CHUNK_STEPS, DT_S, Path
from lidar_pitch_env.people.skeleton import LINK

NUM_SEGMENTS = poses.NUM_SEGMENTS
STAND_BELOW_M_S = 0.4  # below this speed the pose blends into standing (smoothstep)
AABB_MARGIN_M = 0.03  # added around the collision shapes' bounds
SHAPE_QUANTUM_M = 0.01  # people whose heights round to the same cm share PyBullet shapes
_USER_DATA_KEY = "lidar_pitch_person"

#: Named body points: (segment, offset in the segment frame in skeleton metres).
KEYPOINT_NAMES: tuple[str, ...] = (
    "pelvis",
    "chest",
    "neck",
    "head_top",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "right_hip",
    "right_knee",
    "right_ankle",
    "right_toe",
    "left_hip",
    "left_knee",
    "left_ankle",
    "left_toe",
)


def _keypoint_table() -> tuple[np.ndarray, np.ndarray]:
    shapes = build_shapes(person_skeleton())
    head = shapes[SEGMENT["head"]]
    foot = shapes[SEGMENT["right_foot"]]
    head_top = head.frame_position + np.array([0.0, 0.0, head.vertices[:, 2].max()])
    toe = foot.frame_position + np.array([foot.half_extents[0], 0.0, -foot.half_extents[2]])
    special = {"pelvis": ("pelvis", np.zeros(3)), "chest": ("torso", np.zeros(3)), "head_top": ("head", head_top)}
    seg, off = [], []
    for name in KEYPOINT_NAMES:
        if name in special:
            s, o = special[name]
        elif name.endswith("_toe"):
            s, o = name.replace("_toe", "_foot"), toe
        else:
            s, o = SEGMENT_NAMES[LINK[name]], np.zeros(3)
        seg.append(SEGMENT[s])
        off.append(o)
    return np.array(seg), np.array(off)


def _bound_points(shapes: tuple[Shape, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points (segment, position in the segment frame, radius) whose balls cover every shape.

    Capsules: their two cap centres with the radius. Boxes: their corners. Hulls: the corners
    of their box, or their bounding sphere where that is the smaller (the head).
    """
    seg, pts, rad = [], [], []
    for s, shape in enumerate(shapes):
        c = shape.frame_position
        if shape.kind == "capsule":
            for dz in (-0.5 * shape.length, 0.5 * shape.length):
                seg.append(s), pts.append(c + [0.0, 0.0, dz]), rad.append(shape.radius)
            continue
        half = shape.half_extents if shape.kind == "box" else np.abs(shape.vertices).max(axis=0)
        if shape.kind == "hull" and 4.0 / 3.0 * math.pi * shape.bounding_radius**3 < 8.0 * np.prod(half):
            seg.append(s), pts.append(c), rad.append(shape.bounding_radius)
            continue
        for corner in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T:
            seg.append(s), pts.append(c + corner * half), rad.append(0.0)
    return np.array(seg), np.array(pts), np.array(rad)


_SHAPES = build_shapes(person_skeleton())
_KEYPOINT_SEGMENT, _KEYPOINT_OFFSET = _keypoint_table()
_BOUND_SEGMENT, _BOUND_POINT, _BOUND_RADIUS = _bound_points(_SHAPES)


def _bound_table(segment: np.ndarray, point: np.ndarray, radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The bound points per segment, padded by repeating a point: ``(S, 3, P)`` points (as
    columns, ready for one batched matmul) and ``(S, 1, P)`` radii."""
    n = np.bincount(segment, minlength=NUM_SEGMENTS).max()
    pts = np.zeros((NUM_SEGMENTS, n, 3))
    rad = np.zeros((NUM_SEGMENTS, 1, n))
    for s in range(NUM_SEGMENTS):
        mine = np.flatnonzero(segment == s)
        take = np.resize(mine, n)  # repeats the segment's own points to fill the pad
        pts[s], rad[s, 0] = point[take], radius[take]
    return np.ascontiguousarray(pts.transpose(0, 2, 1)), rad


_BOUND_COLUMNS, _BOUND_RADII = _bound_table(_BOUND_SEGMENT, _BOUND_POINT, _BOUND_RADIUS)
_SHOULDER_WIDTH_M = shoulder_width_m(person_skeleton())


class PersonPose:
    """A person's pose at one time, in the ground frame.

    :ivar time_s: the time of the pose.
    :ivar positions: ``(S, 3)`` segment frame origins (m), segment order of
        :data:`~lidar_pitch_env.people.body.SEGMENT_NAMES`.
    :ivar orientations: ``(S, 4)`` segment frame orientations (xyzw).
    :ivar root_position: ``(3,)`` the pelvis (root) origin (m): ``positions[0]``.
    :ivar velocity: ``(3,)`` velocity of the person's path point (m/s, horizontal): the walking
        velocity, without the gait's bob and sway.
    """

    __slots__ = (
        "time_s",
        "positions",
        "orientations",
        "root_position",
        "velocity",
        "_scale",
        "_matrices",
        "_aabb",
    )

    def __init__(self, time_s, positions, orientations, velocity, scale) -> None:
        self.time_s = time_s
        self.positions = positions
        self.orientations = orientations
        self.root_position = positions[0]
        self.velocity = velocity
        self._scale = scale
        self._matrices = None
        self._aabb = None

    @property
    def matrices(self) -> np.ndarray:
        """``(S, 3, 3)`` segment rotation matrices (columns: the segment axes in the ground frame)."""
        if self._matrices is None:
            self._matrices = quat.matrices(self.orientations)
        return self._matrices

    def _transform(self, segments: np.ndarray, local: np.ndarray) -> np.ndarray:
        """``x_s + R_s p`` per point."""
        return self.positions[segments] + (self.matrices[segments] @ local[:, :, None])[:, :, 0]

    @property
    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo (3,), hi (3,))``: bounds of all collision shapes plus ``AABB_MARGIN_M`` (m)."""
        if self._aabb is None:
            fill_aabbs([self])
        return self._aabb

    @property
    def keypoints(self) -> np.ndarray:
        """``(K, 3)`` body points named by :data:`KEYPOINT_NAMES` (m, ground frame)."""
        return self._transform(_KEYPOINT_SEGMENT, self._scale * _KEYPOINT_OFFSET)


# PyBullet cannot free a shape (removeCollisionShape refuses a shape a body ever used, and
# there is no call for visual shapes): every spawn making its own would leak them.
# Shapes are made once per client and centimetre of height and shared. A client reset makes
# the cached ids stale; Person.spawn checks the new body's shapes and rebuilds on a mismatch.
_SHAPE_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


@functools.cache
def _mesh_lists(key: int) -> tuple[tuple[list, list, list] | None, ...]:
    """Per shape: the hull's vertices, triangle indices and normals as Python lists (or None).

    PyBullet 3.2.7 keeps a reference to the lists it is given for meshes and never lets go, so
    fresh lists for every shape leak (about 100 kB a person a client reset). These lists are
    made once per centimetre of height and handed over again each time.
    """
    scale = key * SHAPE_QUANTUM_M / SKELETON_HEIGHT_M
    return tuple(
        ((scale * s.vertices).tolist(), list(s.indices), s.normals.tolist()) if s.kind == "hull" else None
        for s in _SHAPES
    )


def _make_shapes(client, key: int) -> tuple[list[int], list[int]]:
    """Collision and visual shape ids per segment, for heights that round to ``key`` cm."""
    scale = key * SHAPE_QUANTUM_M / SKELETON_HEIGHT_M
    collision, visual = [], []
    for shape, mesh in zip(_SHAPES, _mesh_lists(key), strict=True):
        frame = (scale * shape.frame_position).tolist()
        if shape.kind == "capsule":
            r, length = scale * shape.radius, scale * shape.length
            collision.append(
                client.createCollisionShape(pb.GEOM_CAPSULE, radius=r, height=length, collisionFramePosition=frame)
            )
            visual.append(client.createVisualShape(pb.GEOM_CAPSULE, radius=r, length=length, visualFramePosition=frame))
        elif shape.kind == "box":
            half = (scale * shape.half_extents).tolist()
            collision.append(client.createCollisionShape(pb.GEOM_BOX, halfExtents=half, collisionFramePosition=frame))
            visual.append(client.createVisualShape(pb.GEOM_BOX, halfExtents=half, visualFramePosition=frame))
        else:
            vertices, indices, normals = mesh
            collision.append(client.createCollisionShape(pb.GEOM_MESH, vertices=vertices, collisionFramePosition=frame))
            visual.append(
                client.createVisualShape(
                    pb.GEOM_MESH, vertices=vertices, indices=indices, normals=normals, visualFramePosition=frame
                )
            )
    return collision, visual


_GEOM = {"capsule": pb.GEOM_CAPSULE, "box": pb.GEOM_BOX, "hull": pb.GEOM_MESH}


def _shapes_match(client, bodies: list[int], scale: float) -> bool:
    """Whether ``bodies`` carry this module's shapes at ``scale`` (type and frame per segment)."""
    for body, shape in zip(bodies, _SHAPES, strict=True):
        data = client.getCollisionShapeData(body, -1)
        if len(data) != 1 or data[0][2] != _GEOM[shape.kind]:
            return False
        if not np.allclose(data[0][5], scale * shape.frame_position, atol=1e-5):
            return False
    return True


class Person:
    """A person walking, running, stopping or standing in front of the scanner.

    Motion capture (the DeepMimic walk and run clips) drives a skeleton kinematically; the
    skeleton carries a solid body (:mod:`~lidar_pitch_env.people.body`) that rays hit like a
    real one. See :mod:`~lidar_pitch_env.people.motion` for the motion patterns.

    Construction draws, from ``rng`` and in this order: the height (unless ``height_m``), the
    start (unless ``start_xy_m``: range, then azimuth), the heading (``heading_deg +/-
    heading_spread_deg``), the clothing colours, the initial gait phase and a seed for the
    ``random`` pattern's pieces. Nothing touches PyBullet before :meth:`spawn`.

    In PyBullet a person is one static body (mass 0) per segment, moved by resets only:
    stepping the physics leaves it alone, and static bodies make no collision pairs with the
    ground or with each other, while rays hit them. (One multibody with a reset of all its
    joints is 20 % cheaper to move, but a multibody of mass-0 links turns to NaN at the first
    ``stepSimulation``; collision filter masks cannot help either: a body in group 0 or with
    mask 0 is missed by ``rayTestBatch``.)

    :param config: the person and how it moves.
    :param rng: the only source of randomness (same seed, bit-identical poses).

    :ivar height_m: standing height, sole to the top of the head (m).
    :ivar start_xy_m: ground point at ``t = 0`` (m).
    :ivar heading0_rad: heading at ``t = 0``.
    :ivar colours: RGBA per segment.
    """

    def __init__(self, config: PersonConfig, rng: np.random.Generator) -> None:
        if not isinstance(config, PersonConfig):
            raise ValueError(f"config: must be a PersonConfig, got {type(config).__name__}")
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng: must be a numpy.random.Generator, got {type(rng).__name__}")
        self.config = config
        self.height_m = (
            float(config.height_m) if config.height_m is not None else float(rng.uniform(*config.height_range_m))
        )
        if config.start_xy_m is not None:
            self.start_xy_m = (float(config.start_xy_m[0]), float(config.start_xy_m[1]))
        else:
            r = rng.uniform(*config.start_range_m)
            az = math.radians(rng.uniform(*config.start_azimuth_deg))
            self.start_xy_m = (r * math.cos(az), r * math.sin(az))
        spread = config.heading_spread_deg
        self.heading0_rad = math.radians(config.heading_deg + (rng.uniform(-spread, spread) if spread > 0 else 0.0))
        self.colours = draw_colours(rng)
        phase0 = float(rng.uniform())
        path_rng = np.random.default_rng(rng.integers(2**63))
        self._scale = self.height_m / SKELETON_HEIGHT_M  # person metres per skeleton metre
        strides = (load_clip("walk").distance_m * self._scale, load_clip("run").distance_m * self._scale)
        self.path = Path(config, self.start_xy_m, self.heading0_rad, strides, phase0, path_rng)
        self._client = None
        self._bodies: tuple[int, ...] = ()
        self._lookup_base = 0
        self._lookup = np.zeros(0, dtype=np.int64)

    # -- appearance ---------------------------------------------------------------------------
    @property
    def silhouette_area_m2(self) -> float:
        """Frontal area estimate (m^2): height times bideltoid breadth (arms hanging).

        The bounding rectangle of the frontal silhouette, about 0.8 m^2 at 1.75 m; the body's
        true frontal area is about 60 % of it. Use it to normalise point densities.
        """
        return self.height_m * self.shoulder_width_m

    @property
    def shoulder_width_m(self) -> float:
        """Bideltoid breadth of the body, arms hanging (m): 0.26 of the height."""
        return _SHOULDER_WIDTH_M * self._scale

    # -- kinematics ---------------------------------------------------------------------------
    def ground_position(self, t_s: float) -> tuple[float, float]:
        """Where the person is on the ground at ``t_s``: its path's ``(x, y)`` (m), cheaper than a pose."""
        x, y = self.path.sample(t_s)[:2]
        return float(x), float(y)

    def pose(self, t_s: float) -> PersonPose:
        """The pose at time ``t_s`` (s; before 0 the initial motion is extrapolated)."""
        return poses_at([self], t_s)[0]

    def _pose_row(self, t_s: float) -> tuple[float, float, float, float, np.ndarray]:
        """``(x, y, heading, speed, row)``: the path point and the packed person-frame row at ``t_s``."""
        if not math.isfinite(t_s):
            raise ValueError(f"t_s: must be finite, got {t_s!r}")
        x, y, heading, speed, phase, run = self.path.sample(t_s)
        return x, y, heading, speed, _row_at(speed, phase, run)

    @staticmethod
    def _points(segments: np.ndarray, points: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
        seg = np.asarray(segments)
        pts = np.asarray(points, dtype=float)
        if seg.ndim != 1 or pts.shape != (len(seg), 3):
            raise ValueError(f"{name}: need segments (K,) and points (K, 3), got {seg.shape} and {pts.shape}")
        if len(seg) and (seg.min() < 0 or seg.max() >= NUM_SEGMENTS):
            raise ValueError(f"segments: must lie in [0, {NUM_SEGMENTS - 1}], got {seg.min()}..{seg.max()}")
        return seg, pts

    def to_local(self, pose: PersonPose, segments: np.ndarray, points_world: np.ndarray) -> np.ndarray:
        """Points ``(K, 3)`` (m, ground frame) into their segments' frames at ``pose``.

        ``p_local = R_s^T (p - x_s)``, the segment frame's rotation ``R_s`` and origin ``x_s``.
        """
        seg, pts = self._points(segments, points_world, "points_world")
        d = pts - pose.positions[seg]
        return (d[:, None, :] @ pose.matrices[seg])[:, 0, :]

    def to_world(self, pose: PersonPose, segments: np.ndarray, points_local: np.ndarray) -> np.ndarray:
        """Segment-frame points ``(K, 3)`` (m) into the ground frame at ``pose``: ``x_s + R_s p``.

        With :meth:`to_local` at another pose, this tells where a body point is at another time.
        """
        seg, pts = self._points(segments, points_local, "points_local")
        return pose._transform(seg, pts)

    # -- PyBullet -----------------------------------------------------------------------------
    @property
    def body_ids(self) -> tuple[int, ...]:
        """PyBullet unique ids of this person's bodies, one per segment (empty before spawn)."""
        return self._bodies

    def segment_of(self, body_id: np.ndarray, link_index: np.ndarray) -> np.ndarray:
        """Segment index per ray hit (``-1`` where the hit is not on this person), vectorised.

        Each segment is a body of its own, so ``link_index`` (always -1, the base) is not needed.
        """
        body = np.asarray(body_id, dtype=np.int64)
        out = np.full(np.broadcast(body, np.asarray(link_index)).shape, -1, dtype=np.int64)
        if not self._bodies:
            return out
        offset = body - self._lookup_base
        inside = (offset >= 0) & (offset < len(self._lookup))
        out[inside] = self._lookup[offset[inside]]
        return out

    @property
    def shape_scale(self) -> float:
        """World metres per skeleton metre of the PyBullet shapes: the height rounded to
        ``SHAPE_QUANTUM_M`` (people of the same rounded height share shapes)."""
        return round(self.height_m / SHAPE_QUANTUM_M) * SHAPE_QUANTUM_M / SKELETON_HEIGHT_M

    def spawn(self, client) -> None:
        """Create the bodies in ``client`` (a ``BulletClient``), posed at ``t = 0``."""
        if self._bodies:
            self.remove()
        key = round(self.height_m / SHAPE_QUANTUM_M)
        cache = _SHAPE_CACHE.setdefault(client, {})
        pose = self.pose(0.0)
        bodies = None
        if key in cache:
            bodies = self._create(client, *cache[key], pose)
            if not _shapes_match(client, bodies, key * SHAPE_QUANTUM_M / SKELETON_HEIGHT_M):  # client reset
                for b in bodies:
                    client.removeBody(b)
                cache.clear()
                bodies = None
        if bodies is None:
            cache[key] = _make_shapes(client, key)
            bodies = self._create(client, *cache[key], pose)
        tag = str(id(self))
        for b, rgba in zip(bodies, self.colours, strict=True):
            client.changeVisualShape(b, -1, rgbaColor=list(rgba))
            client.addUserData(b, _USER_DATA_KEY, tag)
        self._client = client
        self._bodies = tuple(bodies)
        self._lookup_base = min(bodies)
        self._lookup = np.full(max(bodies) - self._lookup_base + 1, -1, dtype=np.int64)
        self._lookup[np.array(bodies) - self._lookup_base] = np.arange(NUM_SEGMENTS)

    @staticmethod
    def _create(client, collision: list[int], visual: list[int], pose: PersonPose) -> list[int]:
        return [
            client.createMultiBody(
                baseMass=0.0,
                baseCollisionShapeIndex=col,
                baseVisualShapeIndex=vis,
                basePosition=pos,
                baseOrientation=orn,
            )
            for col, vis, pos, orn in zip(
                collision, visual, pose.positions.tolist(), pose.orientations.tolist(), strict=True
            )
        ]

    def apply(self, pose: PersonPose) -> None:
        """Move the PyBullet bodies to ``pose`` (one reset per segment)."""
        if not self._bodies:
            raise ValueError("apply: the person is not spawned (call spawn(client) first)")
        reset, cid = pb.resetBasePositionAndOrientation, self._client._client  # raw: no wrapper
        for body, pos, orn in zip(self._bodies, pose.positions.tolist(), pose.orientations.tolist(), strict=True):
            reset(body, pos, orn, physicsClientId=cid)

    def remove(self) -> None:
        """Remove the bodies from their client (safe to call twice, and after a client reset)."""
        if not self._bodies:
            return
        client, bodies = self._client, self._bodies
        self._bodies = ()
        self._client = None
        tag = str(id(self)).encode()
        for body in bodies:
            try:
                uid = client.getUserDataId(body, _USER_DATA_KEY)
                if uid >= 0 and client.getUserData(uid) == tag:
                    client.removeBody(body)
            except pb.error:
                return  # the client is gone


def _moving(speed: float) -> float:
    """How far the pose is on the gait: smoothstep of the speed, 0 standing, 1 on the gait."""
    s = min(1.0, speed / STAND_BELOW_M_S)
    return s * s * (3.0 - 2.0 * s)


def _pure_gait(speed: float, run: float) -> str | None:
    """``walk`` or ``run`` where the pose is that gait's row alone, ``None`` (standing or a blend) else."""
    if _moving(speed) >= 1.0 and run in (0.0, 1.0):
        return "run" if run else "walk"
    return None


def _row_at(speed: float, phase: float, run: float) -> np.ndarray:
    """The packed person-frame row of a path sample (speed, gait phase, run fraction)."""
    gait = _pure_gait(speed, run)
    if gait is not None:
        return poses.gait(gait).row(phase)
    moving = _moving(speed)
    if moving <= 0.0:
        return poses.stand().rows[0]
    # a blend: standing (1 - moving), walk moving (1 - run), run moving run
    rows, weights = [poses.gait("walk").row(phase), poses.gait("run").row(phase)], [moving * (1.0 - run), moving * run]
    if moving < 1.0:
        rows.append(poses.stand().rows[0])
        weights.append(1.0 - moving)
    return poses.blend_rows(rows, weights)


class PoseBank:
    """The paths of a fixed list of people side by side, to pose many ``(person, time)`` entries
    in one compiled pass.

    The world makes one per episode and poses through it every step: the path samples, the
    person-frame rows of those on a pure gait or standing, and the person-to-world frames are
    compiled loops over the entries (:func:`_bank_rows_into`, :func:`_frames_into`); the two
    frame products stay numpy's and the rest is :func:`_place_into`, so a pose is the same to
    the last bit whatever the batch. Blends (walk and run, gait and standing) and times before
    0 take :meth:`Path.sample <lidar_pitch_env.people.motion.Path.sample>` and :func:`_row_at`
    one by one. The bank holds a copy of each path's grid (a view for one person); a grid too
    short for a time is extended through its path (in order, so nothing changes) and copied
    again.

    :param people: the people, posed by their index in this list.
    """

    def __init__(self, people: list[Person]) -> None:
        self.people = list(people)
        self.scales = np.array([p._scale for p in self.people], dtype=float)
        self._grid = np.empty((len(self.people), 0, 6))
        self._length = np.zeros(len(self.people), dtype=np.int64)
        self._sync()

    def _sync(self) -> None:
        """Copy the rows the paths have added since the last copy (grids only grow)."""
        paths = [p.path for p in self.people]
        lengths = [len(path._rows) for path in paths]
        if len(paths) == 1:
            self._grid, self._length[0] = paths[0]._rows[None], lengths[0]
            return
        if max(lengths, default=0) > self._grid.shape[1]:
            grid = np.empty((len(paths), max(lengths) + CHUNK_STEPS, 6))
            grid[:, : self._grid.shape[1]] = self._grid
            self._grid = grid
        for j, (path, n) in enumerate(zip(paths, lengths, strict=True)):
            if n != self._length[j]:
                self._grid[j, self._length[j] : n] = path._rows[self._length[j] : n]
                self._length[j] = n

    def arrays(self, index, t_s):
        """``(times (m,), positions (m, S, 3), orientations (m, S, 4), velocity (m, 3),
        scales (m,))`` of the entries: person ``index[i]`` (its place in :attr:`people`) at
        ``t_s[i]``, or all at the one time ``t_s``."""
        index = np.asarray(index, dtype=np.int64)
        m = len(index)
        times = np.full(m, float(t_s)) if np.ndim(t_s) == 0 else np.asarray(t_s, dtype=float)
        if times.shape != (m,):
            raise ValueError(f"t_s: one time or one per entry ({m}), got shape {times.shape}")
        table = np.empty((m, poses.ROW_LENGTH))
        sampled = np.empty((m, 6))  # Path.sample: x, y, heading, speed, phase, run
        status = np.empty(m, dtype=np.int8)
        scales, to_world, yaw_left, velocity = np.empty(m), np.empty((m, 3, 3)), np.empty((m, 4, 4)), np.empty((m, 3))
        while True:
            code = _bank_rows_into(self._grid, self._length, self.scales, index, times, _WALK_ROWS, _RUN_ROWS,
                                   _STAND_ROW, table, sampled, status, scales, to_world, yaw_left, velocity)
            if code != _GRID_SHORT:
                break
            short = status == _GRID_SHORT
            for j in np.unique(index[short]).tolist():
                self.people[j].path.sample(float(times[short & (index == j)].max()))  # extends the grid
            self._sync()
        if code == _BAD_INPUT:
            bad = ~np.isfinite(times)
            if bad.any():
                raise ValueError(f"t_s: must be finite, got {float(times[bad][0])!r}")
            raise ValueError(f"index: must lie in [0, {len(self.people) - 1}], got {index.min()}..{index.max()}")
        if code == _ONE_BY_ONE:  # blends, times before 0: the path and the row in Python
            for i in np.flatnonzero(status == _ONE_BY_ONE).tolist():
                x, y, heading, speed, phase, run_w = self.people[index[i]].path.sample(float(times[i]))
                sampled[i] = (x, y, heading, speed, phase, run_w)
                table[i] = _row_at(speed, phase, run_w)
                e = slice(i, i + 1)
                _frames_into(sampled[e, 2], sampled[e, 3], scales[e], to_world[e], yaw_left[e], velocity[e])
        positions = table[:, poses.POS].reshape(m, NUM_SEGMENTS, 3) @ to_world.transpose(0, 2, 1)
        rot = table[:, poses.ROT].reshape(m, NUM_SEGMENTS, 4) @ yaw_left.transpose(0, 2, 1)
        orientations = np.empty_like(rot)
        _place_into(positions, sampled[:, 0], sampled[:, 1], rot, np.einsum("pij,pij->pi", rot, rot), orientations)
        return times, positions, orientations, velocity, scales

    def ground(self, t_s: float) -> np.ndarray:
        """``(n, 2)``: every person's path point at ``t_s`` (:meth:`Person.ground_position`, the
        same numbers), in one compiled pass."""
        out = np.empty((len(self.people), 2))
        if not _bank_ground_into(self._grid, self._length, float(t_s), out):  # t < 0, or a grid ends
            for j, person in enumerate(self.people):
                out[j] = person.ground_position(t_s)
            self._sync()
        return out

    def poses(self, index, t_s) -> list[PersonPose]:
        """:meth:`arrays` as :class:`PersonPose` objects (``index`` None: every person)."""
        return self.batch(index, t_s, boxes=False).poses

    def batch(self, index, t_s, boxes: bool = True) -> PoseBatch:
        """:meth:`poses` with the arrays they are views of, and (``boxes``) every pose's
        :attr:`~PersonPose.aabb` computed in the same pass."""
        if index is None:
            index = np.arange(len(self.people))
        times, positions, orientations, velocity, scales = self.arrays(index, t_s)
        made = [PersonPose(t, p, o, v, k) for t, p, o, v, k in
                zip(times.tolist(), positions, orientations, velocity, scales.tolist(), strict=True)]
        box = _set_boxes(made, orientations, positions, scales) if boxes else None
        return PoseBatch(made, positions, velocity, box)


@dataclass(frozen=True)
class PoseBatch:
    """Poses made together (:meth:`PoseBank.batch`), with the arrays they are views of.

    :ivar poses: the pose objects.
    :ivar positions: ``(n, S, 3)`` their segment origins.
    :ivar velocity: ``(n, 3)`` their path velocities.
    :ivar boxes: ``(n, 2, 3)`` their :attr:`PersonPose.aabb` (lo, hi), or None if not asked for.
    """

    poses: list[PersonPose]
    positions: np.ndarray
    velocity: np.ndarray
    boxes: np.ndarray | None


_ROW_DONE, _ONE_BY_ONE, _GRID_SHORT, _BAD_INPUT = 0, 1, 2, 3  # PoseBank: an entry's status, a pass's code
_WALK_ROWS, _RUN_ROWS, _STAND_ROW = poses.gait("walk").rows, poses.gait("run").rows, poses.stand().rows[0]


@jit
def _bank_rows_into(grid, length, bank_scales, index, times, walk, run, stand, table, sampled, status, scales,
                    to_world, yaw_left, velocity):
    """Per entry: :meth:`Path.sample` on the bank's grid, the person-frame row of a pure gait
    (``PoseSource.row``) or of standing (the arithmetic of :func:`_row_at`), and the frames of
    :func:`_frames_into`, written out. ``status[e]``: ``_ROW_DONE``, ``_ONE_BY_ONE`` (a blend or
    a time before 0: sampled, rowed and framed by the caller) or ``_GRID_SHORT`` (the grid ends
    before the time). Returns ``_BAD_INPUT`` (an index out of the bank or a time not finite,
    checked first), else ``_GRID_SHORT`` if any grid was short, else ``_ONE_BY_ONE`` if any entry
    is left to the caller, else ``_ROW_DONE``."""
    n_people = len(length)
    for e in range(len(index)):
        if index[e] < 0 or index[e] >= n_people or not math.isfinite(times[e]):
            return _BAD_INPUT
    code = _ROW_DONE
    n_walk, n_run = walk.shape[0] - 1, run.shape[0] - 1
    for e in range(len(index)):
        j, t = index[e], times[e]
        scales[e] = bank_scales[j]
        if t < 0.0:
            status[e] = _ONE_BY_ONE
            code = max(code, _ONE_BY_ONE)
            continue
        s = t / DT_S
        i = int(s)
        if i + 1 >= length[j]:
            status[e] = _GRID_SHORT
            code = _GRID_SHORT
            continue
        f = s - i
        for c in range(6):
            a = grid[j, i, c]
            sampled[e, c] = a + f * (grid[j, i + 1, c] - a)
        speed, phase, run_w = sampled[e, 3], sampled[e, 4], sampled[e, 5]
        u = min(1.0, speed / STAND_BELOW_M_S)  # _moving
        moving = u * u * (3.0 - 2.0 * u)
        if (run_w == 0.0 or run_w == 1.0) and (speed >= STAND_BELOW_M_S or moving >= 1.0):
            rows, n = (run, n_run) if run_w == 1.0 else (walk, n_walk)
            q = (phase % 1.0) * n
            k = min(int(q), n - 1)
            g = q - k
            for c in range(rows.shape[1]):
                a = rows[k, c]
                table[e, c] = a + g * (rows[k + 1, c] - a)
        elif moving <= 0.0:
            table[e, :] = stand
        else:
            status[e] = _ONE_BY_ONE
            code = max(code, _ONE_BY_ONE)
            continue
        status[e] = _ROW_DONE
        ee = slice(e, e + 1)
        _frames_into(sampled[ee, 2], sampled[ee, 3], scales[ee], to_world[ee], yaw_left[ee], velocity[ee])
    return code


@jit
def _bank_ground_into(grid, length, t, out):
    """``out[j]`` = person ``j``'s path ``(x, y)`` at ``t`` (:meth:`Path.sample`'s arithmetic);
    False, leaving it to the caller, for a time before 0 or not finite, or a grid too short."""
    if not (t >= 0.0 and math.isfinite(t)):
        return False
    s = t / DT_S
    i = int(s)
    f = s - i
    for j in range(len(length)):
        if i + 1 >= length[j]:
            return False
        for c in range(2):
            a = grid[j, i, c]
            out[j, c] = a + f * (grid[j, i + 1, c] - a)
    return True


def poses_at(people: list[Person], t_s) -> list[PersonPose]:
    """Every person's pose at ``t_s``, computed together (one :class:`PoseBank` pass).

    ``t_s`` is one time for all, or one time per person (a list as long as ``people``: a person
    may appear more than once, at several times). :meth:`Person.pose` is this for one person:
    the same arithmetic whatever the batch.
    """
    if not people:
        return []
    bank, index, times = _bank_for(people, t_s)
    return bank.poses(index, times)


def pose_arrays(people: list[Person], t_s) -> tuple[np.ndarray, np.ndarray]:
    """:func:`poses_at` as arrays, without the pose objects: ``(positions (n, S, 3),
    orientations (n, S, 4))``, the same numbers."""
    bank, index, times = _bank_for(people, t_s)
    return bank.arrays(index, times)[1:3]


def _bank_for(people: list[Person], t_s) -> tuple[PoseBank, np.ndarray, np.ndarray]:
    """A bank of the distinct people of ``people`` and each entry's index into it."""
    n = len(people)
    times = [t_s] * n if isinstance(t_s, (int, float)) else list(t_s)
    if len(times) != n:
        raise ValueError(f"t_s: one time or one per person ({n}), got {len(times)}")
    place: dict[int, int] = {}
    unique = []
    index = []
    for p in people:
        if id(p) not in place:
            place[id(p)] = len(unique)
            unique.append(p)
        index.append(place[id(p)])
    return PoseBank(unique), np.array(index, dtype=np.int64), np.array(times, dtype=float)


@jit
def _frames_into(headings, speeds, scales, to_world, yaw_left, velocity):
    """Each person's person-to-world rotation and scale, ``quat.left_matrix(quat.yaw(heading))``
    and path velocity, written out (compiled)."""
    for i in range(len(headings)):
        h, k = headings[i], scales[i]
        c, sn = math.cos(h), math.sin(h)
        ch, sh = math.cos(0.5 * h), math.sin(0.5 * h)
        kc, ksn = k * c, k * sn
        to_world[i] = 0.0  # [[k c, -k sn, 0], [k sn, k c, 0], [0, 0, k]]
        to_world[i, 0, 0], to_world[i, 0, 1], to_world[i, 1, 0], to_world[i, 1, 1] = kc, -ksn, ksn, kc
        to_world[i, 2, 2] = k
        yaw_left[i] = 0.0  # [[ch, -sh, 0, 0], [sh, ch, 0, 0], [0, 0, ch, sh], [0, 0, -sh, ch]]
        for d in range(4):
            yaw_left[i, d, d] = ch
        yaw_left[i, 0, 1], yaw_left[i, 3, 2], yaw_left[i, 1, 0], yaw_left[i, 2, 3] = -sh, -sh, sh, sh
        velocity[i, 0], velocity[i, 1], velocity[i, 2] = speeds[i] * c, speeds[i] * sn, 0.0


@jit
def _place_into(positions, xs, ys, rot, norm2, orientations):
    """Shift the rotated segment origins to the person's place; renormalise the rotations."""
    for i in range(positions.shape[0]):
        for j in range(positions.shape[1]):
            positions[i, j, 0] += xs[i]
            positions[i, j, 1] += ys[i]
            r = math.sqrt(norm2[i, j])
            for c in range(4):
                orientations[i, j, c] = rot[i, j, c] / r


def fill_aabbs(pose_list: list[PersonPose]) -> None:
    """Compute the :attr:`PersonPose.aabb` of many poses together (compiled).

    The segment rotations are written out here, not taken from :attr:`PersonPose.matrices`
    (a BLAS product): the two may differ in the last bit, which the box cannot feel (it only
    decides which rays are tested against the person, with a 3 cm margin; the hits themselves
    use :attr:`PersonPose.matrices`).
    """
    todo = [p for p in pose_list if p._aabb is None]
    if todo:
        _set_boxes(todo, np.array([p.orientations for p in todo]), np.array([p.positions for p in todo]),
                   np.array([p._scale for p in todo]))


def _set_boxes(pose_list: list[PersonPose], orientations, positions, scales) -> np.ndarray:
    """Every pose's :attr:`PersonPose.aabb` from its stacked arrays (one compiled pass); returns
    the boxes ``(n, 2, 3)`` (lo, hi) the poses' boxes are views of."""
    box = np.empty((len(pose_list), 2, 3))
    _aabbs_into(orientations, positions, scales, _BOUND_COLUMNS, _BOUND_RADII, AABB_MARGIN_M, box[:, 0], box[:, 1])
    for pose, b in zip(pose_list, box, strict=True):
        pose._aabb = (b[0], b[1])
    return box


@jit
def _aabbs_into(orientations, positions, scales, columns, radii, margin, lo, hi):
    """Per pose: the min and max over every bound point ``x_s + R_s (k p) +- (k r + margin)``."""
    for i in range(orientations.shape[0]):
        k = scales[i]
        lo[i, :] = np.inf
        hi[i, :] = -np.inf
        for j in range(orientations.shape[1]):
            x, y, z, w = orientations[i, j, 0], orientations[i, j, 1], orientations[i, j, 2], orientations[i, j, 3]
            m = np.empty((3, 3))  # quat.matrices, written out
            m[0, 0], m[0, 1], m[0, 2] = x * x - y * y - z * z + w * w, 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)
            m[1, 0], m[1, 1], m[1, 2] = 2.0 * (x * y + z * w), -x * x + y * y - z * z + w * w, 2.0 * (y * z - x * w)
            m[2, 0], m[2, 1], m[2, 2] = 2.0 * (x * z - y * w), 2.0 * (y * z + x * w), -x * x - y * y + z * z + w * w
            for q in range(columns.shape[2]):
                r = k * radii[j, 0, q] + margin
                px, py, pz = k * columns[j, 0, q], k * columns[j, 1, q], k * columns[j, 2, q]
                for c in range(3):
                    v = positions[i, j, c] + (m[c, 0] * px + m[c, 1] * py + m[c, 2] * pz)
                    lo[i, c] = min(lo[i, c], v - r)
                    hi[i, c] = max(hi[i, c], v + r)
