"""People: motion-captured gait, a body without gaps, motion patterns, PyBullet bodies."""

from __future__ import annotations

import math
import resource

import numpy as np
import pybullet_data
import pytest

from lidar_pitch_env.bullet import connect
from lidar_pitch_env.bullet import pybullet as pb
from lidar_pitch_env.config import PersonConfig
from lidar_pitch_env.people import KEYPOINT_NAMES, SEGMENT, SEGMENT_NAMES, Person, make_people
from lidar_pitch_env.people import _quat as quat
from lidar_pitch_env.people.body import SKELETON_HEIGHT_M, build_shapes, person_skeleton
from lidar_pitch_env.people.clips import CLIP_FILES, MOTIONS_DIR, _decode, load_clip, read_frames
from lidar_pitch_env.people.skeleton import CLIP_LINKS, URDF_PATH, load_skeleton

HEIGHT_M = 1.75


@pytest.fixture
def client():
    c = connect()
    yield c
    c.disconnect()


def standing(client, height_m: float = HEIGHT_M, x_m: float = 4.0) -> Person:
    """A person standing at ``(x_m, 0)``, facing the scanner (heading 180 deg: right side at +y)."""
    cfg = PersonConfig(motion="static", speed_m_s=0.0, heading_deg=180.0, start_xy_m=(x_m, 0.0), height_m=height_m)
    person = Person(cfg, np.random.default_rng(0))
    person.spawn(client)
    return person


def cast(client, start: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One ``rayTestBatch``: body ids, link indices and hit points (NaN where nothing was hit)."""
    hits = client.rayTestBatch(np.asarray(start).tolist(), np.asarray(end).tolist())
    body = np.array([h[0] for h in hits])
    link = np.array([h[1] for h in hits])
    pos = np.array([h[3] for h in hits], dtype=float)
    pos[body < 0] = np.nan
    return body, link, pos


def keypoints(pose) -> dict[str, np.ndarray]:
    return dict(zip(KEYPOINT_NAMES, pose.keypoints, strict=True))


def sole_z(person: Person, pose) -> tuple[float, float]:
    """Lowest sole corner of the right and of the left foot (m)."""
    foot = build_shapes(person_skeleton())[SEGMENT["right_foot"]]
    c, e = foot.frame_position, foot.half_extents
    corners = np.array([[c[0] + sx * e[0], c[1] + sy * e[1], c[2] - e[2]] for sx in (-1, 1) for sy in (-1, 1)])
    corners *= person.height_m / SKELETON_HEIGHT_M
    out = []
    for side in ("right_foot", "left_foot"):
        world = person.to_world(pose, np.full(4, SEGMENT[side]), corners)
        out.append(float(world[:, 2].min()))
    return out[0], out[1]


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


# -- the skeleton and the clips ---------------------------------------------------------------


def test_forward_kinematics_matches_pybullet_on_the_urdf(client):
    """Our numpy kinematics of the clip frames equal PyBullet's on humanoid.urdf (x 0.25, Z-up)."""
    skeleton = load_skeleton()
    frames = read_frames(MOTIONS_DIR / CLIP_FILES["walk"])
    _, root_pos, root_rot, joints = _decode(frames)
    pos, rot = skeleton.forward_kinematics(root_pos, root_rot, joints)
    body = client.loadURDF(str(URDF_PATH), globalScaling=0.25, useFixedBase=True, flags=pb.URDF_MAINTAIN_LINK_ORDER)
    y_up_in_z_up = np.array([math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4)])  # R_x(+90 deg)
    for k in (0, 13, 30):
        client.resetBasePositionAndOrientation(
            body, root_pos[k].tolist(), quat.multiply(root_rot[k], y_up_in_z_up).tolist()
        )
        col = 8
        for link in CLIP_LINKS:
            if skeleton.joint_types[link] == "revolute":
                client.resetJointState(body, link, frames[k, col])
                col += 1
            else:
                w, x, y, z = frames[k, col : col + 4]
                client.resetJointStateMultiDof(body, link, [x, y, z, w])
                col += 4
        for j in range(15):
            state = client.getLinkState(body, j, computeForwardKinematics=True)
            np.testing.assert_allclose(state[4], pos[k, j], atol=1e-5)
            assert abs(np.dot(state[5], quat.multiply(rot[k, j], y_up_in_z_up))) == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize(("name", "speed"), [("walk", 0.98), ("run", 3.56)])
