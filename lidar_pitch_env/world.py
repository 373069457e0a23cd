"""The sensing world: scenery and people in a PyBullet client, the lidar's rays and the camera.

One class owns the client (panda-gym's pattern); the environment asks it for ray casts and
images by time. People are kinematic: their poses are a function of time, refreshed while rays
are cast so that each ray meets poses at most ``pose_period_s / 2`` old. With
``ray_model="bullet"`` (the reference) rays meet the bodies in PyBullet, people's bodies moved to
those poses first (the ground's top face, ``z = 0``, in closed form where nothing else can be
met); with ``"analytic"`` every body (the ground plane, the scenery's boxes, capsules and spheres,
people's segments at those poses) is intersected in closed form (:mod:`lidar_pitch_env.people.rays`),
and PyBullet only renders the camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as pb

from lidar_pitch_device._jit import jit
from lidar_pitch_device.config import DeviceConfig
from lidar_pitch_env.bullet import connect
from lidar_pitch_env.camera import DEFAULT_LIGHTING, HeadCamera, probe_ground_colour, random_lighting
from lidar_pitch_env.camera_strips import MirroredClient, StripRenderer
from lidar_pitch_env.config import CAMERA_GROUND_MODES, RAY_MODELS, ScenarioConfig
from lidar_pitch_env.people import Person
from lidar_pitch_env.people import _quat as quat
from lidar_pitch_env.people import rays as people_rays_module
from lidar_pitch_env.people.person import PoseBank, PoseBatch, fill_aabbs
from lidar_pitch_env.raycast import NO_HIT, AngularMask, RayCaster, boxes_masks, direction_angles, hit_points
from lidar_pitch_env.scene import build_scene

GROUND = -2  # owner code of ground returns
STATIC = -1  # owner code of other static returns
# Limbs swing beyond the box spanned by a step's two end poses: a limb point moves at most about
# 1.5 v + 2 m/s relative to the ground (v the walking speed), so over a step dt its path bulges
# out of the ends' box by less than (1.5 v + 2) dt / 4; 5 cm more for the bounds' own slack.
_LIMB_SPEED_FACTOR = 1.5
_LIMB_SPEED_M_S = 2.0
_MARGIN_SLACK_M = 0.05
_BOUNDS_SLACK_RAD = 0.01  # widens every person's angular bounds


_UNIT_SCALE = np.ones(1)
_ONE = np.zeros(1, dtype=np.int64)


def _static_table(client, bodies: list[int]):
    """The scenery's bodies as one :func:`~lidar_pitch_env.people.rays.cast_people` "person":
    ``(positions (1, B, 3), matrices (1, B, 3, 3), shape table)``, from PyBullet's own collision
    shapes and poses (boxes, capsules, spheres: what the scenes build), or ``None`` for none."""
    if not bodies:
        return None
    kinds, sizes, bounds, positions, matrices = [], [], [], [], []
    for body in bodies:
        shapes = client.getCollisionShapeData(body, -1)
        if len(shapes) != 1:
            raise ValueError(f"ray_model='analytic': body {body} has {len(shapes)} collision shapes, not one")
        _, _, geom, dims, _, frame_pos, frame_orn = shapes[0]
        pos, orn = client.getBasePositionAndOrientation(body)
        if geom == pb.GEOM_BOX:
            kind, size = people_rays_module.BOX, [0.5 * dims[0], 0.5 * dims[1], 0.5 * dims[2]]
            bound = 0.5 * math.sqrt(dims[0] ** 2 + dims[1] ** 2 + dims[2] ** 2)
        elif geom == pb.GEOM_CAPSULE:  # dims: (cylinder length, radius)
            kind, size = people_rays_module.CAPSULE, [dims[1], 0.5 * dims[0], 0.0]
            bound = dims[1] + 0.5 * dims[0]
        elif geom == pb.GEOM_SPHERE:  # a capsule of no length
            kind, size, bound = people_rays_module.CAPSULE, [dims[0], 0.0, 0.0], dims[0]
        else:
            raise ValueError(f"ray_model='analytic': body {body}: geometry type {geom} has no closed form here")
        world_pos, world_orn = client.multiplyTransforms(pos, orn, frame_pos, frame_orn)
        kinds.append(kind)
        sizes.append(size)
        bounds.append(bound)
        positions.append(world_pos)
        matrices.append(np.array(client.getMatrixFromQuaternion(world_orn)).reshape(3, 3))
    n = len(bodies)
    table = (np.array(kinds, dtype=np.int64), np.zeros((n, 3)), np.array(sizes, dtype=float), np.array(bounds),
             np.zeros(n + 1, dtype=np.int64), np.zeros((0, 3)), np.zeros(0))
    return np.array(positions, dtype=float)[None], np.stack(matrices)[None], table


# no scenery: _cast_scenery's arrays, empty
_NO_SCENERY = (np.zeros((1, 0, 3)), np.zeros((1, 0, 3, 3)),
               (np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(1, dtype=np.int64),
                np.zeros((0, 3)), np.zeros(0)))


def _to_local(points: np.ndarray, origins: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """``Person.to_local`` of many points at once: ``R_s^T (p - x_s)``, ``frames`` the ``R_s``."""
    return ((points - origins)[:, None, :] @ frames)[:, 0, :]


@dataclass
class RayHits:
    """Result of casting a step's rays (one entry per ray)."""

    distance_m: np.ndarray  # true distance, inf for no hit within the lidar's reach
    position_m: np.ndarray  # true hit point (world)
    owner: np.ndarray  # person index, STATIC or GROUND; meaningless where distance is inf
    segment: np.ndarray  # the person's body segment hit, -1 otherwise
    local_m: np.ndarray  # the hit point in that segment's frame (zeros for non-person hits)


