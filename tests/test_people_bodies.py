"""People's bodies for the lidar: rays hit without gaps, shoulder width and torso depth, height scaling,
PyBullet bodies on the pose, local frames, spawn and remove, static for the physics, client resets."""

from __future__ import annotations

import resource

import numpy as np
import pybullet_data
import pytest

from lidar_pitch_env.config import PersonConfig
from lidar_pitch_env.people import SEGMENT, SEGMENT_NAMES, Person
from lidar_pitch_env.people.body import SKELETON_HEIGHT_M, build_shapes, person_skeleton

HEIGHT_M = 1.75


def standing(pybullet_client, height_m: float = HEIGHT_M, x_m: float = 4.0) -> Person:
    """A person standing at ``(x_m, 0)``, facing the scanner (heading 180 deg: right side at +y)."""
    cfg = PersonConfig(motion="static", speed_m_s=0.0, heading_deg=180.0, start_xy_m=(x_m, 0.0), height_m=height_m)
    person = Person(cfg, np.random.default_rng(0))
    person.spawn(pybullet_client)
    return person


def cast(pybullet_client, start: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One ``rayTestBatch``: body ids, link indices and hit points (NaN where nothing was hit)."""
    hits = pybullet_client.rayTestBatch(np.asarray(start).tolist(), np.asarray(end).tolist())
    body = np.array([h[0] for h in hits])
    link = np.array([h[1] for h in hits])
    pos = np.array([h[3] for h in hits], dtype=float)
    pos[body < 0] = np.nan
    return body, link, pos


def surface_points(person: Person, pose) -> np.ndarray:
    """Extreme points of every collision shape (hull vertices, box corners, capsule ends), world."""
    scale = person.height_m / SKELETON_HEIGHT_M
    segments, points = [], []
    for s, shape in enumerate(build_shapes(person_skeleton())):
        c = shape.frame_position
        if shape.kind == "hull":
            local = c + shape.vertices
        elif shape.kind == "box":
            local = c + shape.half_extents * np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
        else:
            ends = [c + [0.0, 0.0, dz] for dz in (-0.5 * shape.length, 0.5 * shape.length)]
            local = np.array([e + shape.radius * d for e in ends for d in np.vstack([np.eye(3), -np.eye(3)])])
        segments.append(np.full(len(local), s))
        points.append(scale * local)
    return person.to_world(pose, np.concatenate(segments), np.concatenate(points))


def test_ray_columns_hit_the_body_without_gaps(pybullet_client, keypoints):
    """Vertical columns of rays (2 cm apart, one batch) find the body from the sole to the head.

    A person 1.75 m tall stands 4 m in front of the scanner, facing it. Rays run along +x:

    * the centre line (y = 0) from 0.50 H (just above the crotch, ~0.48 H) to 0.98 H hits the
      pelvis, torso, neck and head at every height; below 0.40 H it passes between the legs;
      above the head (1.02 H) it misses;
    * each leg's line (the ankle's y) from 0.02 m to 0.80 H (chest height) hits that leg's foot,
      shin and thigh, then the pelvis and torso, at every height.
    """
    person = standing(pybullet_client)
    pose = person.pose(0.0)
    kp = keypoints(pose)
    h = HEIGHT_M
    columns = {
        "centre": (0.0, np.arange(0.50 * h, 0.98 * h, 0.02)),
        "centre_low": (0.0, np.arange(0.04, 0.40 * h, 0.02)),
        "above": (0.0, np.array([1.02 * h, 1.05 * h])),
        "right_leg": (kp["right_ankle"][1], np.arange(0.02, 0.80 * h, 0.02)),
        "left_leg": (kp["left_ankle"][1], np.arange(0.02, 0.80 * h, 0.02)),
    }
    assert kp["right_ankle"][1] > 0.05 > -0.05 > kp["left_ankle"][1]  # facing -x: right at +y
    start = np.concatenate([np.c_[np.zeros_like(z), np.full_like(z, y), z] for y, z in columns.values()])
    end = start + [8.0, 0.0, 0.0]
    body, link, pos = cast(pybullet_client, start, end)
    segment = person.segment_of(body, link)
    i = 0
    for name, (_, z) in columns.items():
        seg, hit = segment[i : i + len(z)], pos[i : i + len(z)]
        i += len(z)
        if name in ("centre_low", "above"):
            assert np.all(seg == -1), f"{name}: unexpected hits at z = {z[seg >= 0]}"
            continue
        assert np.all(seg >= 0), f"{name}: gaps at z = {z[seg < 0]}"
        assert np.all((hit[:, 0] > 3.78) & (hit[:, 0] < 3.97)), f"{name}: front surface at x = {hit[:, 0]}"
        if name.endswith("_leg"):
            side = name.removesuffix("_leg")
            legs = {SEGMENT[f"{side}_{part}"] for part in ("thigh", "shin", "foot")}
            assert set(seg[z < 0.45 * h].tolist()) <= legs
    centre = segment[: len(columns["centre"][1])]
    assert {SEGMENT[n] for n in ("pelvis", "torso", "head")} <= set(centre.tolist())


def test_shoulder_width_and_torso_depth(pybullet_client, keypoints):
    """Horizontal rays: bideltoid breadth 0.40-0.50 m, chest depth 0.20-0.30 m (1.75 m tall)."""
    person = standing(pybullet_client)
    kp = keypoints(person.pose(0.0))
    z_shoulder = kp["right_shoulder"][2] - 0.05  # the deltoids, 5 cm below the shoulder joints
    xs = 4.0 + np.arange(-0.15, 0.151, 0.01)
    start = np.c_[xs, np.full_like(xs, -1.0), np.full_like(xs, z_shoulder)]
    _, _, from_right = cast(pybullet_client, start, start + [0.0, 2.0, 0.0])
    _, _, from_left = cast(pybullet_client, start + [0.0, 2.0, 0.0], start)
    width = np.nanmax(from_left[:, 1]) - np.nanmin(from_right[:, 1])
    assert 0.40 <= width <= 0.50
    assert width == pytest.approx(person.shoulder_width_m, abs=0.02)
    assert person.silhouette_area_m2 == pytest.approx(HEIGHT_M * person.shoulder_width_m)

    ys = np.arange(-0.05, 0.051, 0.01)
    start = np.c_[np.full_like(ys, 3.0), ys, np.full_like(ys, 0.72 * HEIGHT_M)]
    _, _, front = cast(pybullet_client, start, start + [2.0, 0.0, 0.0])
    _, _, back = cast(pybullet_client, start + [2.0, 0.0, 0.0], start)
    depth = np.nanmax(back[:, 0]) - np.nanmin(front[:, 0])
    assert 0.20 <= depth <= 0.30


@pytest.mark.parametrize("height_m", [1.55, 1.95])
def test_height_scaling(pybullet_client, height_m, keypoints, sole_z):
    """Standing, the top of the head is at ``height_m``: in the pose and for a ray from above."""
    person = standing(pybullet_client, height_m=height_m)
    pose = person.pose(0.0)
    top = keypoints(pose)["head_top"]
    assert top[2] == pytest.approx(height_m, abs=0.01)
    assert pose.aabb[1][2] == pytest.approx(height_m + 0.03, abs=0.01)
    assert min(sole_z(person, pose)) == pytest.approx(0.0, abs=1e-6)
    _, _, hit = cast(pybullet_client, [[top[0], top[1], 3.0]], [[top[0], top[1], 0.5]])
    assert hit[0, 2] == pytest.approx(height_m, abs=0.01)
    assert person.shoulder_width_m == pytest.approx(0.26 * height_m, abs=0.01)


def test_pybullet_bodies_sit_on_the_pose(pybullet_client):
    """After apply(), PyBullet's bodies are at the pose's segment frames (also mid-blend)."""
    cfg = PersonConfig(motion="stop_and_go", speed_m_s=3.0, go_s=1.0, stop_s=1.0, start_xy_m=(5.0, 0.0))
    person = Person(cfg, np.random.default_rng(2))
    person.spawn(pybullet_client)
    assert len(person.body_ids) == len(SEGMENT_NAMES)
    for t in (0.0, 0.37, 1.0, 1.3, 1.45, 1.6, 2.2):  # walking, slowing (blends), standing, starting
        pose = person.pose(t)
        person.apply(pose)
        for s, body in enumerate(person.body_ids):
            p, q = pybullet_client.getBasePositionAndOrientation(body)
            np.testing.assert_allclose(p, pose.positions[s], atol=1e-9, err_msg=f"t={t} {SEGMENT_NAMES[s]}")
            assert abs(np.dot(q, pose.orientations[s])) == pytest.approx(1.0, abs=1e-9)
        lo, hi = pose.aabb
        points = surface_points(person, pose)
        assert np.all(points >= lo + 0.02) and np.all(points <= hi - 0.02)  # aabb: the shapes + 3 cm
        assert np.all(points.min(axis=0) < lo + 0.06) and np.all(points.max(axis=0) > hi - 0.06)  # and not loose


def test_local_frames_round_trip_and_hits_lie_on_their_segments(pybullet_client):
    cfg = PersonConfig(motion="line", speed_m_s=1.4, heading_deg=100.0, start_xy_m=(4.5, -0.5), height_m=1.8)
    person = Person(cfg, np.random.default_rng(8))
    person.spawn(pybullet_client)
    pose = person.pose(0.4)
    person.apply(pose)
    # a fan of rays from the scanner across the body
    y, z = np.meshgrid(np.linspace(-1.0, 0.2, 25), np.linspace(0.05, 1.85, 40))
    end = np.c_[np.full(y.size, 8.0), y.ravel() * 8.0 / 4.5, z.ravel()]
    start = np.c_[np.zeros(y.size), np.zeros(y.size), z.ravel()]
    body, link, hit = cast(pybullet_client, start, end)
    seg = person.segment_of(body, link)
    mine = seg >= 0
    assert mine.sum() > 100 and np.all(np.isin(body[mine], person.body_ids))
    np.testing.assert_array_equal(np.array(person.body_ids)[seg[mine]], body[mine])
    local = person.to_local(pose, seg[mine], hit[mine])
    np.testing.assert_allclose(person.to_world(pose, seg[mine], local), hit[mine], atol=1e-9)
    # each hit lies on its own segment's surface (capsules: at the radius from the axis)
    scale = person.height_m / SKELETON_HEIGHT_M
    shapes = build_shapes(person_skeleton())
    checked = 0
    for s, p in zip(seg[mine], local, strict=True):
        shape = shapes[s]
        if shape.kind != "capsule":
            continue
        c = scale * shape.frame_position
        half = 0.5 * scale * shape.length
        axis_z = np.clip(p[2] - c[2], -half, half)
        distance = np.linalg.norm(p - (c + [0.0, 0.0, axis_z]))
        assert distance == pytest.approx(scale * shape.radius, abs=0.003)
        checked += 1
    assert checked > 20
    # the same body points 0.1 s later have moved with the person
    later = person.to_world(person.pose(0.5), seg[mine], local)
    torso = seg[mine] == SEGMENT["torso"]
    moved = (later[torso] - hit[mine][torso]).mean(axis=0)
    np.testing.assert_allclose(moved[:2], 0.1 * pose.velocity[:2], atol=0.03)
    # hits on other bodies are not this person's
    others = np.array([max(person.body_ids) + 1, min(person.body_ids) - 1, -1])
    np.testing.assert_array_equal(person.segment_of(others, np.full(3, -1)), [-1, -1, -1])
    with pytest.raises(ValueError, match="segments"):
        person.to_local(pose, np.array([len(SEGMENT_NAMES)]), np.zeros((1, 3)))


def test_spawn_and_remove_leave_no_bodies(pybullet_client):
    pybullet_client.setAdditionalSearchPath(pybullet_data.getDataPath())
    pybullet_client.loadURDF("plane.urdf")
    n = pybullet_client.getNumBodies()
    people = [Person(PersonConfig(height_m=1.7), np.random.default_rng(k)) for k in range(3)]
    for _ in range(4):
        for p in people:
            p.spawn(pybullet_client)
        assert pybullet_client.getNumBodies() == n + 3 * len(SEGMENT_NAMES)
        for p in people:
            p.remove()
        assert pybullet_client.getNumBodies() == n
    people[0].remove()  # twice is fine
    assert people[0].body_ids == ()
    with pytest.raises(ValueError, match="spawn"):
        people[0].apply(people[0].pose(0.0))


def test_people_are_static_for_the_physics(pybullet_client):
    """Mass 0: stepping the physics neither moves a person nor makes contacts with the ground."""
    pybullet_client.setAdditionalSearchPath(pybullet_data.getDataPath())
    plane = pybullet_client.loadURDF("plane.urdf")
    pybullet_client.setGravity(0.0, 0.0, -9.81)
    person = Person(PersonConfig(motion="line", speed_m_s=1.2, start_xy_m=(4.0, 0.0)), np.random.default_rng(9))
    person.spawn(pybullet_client)
    pose = person.pose(0.3)
    person.apply(pose)
    for _ in range(5):
        pybullet_client.stepSimulation()
    for s, body in enumerate(person.body_ids):
        assert pybullet_client.getContactPoints(bodyA=body, bodyB=plane) == ()
        np.testing.assert_allclose(pybullet_client.getBasePositionAndOrientation(body)[0], pose.positions[s], atol=1e-9)
    z = np.arange(0.90, 1.70, 0.05)
    start = np.c_[np.zeros_like(z), np.full_like(z, pose.positions[0][1]), z]
    body, link, _ = cast(pybullet_client, start, start + [8.0, 0.0, 0.0])
    assert np.all(person.segment_of(body, link) >= 0)  # rays still hit


def test_spawn_after_a_client_reset_rebuilds_the_shapes(pybullet_client):
    """Shapes are cached per pybullet_client; a resetSimulation() makes the cache stale, which spawn detects."""
    old = standing(pybullet_client)
    pybullet_client.resetSimulation()
    pybullet_client.setAdditionalSearchPath(pybullet_data.getDataPath())
    plane = pybullet_client.loadURDF("plane.urdf")  # may reuse one of the old person's body ids
    old.remove()  # must not remove the plane
    assert pybullet_client.getNumBodies() == 1 and pybullet_client.getBodyUniqueId(0) == plane
    person = standing(pybullet_client)
    z = np.arange(0.90, 1.70, 0.05)
    start = np.c_[np.zeros_like(z), np.zeros_like(z), z]
    body, link, _ = cast(pybullet_client, start, start + [8.0, 0.0, 0.0])
    assert np.all(person.segment_of(body, link) >= 0)


@pytest.mark.slow  # many client resets
def test_respawning_after_client_resets_does_not_grow_memory(pybullet_client):
    """PyBullet keeps the mesh lists it is handed; spawning reuses them instead of leaking."""
    person = Person(PersonConfig(height_m=1.72), np.random.default_rng(0))
    rss = []
    for k in range(120):
        pybullet_client.resetSimulation()
        person.spawn(pybullet_client)
        if k in (20, 119):
            rss.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    assert rss[1] - rss[0] < 2_000  # kB (fresh lists would leak about 100 kB a cycle)