def test_clips_are_closed_drift_free_loops(name, speed):
    clip = load_clip(name)
    assert clip.speed_m_s == pytest.approx(speed, abs=0.01)
    np.testing.assert_allclose(clip.root_position_m[-1], clip.root_position_m[0], atol=1e-12)
    assert abs(np.dot(clip.root_rotation[-1], clip.root_rotation[0])) == pytest.approx(1.0, abs=1e-9)
    # the forward drift is gone: surge and sway stay within a few cm of the mean path
    assert np.abs(clip.root_position_m[:, :2]).max() < 0.10


# -- the body the lidar sees --------------------------------------------------------------------


def test_ray_columns_hit_the_body_without_gaps(client):
    """Vertical columns of rays (2 cm apart, one batch) find the body from the sole to the head.

    A person 1.75 m tall stands 4 m in front of the scanner, facing it. Rays run along +x:

    * the centre line (y = 0) from 0.50 H (just above the crotch, ~0.48 H) to 0.98 H hits the
      pelvis, torso, neck and head at every height; below 0.40 H it passes between the legs;
      above the head (1.02 H) it misses;
    * each leg's line (the ankle's y) from 0.02 m to 0.80 H (chest height) hits that leg's foot,
      shin and thigh, then the pelvis and torso, at every height.
    """
    person = standing(client)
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
    body, link, pos = cast(client, start, end)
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


def test_shoulder_width_and_torso_depth(client):
    """Horizontal rays: bideltoid breadth 0.40-0.50 m, chest depth 0.20-0.30 m (1.75 m tall)."""
    person = standing(client)
    kp = keypoints(person.pose(0.0))
    z_shoulder = kp["right_shoulder"][2] - 0.05  # the deltoids, 5 cm below the shoulder joints
    xs = 4.0 + np.arange(-0.15, 0.151, 0.01)
    start = np.c_[xs, np.full_like(xs, -1.0), np.full_like(xs, z_shoulder)]
    _, _, from_right = cast(client, start, start + [0.0, 2.0, 0.0])
    _, _, from_left = cast(client, start + [0.0, 2.0, 0.0], start)
    width = np.nanmax(from_left[:, 1]) - np.nanmin(from_right[:, 1])
    assert 0.40 <= width <= 0.50
    assert width == pytest.approx(person.shoulder_width_m, abs=0.02)
    assert person.silhouette_area_m2 == pytest.approx(HEIGHT_M * person.shoulder_width_m)

    ys = np.arange(-0.05, 0.051, 0.01)
    start = np.c_[np.full_like(ys, 3.0), ys, np.full_like(ys, 0.72 * HEIGHT_M)]
    _, _, front = cast(client, start, start + [2.0, 0.0, 0.0])
    _, _, back = cast(client, start + [2.0, 0.0, 0.0], start)
    depth = np.nanmax(back[:, 0]) - np.nanmin(front[:, 0])
    assert 0.20 <= depth <= 0.30


@pytest.mark.parametrize("height_m", [1.55, 1.95])
def test_height_scaling(client, height_m):
    """Standing, the top of the head is at ``height_m``: in the pose and for a ray from above."""
    person = standing(client, height_m=height_m)
    pose = person.pose(0.0)
    top = keypoints(pose)["head_top"]
    assert top[2] == pytest.approx(height_m, abs=0.01)
    assert pose.aabb[1][2] == pytest.approx(height_m + 0.03, abs=0.01)
    assert min(sole_z(person, pose)) == pytest.approx(0.0, abs=1e-6)
    _, _, hit = cast(client, [[top[0], top[1], 3.0]], [[top[0], top[1], 0.5]])
    assert hit[0, 2] == pytest.approx(height_m, abs=0.01)
    assert person.shoulder_width_m == pytest.approx(0.26 * height_m, abs=0.01)


