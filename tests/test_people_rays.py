"""Rays in closed form (``ray_model="analytic"``: people, scenery, ground) against PyBullet's answers."""

from __future__ import annotations

import math
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

import lidar_pitch_env  # noqa: F401
from lidar_pitch_device.config import DeviceConfig, HeadConfig
from lidar_pitch_env.bullet import connect
from lidar_pitch_env.config import EnvConfig, PersonConfig, ScenarioConfig
from lidar_pitch_env.people import Person
from lidar_pitch_env.people import rays as R
from lidar_pitch_env.raycast import angular_bounds, boxes_masks, direction_angles, inside_bounds
from lidar_pitch_env.world import GROUND, STATIC

RANGE_M = 20.0


def _single(kind: int, size, planes=None) -> tuple:
    """A one-segment shape table holding one primitive at its frame's origin."""
    normals, offsets = planes if planes is not None else (np.zeros((0, 3)), np.zeros(0))
    bound = float(np.linalg.norm(size)) + 1.0
    return (np.array([kind]), np.zeros((1, 3)), np.array([size], dtype=float), np.array([bound]),
            np.array([0, len(offsets)]), normals, offsets)


def _cast_one(table, origin, direction, scale=1.0):
    dist = np.full(1, np.inf)
    owner = np.full(1, -1)
    segment = np.full(1, -1)
    R.cast_people(np.array([origin], float), np.array([direction], float), RANGE_M, np.array([0]),
                  np.ones((1, 1), bool), np.zeros((1, 1, 3)), np.eye(3)[None, None], np.array([scale]),
                  *table, dist, owner, segment, np.array([7]))
    return dist[0], owner[0], segment[0]


def test_primitives_in_closed_form():
    # capsule radius 0.1, half length 0.3 (axis z): the side, a cap, a miss beside it
    cap = _single(R.CAPSULE, (0.1, 0.3, 0.0))
    assert _cast_one(cap, (-5, 0, 0.2), (1, 0, 0))[0] == pytest.approx(4.9, abs=1e-12)
    assert _cast_one(cap, (0, 0, 5), (0, 0, -1))[0] == pytest.approx(5 - 0.4, abs=1e-12)
    d, owner, seg = _cast_one(cap, (-5, 0, 0.35), (1, 0, 0))  # through the top cap's sphere
    assert d == pytest.approx(5 - math.sqrt(0.1**2 - 0.05**2), abs=1e-12) and owner == 7 and seg == 0
    assert _cast_one(cap, (-5, 0.11, 0.0), (1, 0, 0))[0] == np.inf
    # box: a face, and a ray along an edge's outside
    box = _single(R.BOX, (0.2, 0.3, 0.4))
    assert _cast_one(box, (0, -5, 0), (0, 1, 0))[0] == pytest.approx(4.7, abs=1e-12)
    assert _cast_one(box, (0.21, -5, 0), (0, 1, 0))[0] == np.inf
    # hull: a cube of half side 0.2 as six planes, met 1 mm early (Bullet's margin)
    normals = np.vstack([np.eye(3), -np.eye(3)])
    hull = _single(R.HULL, (0, 0, 0), (normals, np.full(6, 0.2)))
    assert _cast_one(hull, (-5, 0, 0), (1, 0, 0))[0] == pytest.approx(4.8 - R.HULL_MARGIN_M, abs=1e-12)
    assert _cast_one(hull, (-5, 0.2005, 0), (1, 0, 0))[0] < np.inf  # within the margin
    # the scale: a person twice the skeleton's size meets the same primitive twice as large
    assert _cast_one(cap, (-5, 0, 0), (1, 0, 0), scale=2.0)[0] == pytest.approx(4.8, abs=1e-12)
    # beyond the lidar's reach: no hit
    assert _cast_one(cap, (-25, 0, 0), (1, 0, 0))[0] == np.inf


def test_compiled_kernel_equals_its_python_function():
    rng = np.random.default_rng(4)
    person = Person(PersonConfig(motion="line", speed_m_s=1.4, start_xy_m=(4.0, 0.5)), rng)
    pose = person.pose(0.6)
    k = 600
    origins = np.tile([0.0, 0.0, 0.6], (k, 1))
    target = pose.positions[rng.integers(0, 16, k)] + rng.normal(0, 0.1, (k, 3))
    directions = (target - origins) / np.linalg.norm(target - origins, axis=1, keepdims=True)
    out = []
    for fn in (R.cast_people, R.cast_people.py_func):
        dist, owner, seg = np.full(k, np.inf), np.full(k, -1), np.full(k, -1)
        fn(origins, directions, RANGE_M, np.arange(k), np.ones((1, k), bool), pose.positions[None],
           pose.matrices[None], np.array([person.shape_scale]), *R.shape_table(), dist, owner, seg, np.array([0]))
        out.append((dist, owner, seg))
    assert (out[0][1] == 0).sum() > k // 2
    for a, b in zip(*out):
        assert np.array_equal(a, b)