@jit
def _step_boxes(vel0, vel1, boxes0, boxes1, boxes2, dt, lo, hi):
    """Each person's box over a step (compiled): the boxes of its two end poses (``(n, 2, 3)``:
    lo, hi), widened by what the limbs may bulge out of them (see ``_LIMB_SPEED_FACTOR``) and
    joined with ``boxes2`` (Bullet: the pose its bodies stand in now) unless that is empty."""
    for j in range(lo.shape[0]):
        v = max(math.hypot(vel0[j, 0], vel0[j, 1]), math.hypot(vel1[j, 0], vel1[j, 1]))
        margin = _MARGIN_SLACK_M + (_LIMB_SPEED_FACTOR * v + _LIMB_SPEED_M_S) * dt / 4.0
        for c in range(3):
            lo[j, c] = min(boxes0[j, 0, c], boxes1[j, 0, c]) - margin
            hi[j, c] = max(boxes0[j, 1, c], boxes1[j, 1, c]) + margin
            if boxes2.shape[0]:
                lo[j, c] = min(lo[j, c], boxes2[j, 0, c])
                hi[j, c] = max(hi[j, c], boxes2[j, 1, c])


_NO_BOXES = np.zeros((0, 2, 3))


@jit
def _angular_margins_into(lo, hi, pivot, lever, out):
    """How far (rad) a ray's direction may lie outside each box's bounds seen from the pivot and
    still meet it (compiled): 0.01 rad, plus for a lever arm > 0 its parallax (rays start up to
    ``lever`` from the pivot: ``asin(lever / d)`` for a box ``d`` away, over ``cos`` of its
    steepest elevation for the azimuth); every ray (pi) where the ray's origin may be inside
    the box's reach."""
    for j in range(lo.shape[0]):
        if lever == 0.0:
            out[j] = _BOUNDS_SLACK_RAD
            continue
        g0 = max(lo[j, 0] - pivot[0], 0.0, pivot[0] - hi[j, 0])
        g1 = max(lo[j, 1] - pivot[1], 0.0, pivot[1] - hi[j, 1])
        g2 = max(lo[j, 2] - pivot[2], 0.0, pivot[2] - hi[j, 2])
        d = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
        if d <= lever:
            out[j] = math.pi
            continue
        steep = max(abs(lo[j, 2] - pivot[2]), abs(hi[j, 2] - pivot[2]))
        parallax = math.asin(lever / d)
        cos_el = math.cos(min(math.atan2(steep, max(math.hypot(g0, g1), 1e-9)) + parallax, 1.5))
        out[j] = _BOUNDS_SLACK_RAD + parallax / max(cos_el, 1e-3)