def test_pybullet_bodies_sit_on_the_pose(client):
    """After apply(), PyBullet's bodies are at the pose's segment frames (also mid-blend)."""
    cfg = PersonConfig(motion="stop_and_go", speed_m_s=3.0, go_s=1.0, stop_s=1.0, start_xy_m=(5.0, 0.0))
    person = Person(cfg, np.random.default_rng(2))
    person.spawn(client)
    assert len(person.body_ids) == len(SEGMENT_NAMES)
    for t in (0.0, 0.37, 1.0, 1.3, 1.45, 1.6, 2.2):  # walking, slowing (blends), standing, starting
        pose = person.pose(t)
        person.apply(pose)
        for s, body in enumerate(person.body_ids):
            p, q = client.getBasePositionAndOrientation(body)
            np.testing.assert_allclose(p, pose.positions[s], atol=1e-9, err_msg=f"t={t} {SEGMENT_NAMES[s]}")
            assert abs(np.dot(q, pose.orientations[s])) == pytest.approx(1.0, abs=1e-9)
        lo, hi = pose.aabb
        points = surface_points(person, pose)
        assert np.all(points >= lo + 0.02) and np.all(points <= hi - 0.02)  # aabb: the shapes + 3 cm
        assert np.all(points.min(axis=0) < lo + 0.06) and np.all(points.max(axis=0) > hi - 0.06)  # and not loose


# -- motion -----------------------------------------------------------------------------------


def test_line_walk_speed_heading_feet_and_ground():
    """Walking a line: the root advances at the speed, the body faces the way, feet alternate."""
    heading = math.radians(30.0)
    cfg = PersonConfig(motion="line", speed_m_s=1.3, heading_deg=30.0, start_xy_m=(5.0, -3.0), height_m=1.80)
    person = Person(cfg, np.random.default_rng(1))
    ts = np.arange(0.0, 6.0, 0.01)
    poses = [person.pose(float(t)) for t in ts]
    along = np.array([math.cos(heading), math.sin(heading), 0.0])
    roots = np.array([p.root_position for p in poses])
    advance = (roots[500] - roots[0]) @ along
    assert advance == pytest.approx(1.3 * 5.0, abs=0.05)
    assert np.abs((roots - roots[0])[:, :2] @ [-along[1], along[0]]).max() < 0.05  # no sideways drift
    np.testing.assert_allclose(poses[300].velocity, 1.3 * along, atol=1e-12)
    # facing: the pelvis' forward axis, averaged over the gait
    forward = np.array([quat.rotate(p.orientations[0], np.array([1.0, 0.0, 0.0])) for p in poses]).mean(axis=0)
    assert math.degrees(abs(math.atan2(forward[1], forward[0]) - heading)) < 8.0
    # feet alternate: right ankle ahead, then the left; two crossings per stride
    kp = [keypoints(p) for p in poses]
    lead = np.array([(k["right_ankle"] - k["left_ankle"]) @ along for k in kp])
    crossings = np.count_nonzero(np.diff(np.sign(lead)) != 0)
    stride_m = load_clip("walk").distance_m * 1.80 / SKELETON_HEIGHT_M
    assert crossings == pytest.approx(2 * 6.0 * 1.3 / stride_m, abs=1.5)
    assert lead.max() > 0.3 and lead.min() < -0.3
    # on the ground: the lowest sole touches 0, some foot is always down, each foot swings
    soles = np.array([sole_z(person, p) for p in poses])
    assert soles.min() == pytest.approx(0.0, abs=0.005)
    assert soles.min(axis=1).max() < 0.03
    assert soles[:, 0].max() > 0.05 and soles[:, 1].max() > 0.05
    head = np.array([k["head_top"][2] for k in kp])
    assert 0.93 * 1.80 < head.min() < head.max() < 1.80


def test_run_has_flight_phases_and_lands():
    cfg = PersonConfig(motion="line", speed_m_s=3.5, heading_deg=0.0, start_xy_m=(3.0, 0.0), height_m=1.75)
    person = Person(cfg, np.random.default_rng(4))  # gait "auto" runs above 2 m/s
    ts = np.arange(0.0, 2.0, 0.01)
    soles = np.array([sole_z(person, person.pose(float(t))) for t in ts]).min(axis=1)
    assert soles.min() == pytest.approx(0.0, abs=0.005)
    assert soles.max() > 0.04  # both feet off the ground
    assert person.pose(2.0).root_position[0] - person.pose(0.0).root_position[0] == pytest.approx(7.0, abs=0.1)


