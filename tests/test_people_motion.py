"""People in motion (lidar_pitch_env.people): the motion-capture clips (forward kinematics against
PyBullet, closed drift-free loops), the motions line, run, stop_and_go, random, static, and seeded poses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lidar_pitch_env.bullet import pybullet as pb
from lidar_pitch_env.config import PersonConfig
from lidar_pitch_env.people import SEGMENT, Person, make_people
from lidar_pitch_env.people import _quat as quat
from lidar_pitch_env.people.body import SKELETON_HEIGHT_M
from lidar_pitch_env.people.clips import CLIP_FILES, MOTIONS_DIR, _decode, load_clip, read_frames
from lidar_pitch_env.people.skeleton import CLIP_LINKS, URDF_PATH, load_skeleton


def test_forward_kinematics_matches_pybullet_on_the_urdf(pybullet_client):
    """Our numpy kinematics of the clip frames equal PyBullet's on humanoid.urdf (x 0.25, Z-up)."""
    skeleton = load_skeleton()
    frames = read_frames(MOTIONS_DIR / CLIP_FILES["walk"])
    _, root_pos, root_rot, joints = _decode(frames)
    pos, rot = skeleton.forward_kinematics(root_pos, root_rot, joints)
    body = pybullet_client.loadURDF(str(URDF_PATH), globalScaling=0.25, useFixedBase=True, flags=pb.URDF_MAINTAIN_LINK_ORDER)
    y_up_in_z_up = np.array([math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4)])  # R_x(+90 deg)
    for k in (0, 13, 30):
        pybullet_client.resetBasePositionAndOrientation(
            body, root_pos[k].tolist(), quat.multiply(root_rot[k], y_up_in_z_up).tolist()
        )
        col = 8
        for link in CLIP_LINKS:
            if skeleton.joint_types[link] == "revolute":
                pybullet_client.resetJointState(body, link, frames[k, col])
                col += 1
            else:
                w, x, y, z = frames[k, col : col + 4]
                pybullet_client.resetJointStateMultiDof(body, link, [x, y, z, w])
                col += 4
        for j in range(15):
            state = pybullet_client.getLinkState(body, j, computeForwardKinematics=True)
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


def test_line_walk_speed_heading_feet_and_ground(keypoints, sole_z):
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


def test_run_has_flight_phases_and_lands(sole_z):
    cfg = PersonConfig(motion="line", speed_m_s=3.5, heading_deg=0.0, start_xy_m=(3.0, 0.0), height_m=1.75)
    person = Person(cfg, np.random.default_rng(4))  # gait "auto" runs above 2 m/s
    ts = np.arange(0.0, 2.0, 0.01)
    soles = np.array([sole_z(person, person.pose(float(t))) for t in ts]).min(axis=1)
    assert soles.min() == pytest.approx(0.0, abs=0.005)
    assert soles.max() > 0.04  # both feet off the ground
    assert person.pose(2.0).root_position[0] - person.pose(0.0).root_position[0] == pytest.approx(7.0, abs=0.1)


def test_stop_and_go_stops_stands_and_resumes(keypoints):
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