@jit
def _plan_slots(times, candidates, period, may):
    """The pose slots of a step's candidate rays (in firing order): ``run_start`` (R + 1: run r
    is candidates ``run_start[r]:run_start[r + 1]``), ``run_slot`` (R: the slot's number,
    ``floor(t / period)``), and each run's people, those its rays may meet (``may``: people x
    candidates), as ``entry_start`` (R + 1) and ``entry_person`` (ascending within a run)."""
    n_people, m = may.shape
    run_start = np.empty(m + 1, dtype=np.int64)
    run_slot = np.empty(m, dtype=np.int64)
    r = 0
    for ii in range(m):
        slot = np.int64(math.floor(times[candidates[ii]] / period))
        if ii == 0 or slot != run_slot[r - 1]:
            run_start[r] = ii
            run_slot[r] = slot
            r += 1
    run_start[r] = m
    entry_start = np.empty(r + 1, dtype=np.int64)
    entry_person = np.empty(r * n_people, dtype=np.int64)
    e = 0
    for q in range(r):
        entry_start[q] = e
        for n in range(n_people):
            for ii in range(run_start[q], run_start[q + 1]):
                if may[n, ii]:
                    entry_person[e] = n
                    e += 1
                    break
    entry_start[r] = e
    return run_start[:r + 1], run_slot[:r], entry_start, entry_person[:e]


@jit
def _cast_scenery(origins, directions, max_range, ground, need_static, positions, matrices, kind, frame, size, bound,
                  plane_start, normals, offsets, dist, owner, segment):
    """The analytic cast's start (compiled): every ray against the plane ``z = 0`` (owner
    ``GROUND`` if ``ground``), then the rays ``need_static`` marks against the scenery's
    primitives (one body, ``positions``: ``(1, B, 3)``; none if ``B = 0``), nearer wins (owner
    ``STATIC``); ``segment`` is set to -1 (no person)."""
    k = len(dist)
    n_static = 0
    for i in range(k):
        dist[i] = np.inf
        owner[i] = STATIC
        segment[i] = -1
        dz = directions[i, 2]
        if dz < 0.0:
            t = origins[i, 2] / -dz
            if t <= max_range:
                dist[i] = t
                if ground:
                    owner[i] = GROUND
        if need_static[i]:
            n_static += 1
    if n_static == 0 or positions.shape[1] == 0:
        return
    rays = np.empty(n_static, dtype=np.int64)
    m = 0
    for i in range(k):
        if need_static[i]:
            rays[m] = i
            m += 1
    primitive = np.full(k, -1, dtype=np.int64)
    people_rays_module.cast_people(origins, directions, max_range, rays, np.ones((1, n_static), dtype=np.bool_),
                                   positions, matrices, _UNIT_SCALE, kind, frame, size, bound, plane_start, normals,
                                   offsets, dist, np.full(k, -1, dtype=np.int64), primitive, _ONE)
    for i in rays:
        if primitive[i] >= 0:
            owner[i] = STATIC