def test_stop_and_go_stops_stands_and_resumes():
    cfg = PersonConfig(motion="stop_and_go", speed_m_s=1.5, heading_deg=0.0, go_s=2.0, stop_s=1.5, height_m=1.70)
    person = Person(cfg, np.random.default_rng(5))
    assert np.linalg.norm(person.pose(1.0).velocity) == pytest.approx(1.5)
    stopped = [person.pose(t) for t in (3.0, 3.2, 3.4)]  # stopping takes 1.5 / 2 = 0.75 s
    for p in stopped:
        assert np.linalg.norm(p.velocity) == 0.0
        assert keypoints(p)["head_top"][2] == pytest.approx(1.70, abs=0.01)  # standing upright
        np.testing.assert_array_equal(p.positions, stopped[0].positions)
    assert np.linalg.norm(person.pose(4.5).velocity) == pytest.approx(1.5)


def test_random_motion_stays_in_bounds():
    cfg = PersonConfig(motion="random", speed_m_s=1.5, segment_s=2.0, start_range_m=(4.0, 8.0))
    person = Person(cfg, np.random.default_rng(6))
    samples = np.array([person.path.sample(float(t)) for t in np.arange(0.0, 40.0, 0.05)])
    speed, heading = samples[:, 3], samples[:, 2]
    assert speed.max() <= 1.5 + 1e-12 and speed.min() >= 0.4 * 1.5 - 1e-12
    assert np.abs(np.diff(heading)).max() / 0.05 <= math.radians(90.0) + 1e-9  # turn-rate bound
    assert np.ptp(heading) > math.radians(60.0)  # it does turn
    assert np.hypot(samples[:, 0], samples[:, 1]).max() < 14.0


def test_static_person_faces_its_heading():
    cfg = PersonConfig(motion="static", speed_m_s=0.0, heading_deg=-45.0, heading_spread_deg=0.0, start_xy_m=(6.0, 1.0))
    person = Person(cfg, np.random.default_rng(7))
    a, b = person.pose(0.0), person.pose(10.0)
    np.testing.assert_array_equal(a.positions, b.positions)
    forward = quat.rotate(a.orientations[SEGMENT["torso"]], np.array([1.0, 0.0, 0.0]))
    assert math.degrees(math.atan2(forward[1], forward[0])) == pytest.approx(-45.0, abs=1.0)
    np.testing.assert_allclose(a.root_position[:2], [6.0, 1.0], atol=0.02)


# -- determinism ------------------------------------------------------------------------------


def test_same_seed_same_poses_in_any_query_order():
    cfg = PersonConfig(motion="random", speed_m_s=3.0, segment_s=1.5)  # height and start drawn
    a, b, other = (Person(cfg, np.random.default_rng(s)) for s in (11, 11, 12))
    times = [0.0, 3.3, 17.2, 9.1, 1.05, -0.4]
    assert a.height_m == b.height_m and a.colours == b.colours
    poses_b = {t: b.pose(t) for t in reversed(times)}  # b is asked in another order
    for t in times:
        pa, pb_ = a.pose(t), poses_b[t]
        np.testing.assert_array_equal(pa.positions, pb_.positions)
        np.testing.assert_array_equal(pa.orientations, pb_.orientations)
    assert other.height_m != a.height_m
    assert not np.array_equal(other.pose(3.3).positions, a.pose(3.3).positions)


def test_make_people_gives_each_its_own_stream():
    cfgs = (PersonConfig(), PersonConfig(motion="random"))
    first = make_people(cfgs, np.random.default_rng(3))
    again = make_people(cfgs + (PersonConfig(),), np.random.default_rng(3))
    assert [p.height_m for p in first] == [p.height_m for p in again[:2]]


# -- frames and hits --------------------------------------------------------------------------