def test_people_agree_with_bullet_segment_by_segment():
    """Rays aimed at every segment of a walking person, at several poses: the closed form and
    Bullet name the same segment and distances agree to Bullet's convex-cast tolerance."""
    client = connect()
    try:
        person = Person(PersonConfig(motion="line", speed_m_s=1.5, start_xy_m=(5.0, 0.3)), np.random.default_rng(3))
        person.spawn(client)
        rng = np.random.default_rng(1)
        table = R.shape_table()
        kinds = table[0]
        diffs = {R.CAPSULE: [], R.BOX: [], R.HULL: []}
        disagree = same_segment = total = 0
        for trial in range(8):
            pose = person.pose(0.37 * trial)
            person.apply(pose)
            k = 3000
            origins = np.array([0.0, 0.0, 0.6]) + rng.normal(0, 0.05, (k, 3))
            target = pose.positions[rng.integers(0, 16, k)] + rng.normal(0, 0.15, (k, 3))
            directions = (target - origins) / np.linalg.norm(target - origins, axis=1, keepdims=True)
            res = client.rayTestBatch(origins, origins + directions * RANGE_M)
            lookup = {b: s for s, b in enumerate(person.body_ids)}
            seg_b = np.array([lookup.get(r[0], -1) for r in res])
            dist_b = np.array([r[2] * RANGE_M if r[0] >= 0 else np.inf for r in res])
            dist, owner, seg = np.full(k, np.inf), np.full(k, -1), np.full(k, -1)
            R.cast_people(origins, directions, RANGE_M, np.arange(k), np.ones((1, k), bool), pose.positions[None],
                          pose.matrices[None], np.array([person.shape_scale]), *table, dist, owner, seg, np.array([0]))
            both = (seg_b >= 0) & (seg >= 0)
            disagree += int(((seg_b >= 0) != (seg >= 0)).sum())
            same_segment += int((seg_b[both] == seg[both]).sum())
            total += int(both.sum())
            for s_kind in diffs:
                sel = both & (seg_b == seg) & (kinds[np.maximum(seg, 0)] == s_kind)
                diffs[s_kind].append(dist_b[sel] - dist[sel])
        assert total > 10000
        assert disagree < 0.01 * 8 * 3000  # grazing rays only (measured: 0.5 %)
        assert same_segment > 0.99 * total
        for s_kind, parts in diffs.items():
            d = np.concatenate(parts)
            assert len(d) > 300
            # Bullet's GJK stops a fraction of a millimetre short (capsules: median 0.15 mm; 95th
            # percentile of |difference| measured 1.6 mm capsules, 0.5 mm boxes, 0.9 mm hulls)
            assert abs(np.median(d)) < 3e-4, s_kind
            assert np.percentile(np.abs(d), 95) < 3e-3, s_kind
    finally:
        client.disconnect()