class SensingWorld:
    """Scene, people, ray casting and camera rendering in one PyBullet client.

    :param device: the scanner's configuration (lidar range, head, camera).
    :param pose_period_s: how often people's poses are refreshed while casting.
    :param render_gui: open PyBullet's GUI (``render_mode="human"``).
    :param ray_model: ``analytic`` or ``bullet`` (see ``EnvConfig.ray_model``).
    :param render_workers: processes that share each camera frame, in column strips
        (:mod:`lidar_pitch_env.camera_strips`; 1: this process renders it whole).
    :param camera_ground: ``analytic`` (the ground drawn in closed form, hidden from the
        renderer: :mod:`lidar_pitch_env.camera`) or ``render`` (TinyRenderer draws it).
    """

    def __init__(self, device: DeviceConfig, pose_period_s: float, render_gui: bool = False,
                 ray_model: str = "bullet", render_workers: int = 1, camera_ground: str = "analytic") -> None:
        if ray_model not in RAY_MODELS:
            raise ValueError(f"ray_model: one of {', '.join(RAY_MODELS)}, got {ray_model!r}")
        if camera_ground not in CAMERA_GROUND_MODES:
            raise ValueError(f"camera_ground: one of {', '.join(CAMERA_GROUND_MODES)}, got {camera_ground!r}")
        self.device = device
        self.pose_period_s = pose_period_s
        self.ray_model = ray_model
        self._gui = render_gui
        self.client = connect(gui=render_gui)
        self._strips = None
        self._requested = None  # (pitch, time) of the frame the strip helpers are rendering
        if render_workers != 1:  # the client records what its mirrors must replay (a bad count raises)
            self._strips = StripRenderer(device.camera.width_px, device.camera.height_px, render_workers)
            self.client = MirroredClient(self.client)
        self.caster = RayCaster(self.client, device.lidar.range_max_m)
        self.camera = HeadCamera(device.camera, device.head)
        # the ground drawn in closed form: not in the GUI (it would vanish there) nor where a
        # frame's row could meet the ground's edge
        self._analytic_ground = camera_ground == "analytic" and not render_gui and self.camera.ground_fits()
        self._ground_layer: tuple | None = None  # (ground id, colour) once hidden, this episode
        self._ground_checked = False
        self.people: list[Person] = []
        self.lighting = DEFAULT_LIGHTING
        self._owner_of_body = np.full(1, STATIC, dtype=np.int64)
        self._segment_of_body = np.full(1, -1, dtype=np.int64)
        self._static_mask: AngularMask | None = None
        self._pose_cache: dict[float, list] = {}
        self._bank = PoseBank([])
        self._applied: list = []
        self.pivot_m = np.array([0.0, 0.0, device.head.pivot_height_m])
        self._pivot = self.pivot_m.tolist()
        self._lever_m = float(np.linalg.norm(device.head.lidar_offset_m))
        self._shape_scales = np.zeros(0)
        self._static = None  # the scenery as primitives (ray_model="analytic")

    # -- episode ----------------------------------------------------------------------------
    def reset(self, scenario: ScenarioConfig, rng: np.random.Generator) -> None:
        """Rebuild the world for an episode (a fresh simulation: nothing carries over)."""
        c = self.client
        c.resetSimulation()
        if self._gui:
            c.configureDebugVisualizer(pb.COV_ENABLE_GUI, 0)  # the 3D view only, no side panels
        scene_rng, people_rng, look_rng = rng.spawn(3)
        scenery = build_scene(scenario.scene, c, scene_rng)
        self.caster.ground_id = scenery.ground_id
        self._ground_layer, self._ground_checked = None, False
        self.people = [Person(cfg, np.random.default_rng(people_rng.integers(2**63))) for cfg in scenario.people]
        self._pose_cache: dict[float, list] = {}
        self._bank = PoseBank(self.people)
        for person in self.people:
            person.spawn(c)
        if self.ray_model == "analytic":
            self._static = _static_table(c, scenery.obstacle_ids)
        self._applied = self._bank.poses(None, 0.0)  # the pose each person's bodies hold
        for person, pose in zip(self.people, self._applied):
            person.apply(pose)
        self.lighting = random_lighting(look_rng) if scenario.randomize_appearance else DEFAULT_LIGHTING
        # body id -> owner (person index / STATIC / GROUND)
        n_bodies = max([c.getBodyUniqueId(i) for i in range(c.getNumBodies())] + [0]) + 1
        owner = np.full(n_bodies, STATIC, dtype=np.int64)
        owner[scenery.ground_id] = GROUND
        segment = np.full(n_bodies, -1, dtype=np.int64)
        for k, person in enumerate(self.people):
            owner[list(person.body_ids)] = k
            segment[list(person.body_ids)] = np.arange(len(person.body_ids))
        self._owner_of_body = owner
        self._segment_of_body = segment  # body id -> the person's segment (Person.segment_of)
        self._shape_scales = np.array([p.shape_scale for p in self.people])
        # the static mask: every obstacle's angular bounds, widened for the lidar's lever arm
        lever = self._lever_m
        mask = AngularMask(self.pivot_m, margin_rad=math.asin(min(1.0, lever / 1.0)) if lever > 0 else 0.0)
        for body in scenery.obstacle_ids:
            lo, hi = c.getAABB(body)
            if self._nearest_distance(np.asarray(lo), np.asarray(hi)) <= self.device.lidar.range_max_m:
                mask.add_box(np.asarray(lo), np.asarray(hi))
        self._static_mask = mask

    def _nearest_distance(self, lo: np.ndarray, hi: np.ndarray) -> float:
        d = np.maximum(np.maximum(lo - self.pivot_m, 0.0), self.pivot_m - hi)
        return float(np.linalg.norm(d))

    def poses(self, t_s: float) -> list:
        """Every person's pose at ``t_s``; the last few times are cached (a step's end pose is
        the next step's start pose, and the info's ground truth)."""
        return self.pose_batch(t_s).poses

    @property
    def pose_bank(self) -> PoseBank:
        """This episode's :class:`~lidar_pitch_env.people.person.PoseBank` of :attr:`people`."""
        return self._bank

    def pose_batch(self, t_s: float) -> PoseBatch:
        """:meth:`poses` with their arrays and boxes (:class:`~lidar_pitch_env.people.person.PoseBatch`)."""
        cache = self._pose_cache
        if t_s not in cache:
            if len(cache) >= 4:
                cache.pop(next(iter(cache)))
            cache[t_s] = self._bank.batch(None, t_s)
        return cache[t_s]

    def _pose_some(self, who: list[int], t_s: float) -> dict[int, object]:
        """Pose the people ``who`` at ``t_s`` in PyBullet; return their poses by index."""
        people = self.people
        posed = self._bank.poses(who, t_s)
        for j, pose in zip(who, posed):
            now = self._applied[j]  # a standing person's bodies are where they should be already
            if not (np.array_equal(now.positions, pose.positions) and np.array_equal(now.orientations, pose.orientations)):
                people[j].apply(pose)
            self._applied[j] = pose
        return dict(zip(who, posed))

    # -- rays -------------------------------------------------------------------------------
    def cast(self, times_s: np.ndarray, origins: np.ndarray, directions: np.ndarray, t0_s: float, t1_s: float,
             cull: bool = True) -> RayHits:
        """Cast rays fired at ``times_s`` (within ``[t0, t1)``), meeting people as they are then.

        ``cull=False`` sends every ray to Bullet in its pose slot: the reference the culled
        path must reproduce (tests and benchmarks only).
        """
        k = len(times_s)
        az, el = direction_angles(directions)
        need_static = self._static_mask.contains(az, el)
        batch0 = self.pose_batch(t0_s)
        batch1 = self.pose_batch(t1_s)
        bullet_people = self.ray_model == "bullet"
        if bullet_people:
            fill_aabbs(self._applied)
        # A ray may meet a person if it passes the box that holds the person over the step, or
        # (Bullet) the box of the pose the person's bodies stand in now (left from an earlier
        # batch): every other ray provably misses that person, whatever pose its bodies hold.
        dt = t1_s - t0_s
        n = len(self.people)
        masks = np.zeros((n, k), dtype=bool)  # ray may meet person j
        if n:  # every person's box over the step, all people at once
            lo, hi = np.empty((n, 3)), np.empty((n, 3))
            boxes2 = np.array([p.aabb for p in self._applied]) if bullet_people else _NO_BOXES
            _step_boxes(batch0.velocity, batch1.velocity, batch0.boxes, batch1.boxes, boxes2, dt, lo, hi)
            margins = np.empty(n)
            _angular_margins_into(lo, hi, self.pivot_m, self._lever_m, margins)
            boxes_masks(az, el, lo, hi, self.pivot_m, margins, masks)
        person_rays = masks.any(axis=0)
        if not cull:
            person_rays[:] = True
            masks[:] = True
            need_static = np.ones(k, dtype=bool)
        if not bullet_people:
            return self._cast_analytic(times_s, origins, directions, t0_s, t1_s, need_static, masks, person_rays)
        body = np.full(k, NO_HIT, dtype=np.int64)
        link = np.full(k, NO_HIT, dtype=np.int64)
        frac = np.full(k, np.inf)
        # Bullet batches: one per pose slot of the rays that may meet a person. In each, the
        # people those rays may meet are posed at the slot's centre; the others keep their
        # bodies where they are, which no ray of the batch can reach (its masks say so). The
        # rays that may meet only static bodies join the first batch: they provably miss every
        # person in any pose within the step, so its pose is as good.
        static_only = need_static & ~person_rays
        batches: list[tuple[np.ndarray, dict]] = []  # (rays, the poses of the people they may meet)
        if person_rays.any():
            slot = np.floor(times_s / self.pose_period_s).astype(np.int64)
            for n, s in enumerate(np.unique(slot[person_rays]).tolist()):
                sel = person_rays & (slot == s)
                who = np.flatnonzero(masks[:, sel].any(axis=1)).tolist()
                if n == 0:
                    sel |= static_only
                t_pose = min(max((s + 0.5) * self.pose_period_s, t0_s), t1_s)
                idx = np.flatnonzero(sel)
                batches.append((idx, self._pose_some(who, t_pose)))
                self._bullet_into(idx, origins, directions, body, link, frac)
        elif static_only.any():
            self._bullet_into(np.flatnonzero(static_only), origins, directions, body, link, frac)
        # every other ray meets the ground (z = 0) or nothing: answered analytically
        dist = frac * self.caster.max_range_m
        self.caster.ground_into(~(need_static | person_rays), origins, directions, body, dist)
        self.caster.rays_total += k
        position = hit_points(origins, directions, dist)
        hit = body >= 0
        owner = np.full(k, STATIC, dtype=np.int64)
        owner[hit] = self._owner_of_body[body[hit]]
        segment = np.full(k, -1, dtype=np.int64)
        local = np.zeros((k, 3))
        if (owner >= 0).any():
            for idx, posed in batches:  # each hit into its segment's frame, at the pose it met
                hit_idx = idx[owner[idx] >= 0]
                if not len(hit_idx):
                    continue
                own = owner[hit_idx]
                seg = self._segment_of_body[body[hit_idx]]
                met = np.unique(own).tolist()
                row = np.zeros(len(self.people), dtype=np.int64)
                row[met] = np.arange(len(met))
                r = row[own]
                origin = np.stack([posed[j].positions for j in met])[r, seg]
                frame = np.stack([posed[j].matrices for j in met])[r, seg]
                segment[hit_idx] = seg
                local[hit_idx] = _to_local(position[hit_idx], origin, frame)
        return RayHits(dist, position, owner, segment, local)

    def _cast_analytic(self, times_s, origins, directions, t0_s, t1_s, need_static, masks, person_rays) -> RayHits:
        """:meth:`cast` with every body met in closed form (:mod:`lidar_pitch_env.people.rays`).

        Every ray meets the plane ``z = 0`` (the ground's top face); the rays the static mask
        passes meet the scenery's primitives, which win where nearer; then each pose slot's rays
        that may meet a person are intersected with those people's primitives at the slot's
        centre pose, and a person nearer than the scenery wins. PyBullet is not called.
        """
        k = len(times_s)
        caster = self.caster
        dist, owner, segment = np.empty(k), np.empty(k, dtype=np.int64), np.empty(k, dtype=np.int64)
        positions, matrices, table = self._static if self._static is not None else _NO_SCENERY
        _cast_scenery(origins, directions, caster.max_range_m, caster.ground_id >= 0, need_static, positions, matrices,
                      *table, dist, owner, segment)
        caster.rays_total += k
        candidates = np.flatnonzero(person_rays)
        entry = np.full(k, -1, dtype=np.int64)  # the pose entry (below) a ray's hit met
        if len(candidates):
            # rays come in firing order, so each pose slot's candidates are one contiguous run;
            # each run's people (those its rays may meet) are posed at the slot's centre, all
            # slots' poses in one batch ("entries"), all runs cast in one compiled loop
            may = np.ascontiguousarray(masks[:, candidates])
            run_start, run_slot, entry_start, entry_person = _plan_slots(times_s, candidates, self.pose_period_s, may)
            t_runs = [min(max((s + 0.5) * self.pose_period_s, t0_s), t1_s) for s in run_slot.tolist()]
            counts = np.diff(entry_start)
            _, all_positions, orientations, _, _ = self._bank.arrays(entry_person, np.repeat(t_runs, counts))
            all_matrices = quat.matrices(orientations)
            people_rays_module.cast_slots(
                origins, directions, caster.max_range_m, candidates, run_start, entry_start, entry_person, may,
                all_positions, all_matrices, self._shape_scales, *people_rays_module.shape_table(), dist, owner,
                segment, entry)
        position = hit_points(origins, directions, dist)
        local = np.zeros((k, 3))
        hit = np.flatnonzero(entry >= 0)
        if len(hit):  # each hit into its segment's frame, at the pose it met
            e, seg = entry[hit], segment[hit]
            local[hit] = _to_local(position[hit], all_positions[e, seg], all_matrices[e, seg])
        return RayHits(dist, position, owner, segment, local)

    def _bullet_into(self, idx, origins, directions, body, link, frac) -> None:
        b, lk, f = self.caster.bullet(origins[idx], directions[idx])
        body[idx], link[idx], frac[idx] = b, lk, f

    # -- camera -----------------------------------------------------------------------------
    def request_frame(self, pitch_rad: float, t_s: float) -> None:
        """Start the camera strip helpers on the frame at a pitch and time (``render_workers`` > 1;
        nothing otherwise), so that they render while this process casts the step's rays; the
        :meth:`render_camera` of the same pitch and time then finishes it."""
        if self._strips is not None:
            self._submit_frame(pitch_rad, t_s)

    def _ground(self, pitch_rad: float) -> tuple | None:
        """The ``ground`` of a frame at a pitch (``HeadCamera.ground_frame``), or ``None`` when the
        renderer draws the ground. At an episode's first frame the ground's colour is read and
        the ground hidden from the renderer (a recorded call: the strip helpers' mirrors follow)."""
        if not self._analytic_ground:
            return None
        if not self._ground_checked:
            self._ground_checked = True
            ground = self.caster.ground_id
            if ground >= 0:
                colour = probe_ground_colour(self.client, ground, self.lighting)
                if colour is not None:
                    rgba = list(self.client.getVisualShapeData(ground)[0][7])
                    self.client.changeVisualShape(ground, -1, rgbaColor=rgba[:3] + [0.0])
                    self._ground_layer = (ground, colour)
        if self._ground_layer is None:
            return None
        return self.camera.ground_frame(pitch_rad, self._ground_layer)

    def _submit_frame(self, pitch_rad: float, t_s: float) -> None:
        """Send the strip helpers the frame at a pitch and time: every person's bodies posed then."""
        poses = self.poses(t_s)
        if self.people:
            ids = np.concatenate([np.asarray(p.body_ids, dtype=np.int64) for p in self.people])
            positions = np.concatenate([pose.positions for pose in poses])
            orientations = np.concatenate([pose.orientations for pose in poses])
        else:
            ids, positions, orientations = np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 4))
        ground = self._ground(pitch_rad)
        self._strips.submit(self.client, ids, positions, orientations, self.camera.view_matrix(pitch_rad),
                            self.camera.projection, self.lighting, ground)
        self._requested = (pitch_rad, t_s)

    def render_camera(self, pitch_rad: float, t_s: float) -> tuple[np.ndarray, list[list[float] | None]]:
        """The head camera's image at a pitch and time, and each person's ground-truth box."""
        poses = self.poses(t_s)
        for person, pose in zip(self.people, poses):
            person.apply(pose)
        self._applied = list(poses)
        if self._strips is None:
            rgb, seg = self.camera.render(self.client, pitch_rad, self.lighting, self._ground(pitch_rad))
        else:
            if self._requested != (pitch_rad, t_s):  # not asked for ahead (or for another frame)
                self._submit_frame(pitch_rad, t_s)
            self._requested = None
            rgb, seg = self._strips.collect(self.client)
        return rgb, self.camera.boxes_from_mask(seg, self._owner_of_body, len(self.people))

    def close(self) -> None:
        """Disconnect and stop any camera strip helpers (safe to call twice)."""
        if self._strips is not None:
            self._strips.close()
        if self.client is not None:
            try:
                self.client.disconnect()
            except pb.error:
                pass
            self.client = None