def test_local_frames_round_trip_and_hits_lie_on_their_segments(client):
    cfg = PersonConfig(motion="line", speed_m_s=1.4, heading_deg=100.0, start_xy_m=(4.5, -0.5), height_m=1.8)
    person = Person(cfg, np.random.default_rng(8))
    person.spawn(client)
    pose = person.pose(0.4)
    person.apply(pose)
    # a fan of rays from the scanner across the body
    y, z = np.meshgrid(np.linspace(-1.0, 0.2, 25), np.linspace(0.05, 1.85, 40))
    end = np.c_[np.full(y.size, 8.0), y.ravel() * 8.0 / 4.5, z.ravel()]
    start = np.c_[np.zeros(y.size), np.zeros(y.size), z.ravel()]
    body, link, hit = cast(client, start, end)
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


# -- PyBullet lifecycle -----------------------------------------------------------------------


def test_spawn_and_remove_leave_no_bodies(client):
    client.setAdditionalSearchPath(pybullet_data.getDataPath())
    client.loadURDF("plane.urdf")
    n = client.getNumBodies()
    people = [Person(PersonConfig(height_m=1.7), np.random.default_rng(k)) for k in range(3)]
    for _ in range(4):
        for p in people:
            p.spawn(client)
        assert client.getNumBodies() == n + 3 * len(SEGMENT_NAMES)
        for p in people:
            p.remove()
        assert client.getNumBodies() == n
    people[0].remove()  # twice is fine
    assert people[0].body_ids == ()
    with pytest.raises(ValueError, match="spawn"):
        people[0].apply(people[0].pose(0.0))


def test_people_are_static_for_the_physics(client):
    """Mass 0: stepping the physics neither moves a person nor makes contacts with the ground."""
    client.setAdditionalSearchPath(pybullet_data.getDataPath())
    plane = client.loadURDF("plane.urdf")
    client.setGravity(0.0, 0.0, -9.81)
    person = Person(PersonConfig(motion="line", speed_m_s=1.2, start_xy_m=(4.0, 0.0)), np.random.default_rng(9))
    person.spawn(client)
    pose = person.pose(0.3)
    person.apply(pose)
    for _ in range(5):
        client.stepSimulation()
    for s, body in enumerate(person.body_ids):
        assert client.getContactPoints(bodyA=body, bodyB=plane) == ()
        np.testing.assert_allclose(client.getBasePositionAndOrientation(body)[0], pose.positions[s], atol=1e-9)
    z = np.arange(0.90, 1.70, 0.05)
    start = np.c_[np.zeros_like(z), np.full_like(z, pose.positions[0][1]), z]
    body, link, _ = cast(client, start, start + [8.0, 0.0, 0.0])
    assert np.all(person.segment_of(body, link) >= 0)  # rays still hit


def test_spawn_after_a_client_reset_rebuilds_the_shapes(client):
    """Shapes are cached per client; a resetSimulation() makes the cache stale, which spawn detects."""
    old = standing(client)
    client.resetSimulation()
    client.setAdditionalSearchPath(pybullet_data.getDataPath())
    plane = client.loadURDF("plane.urdf")  # may reuse one of the old person's body ids
    old.remove()  # must not remove the plane
    assert client.getNumBodies() == 1 and client.getBodyUniqueId(0) == plane
    person = standing(client)
    z = np.arange(0.90, 1.70, 0.05)
    start = np.c_[np.zeros_like(z), np.zeros_like(z), z]
    body, link, _ = cast(client, start, start + [8.0, 0.0, 0.0])
    assert np.all(person.segment_of(body, link) >= 0)


def test_respawning_after_client_resets_does_not_grow_memory(client):
    """PyBullet keeps the mesh lists it is handed; spawning reuses them instead of leaking."""
    person = Person(PersonConfig(height_m=1.72), np.random.default_rng(0))
    rss = []
    for k in range(120):
        client.resetSimulation()
        person.spawn(client)
        if k in (20, 119):
            rss.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    assert rss[1] - rss[0] < 2_000  # kB (fresh lists would leak about 100 kB a cycle)


def test_bad_inputs_raise_value_error():
    with pytest.raises(ValueError, match="config"):
        Person("line", np.random.default_rng(0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rng"):
        Person(PersonConfig(), 0)  # type: ignore[arg-type]
    person = Person(PersonConfig(), np.random.default_rng(0))
    with pytest.raises(ValueError, match="points"):
        person.to_world(person.pose(0.0), np.array([0, 1]), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="t_s"):
        person.pose(float("nan"))
