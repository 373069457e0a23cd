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
from lidar_pitch_env.people.motion import Path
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


def _pose_rows(people: list[Person], times: list[float]):
    """``(xs, ys, headings, speeds, table (n, ROW_LENGTH))``: :meth:`Person._pose_row` of many
    people, each at its time, the rows of those on a pure gait interpolated together (the same
    arithmetic, one array operation per gait), the others (standing, blending) one by one."""
    n = len(people)
    xs, ys, headings, speeds = [0.0] * n, [0.0] * n, [0.0] * n, [0.0] * n
    table = np.empty((n, poses.ROW_LENGTH))
    walk_rows, walk_phases, run_rows, run_phases = [], [], [], []
    for i, (person, t_s) in enumerate(zip(people, times)):
        if not math.isfinite(t_s):
            raise ValueError(f"t_s: must be finite, got {t_s!r}")
        x, y, heading, speed, phase, run = person.path.sample(t_s)
        xs[i], ys[i], headings[i], speeds[i] = x, y, heading, speed
        # _pure_gait, written out (the speed test first: on the gait, _moving is 1 exactly)
        if (run == 0.0 or run == 1.0) and (speed >= STAND_BELOW_M_S or _moving(speed) >= 1.0):
            if run:  # interpolated below, with the others on this gait
                run_rows.append(i)
                run_phases.append(phase)
            else:
                walk_rows.append(i)
                walk_phases.append(phase)
        else:
            table[i] = _row_at(speed, phase, run)
    on_gait = {"walk": (walk_rows, walk_phases), "run": (run_rows, run_phases)}
    for name, (rows, phases) in on_gait.items():
        if rows:  # PoseSource.row for each phase, together
            source = poses.gait(name)
            _gait_rows_into(source.rows, source.samples, np.array(rows), np.array(phases), table)
    return xs, ys, headings, speeds, table


def poses_at(people: list[Person], t_s) -> list[PersonPose]:
    """Every person's pose at ``t_s``, computed together (one stacked transform for all).

    ``t_s`` is one time for all, or one time per person (a list as long as ``people``: a person
    may appear more than once, at several times). :meth:`Person.pose` is this for one person:
    the same arithmetic whatever the batch.
    """
    if not people:
        return []
    times, positions, orientations, velocity, k = _pose_arrays(people, t_s)
    return [PersonPose(times[i], positions[i], orientations[i], velocity[i], k[i]) for i in range(len(people))]


def pose_arrays(people: list[Person], t_s) -> tuple[np.ndarray, np.ndarray]:
    """:func:`poses_at` as arrays, without the pose objects: ``(positions (n, S, 3),
    orientations (n, S, 4))``, the same numbers."""
    return _pose_arrays(people, t_s)[1:3]


def _pose_arrays(people: list[Person], t_s):
    n = len(people)
    times = [t_s] * n if isinstance(t_s, (int, float)) else list(t_s)
    if len(times) != n:
        raise ValueError(f"t_s: one time or one per person ({n}), got {len(times)}")
    xs, ys, headings, speeds, table = _pose_rows(people, times)
    k = [p._scale for p in people]
    to_world, yaw_left, velocity = np.empty((n, 3, 3)), np.empty((n, 4, 4)), np.empty((n, 3))
    _frames_into(np.array(headings), np.array(speeds), np.array(k), to_world, yaw_left, velocity)
    positions = table[:, poses.POS].reshape(n, NUM_SEGMENTS, 3) @ to_world.transpose(0, 2, 1)
    rot = table[:, poses.ROT].reshape(n, NUM_SEGMENTS, 4) @ yaw_left.transpose(0, 2, 1)
    orientations = np.empty_like(rot)
    _place_into(positions, np.array(xs), np.array(ys), rot, np.einsum("pij,pij->pi", rot, rot), orientations)
    return times, positions, orientations, velocity, k


@jit
def _gait_rows_into(rows, samples, index, phases, table):
    """``table[index[i]] = PoseSource.row(phases[i])`` for a gait's ``rows`` (compiled, the same
    arithmetic)."""
    for i in range(len(index)):
        s = (phases[i] % 1.0) * samples
        k = min(int(s), samples - 1)
        f = s - k
        r = index[i]
        for c in range(rows.shape[1]):
            a = rows[k, c]
            table[r, c] = a + f * (rows[k + 1, c] - a)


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
    if not todo:
        return
    lo, hi = np.empty((len(todo), 3)), np.empty((len(todo), 3))
    _aabbs_into(np.array([p.orientations for p in todo]), np.array([p.positions for p in todo]),
                np.array([p._scale for p in todo]), _BOUND_COLUMNS, _BOUND_RADII, AABB_MARGIN_M, lo, hi)
    for i, p in enumerate(todo):
        p._aabb = (lo[i], hi[i])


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