def test_box_masks_equal_the_bounds_one_by_one():
    rng = np.random.default_rng(2)
    directions = rng.normal(size=(4000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    az, el = direction_angles(directions)
    origin = np.array([0.0, 0.0, 0.6])
    lo = rng.uniform(-8, 8, (60, 3))
    lo[:5, :2] = [[-0.5, -0.5]] * 5  # over the origin: every azimuth
    lo[5:10] = [[-6.0, -0.5, 0.0]] * 5  # behind: the interval wraps at +-pi
    hi = lo + rng.uniform(0.1, 2.0, (60, 3))
    hi[:5, :2] = 0.5
    margins = rng.uniform(0.0, 0.05, 60)
    out = np.zeros((60, len(az)), dtype=bool)
    boxes_masks(az, el, lo, hi, origin, margins, out)
    for j in range(60):
        expect = inside_bounds(az, el, angular_bounds(lo[j], hi[j], origin), margin_rad=margins[j])
        assert np.array_equal(out[j], expect), j
    assert out[:5].all() and 0 < out.mean() < 1


def _episode(ray_model: str, scenario: str, seed: int, steps: int, device=None):
    kwargs = {"device": device} if device is not None else {}
    env = gym.make("LidarPitch-v0", scenario=scenario, config=replace(EnvConfig(), ray_model=ray_model),
                   disable_env_checker=True, **kwargs)
    obs, _ = env.reset(seed=seed)
    rewards = []
    for _ in range(steps):  # full-range sweeps at about 20 deg/s
        obs, r, _, truncated, info = env.step(np.array([-1.0, 1.0, -0.2], dtype=np.float32))
        rewards.append(r)
    cloud = env.unwrapped.cloud
    out = {"owner": cloud.owner.copy(), "true": cloud.true_xyz.copy(), "beam": cloud.beam.copy(),
           "time": cloud.time_s.copy(), "rewards": np.array(rewards), "info": info}
    env.close()
    return out


@pytest.mark.parametrize("scenario", ["multi-target", "lab"])
def test_an_episode_on_either_model_sees_the_same_scene(scenario):
    """The same rays meet the same bodies: the ground to the last bits, the scenery's boxes to a
    micrometre, its capsules and spheres and the people to Bullet's convex-cast tolerance (a ray
    grazing a body's edge may hit in one and miss in the other)."""
    a = _episode("analytic", scenario, 3, 200)
    b = _episode("bullet", scenario, 3, 200)
    ia = {k: i for i, k in enumerate(zip(a["time"].tolist(), a["beam"].tolist()))}
    keys_b = list(zip(b["time"].tolist(), b["beam"].tolist()))
    matched = [i for i, k in enumerate(keys_b) if k in ia]
    assert len(ia) - len(matched) + len(keys_b) - len(matched) <= 0.002 * len(keys_b)  # returns gained or lost
    idx_b = np.array(matched)
    idx_a = np.array([ia[keys_b[i]] for i in matched])
    assert (a["owner"][idx_a] == b["owner"][idx_b]).mean() > 0.999
    same = a["owner"][idx_a] == b["owner"][idx_b]
    gap = np.linalg.norm(a["true"][idx_a] - b["true"][idx_b], axis=1)
    for owner, tol_median, tol_95 in ((GROUND, 1e-12, 1e-12), (STATIC, 1e-5, 3e-3)):
        sel = same & (b["owner"][idx_b] == owner)
        assert sel.sum() > 1000
        assert np.median(gap[sel]) < tol_median and np.percentile(gap[sel], 95) < tol_95, owner
    if scenario == "lab":  # boxes: Bullet's box test is exact too
        sel = same & (b["owner"][idx_b] == STATIC)
        assert np.percentile(gap[sel], 99) < 1e-5
    on_a, on_b = (a["owner"] >= 0).sum(), (b["owner"] >= 0).sum()
    assert on_b > 200 and abs(int(on_a) - int(on_b)) <= 0.02 * on_b
    qa, qb = a["info"]["scan_quality"], b["info"]["scan_quality"]
    assert qb is not None and qb > 0 and abs(qa - qb) <= 0.03 * qb


@pytest.mark.parametrize("ray_model", ["analytic", "bullet"])
def test_culling_stays_exact_with_a_lever_arm(ray_model):
    """With the lidar off the pitch axis, rays start up to the lever from the pivot: the culling's
    margin must grow with it for a person close by, or rays at the body's edge are lost."""
    device = DeviceConfig(head=HeadConfig(lidar_offset_m=(0.1, 0.0, 0.25)))
    near = ScenarioConfig("near", "empty", (
        PersonConfig(motion="line", speed_m_s=0.6, heading_deg=90.0, start_xy_m=(1.3, -0.4)),
        PersonConfig(motion="static", start_xy_m=(2.2, 0.9)),
    ))
    env = gym.make("LidarPitch-v0", scenario=near, device=device,
                   config=replace(EnvConfig(), ray_model=ray_model), disable_env_checker=True)
    world = env.unwrapped.world
    inner = world.cast
    checked = {"person": 0}

    def both(times, origins, directions, t0, t1, cull=True):
        culled = inner(times, origins, directions, t0, t1)
        full = inner(times, origins, directions, t0, t1, cull=False)
        fin = np.isfinite(full.distance_m)
        assert np.array_equal(np.isfinite(culled.distance_m), fin)
        assert np.array_equal(culled.owner[fin], full.owner[fin])
        assert np.allclose(culled.distance_m[fin], full.distance_m[fin], atol=1e-6)
        checked["person"] += int((full.owner >= 0).sum())
        return culled

    world.cast = both
    env.reset(seed=2)
    for _ in range(60):  # full sweeps at 40 deg/s
        env.step(np.array([-1.0, 1.0, 0.3], dtype=np.float32))
    env.close()
    assert checked["person"] > 1000


def test_poses_at_one_time_per_person_equals_one_call_per_time():
    from lidar_pitch_env.people.person import poses_at
    from lidar_pitch_env.scenarios import crowd

    people = [Person(c, np.random.default_rng(i)) for i, c in enumerate(crowd(10).people)]
    who = [people[j] for j in (0, 3, 3, 7, 9, 1)]  # a person may come twice, at two times
    times = [0.0125, 0.0125, 0.0175, 0.0175, 3.4025, -0.2]
    together = poses_at(who, times)
    for person, t, pose in zip(who, times, together):
        alone = poses_at([person], t)[0]
        assert pose.time_s == t
        assert np.array_equal(pose.positions, alone.positions)
        assert np.array_equal(pose.orientations, alone.orientations)
        assert np.array_equal(pose.velocity, alone.velocity)
    with pytest.raises(ValueError, match="one time or one per person"):
        poses_at(who, times[:-1])
    with pytest.raises(ValueError, match="finite"):
        poses_at(who[:1], [math.nan])
