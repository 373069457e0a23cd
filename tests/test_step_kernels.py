"""The step's compiled loops against the numpy code they replaced, bit for bit.

Session 10 moved the step's small array operations into numba loops (``lidar_pitch_device._jit``):
Eq. 1's rays and points, the rays' angles, the static mask's look-up, ground hits and hit points,
the scan assembly, the sweep scorer's fast path, the MCU's tick arithmetic, the people's frames,
boxes over a step and the scenery's closed-form cast. Each is checked here against the numpy code
it replaced (kept below as the reference), on inputs that reach every branch; and each compiled
loop against its own plain-Python function (``py_func``, what runs without numba). The people's
boxes are the one place where the arithmetic changed (written-out rotations instead of a BLAS
product): ``tests/test_speed.py`` bounds them to 1e-12 m.
"""

from __future__ import annotations

import math
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

import lidar_pitch_env  # noqa: F401
from lidar_pitch_device.config import DeviceConfig
from lidar_pitch_device.control import ControlConfig, OnboardController
from lidar_pitch_device.control import onboard as onboard_module
from lidar_pitch_device.observation import encode_scan
from lidar_pitch_env import env as env_module
from lidar_pitch_env import raycast as raycast_module
from lidar_pitch_env import scores as scores_module
from lidar_pitch_env import world as world_module
from lidar_pitch_env.config import EnvConfig
from lidar_pitch_env.lidar import LidarModel
from lidar_pitch_env.people import rays as people_rays_module
from lidar_pitch_env.raycast import AngularMask, direction_angles, hit_points

RNG = np.random.default_rng(7)


def both(kernel):
    """The compiled kernel and its Python function (the same object without numba)."""
    return [kernel] if kernel.py_func is kernel else [kernel, kernel.py_func]


# -- Eq. 1 --------------------------------------------------------------------------------------
def rays_numpy(lidar: LidarModel, beams, pitch):
    ct, st = np.cos(pitch), np.sin(pitch)
    rx, ry, rz = lidar.lever_arm_m
    origins = np.empty((len(ct), 3))
    origins[:, 0] = rx * ct - rz * st
    origins[:, 1] = ry
    origins[:, 2] = rx * st + rz * ct + lidar.pivot_m[2]
    directions = np.empty((len(ct), 3))
    ca = lidar._cos_a[beams]
    np.multiply(ca, ct, out=directions[:, 0])
    directions[:, 1] = lidar._sin_a[beams]
    np.multiply(ca, st, out=directions[:, 2])
    return origins, directions


def test_rays_and_points_equal_the_numpy_formula():
    device = DeviceConfig()
    lidar = LidarModel(device.lidar, replace(device.head, lidar_offset_m=(0.04, 0.01, 0.07)))  # every term of it
    beams = RNG.integers(0, lidar.num_beams, 3000)
    pitch = RNG.uniform(-0.6, 0.8, 3000)
    ranges = RNG.uniform(0.5, 20.0, 3000)
    o_ref, d_ref = rays_numpy(lidar, beams, pitch)
    origins, directions = lidar.rays(beams, pitch)
    np.testing.assert_array_equal(origins, o_ref)
    np.testing.assert_array_equal(directions, d_ref)
    np.testing.assert_array_equal(lidar.assemble(beams, ranges, pitch), d_ref * ranges[:, None] + o_ref)
    assert lidar.assemble(beams[:0], ranges[:0], pitch[:0]).shape == (0, 3)
    with pytest.raises(IndexError, match="beams"):
        lidar.rays(np.array([0, lidar.num_beams]), np.zeros(2))
    with pytest.raises(ValueError, match="one each per ray"):
        lidar.rays(beams[:3], pitch[:2])
    with pytest.raises(ValueError, match="one each per ray"):
        lidar.assemble(beams[:3], ranges[:0], pitch[:3])


# -- angles, the static mask, ground and hit points -------------------------------------------
def unit_directions(n: int) -> np.ndarray:
    d = RNG.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    d[:5] = [[0, 0, 1], [0, 0, -1], [-1, 0, 0], [-1, -0.0, 0], [1, 0, 0]]  # poles, az = +-pi
    return d


def test_angles_and_the_mask_lookup_equal_numpy():
    d = unit_directions(5000)
    az, el = direction_angles(d)
    # The compiled loop calls the C library's atan2 / asin. NumPy dispatches its own SIMD versions
    # where the CPU has them (AVX-512 here: numpy.show_runtime()), which round differently in the
    # last place for a few % of inputs. So these two are held to 1 ulp, not bit for bit. The
    # arithmetic kernels below stay exact; an episode is still the same bit for bit on one machine.
    np.testing.assert_array_max_ulp(az, np.arctan2(d[:, 1], d[:, 0]), maxulp=1)
    np.testing.assert_array_max_ulp(el, np.arcsin(np.clip(d[:, 2], -1.0, 1.0)), maxulp=1)
    np.testing.assert_array_equal(az[:5], [0.0, 0.0, math.pi, -math.pi, 0.0])  # the poles and az = +-pi exactly
    mask = AngularMask(np.array([0.0, 0.0, 1.0]))
    mask.add_box(np.array([2.0, -1.0, 0.0]), np.array([3.0, 1.5, 2.0]))
    mask.add_box(np.array([-4.0, -0.5, 0.0]), np.array([-3.0, 0.5, 3.0]))  # across az = +-pi
    ai = np.minimum(((az + math.pi) * (raycast_module._AZ_BINS / (2.0 * math.pi))).astype(np.int64),
                    raycast_module._AZ_BINS - 1)
    ei = np.minimum(((el + math.pi / 2) * (raycast_module._EL_BINS / math.pi)).astype(np.int64),
                    raycast_module._EL_BINS - 1)
    expected = mask.cells[ai, ei]
    assert 0 < expected.sum() < len(expected)
    np.testing.assert_array_equal(mask.contains(az, el), expected)
    out = np.empty(len(az), dtype=bool)
    for kernel in both(raycast_module._cells_at):
        kernel(mask.cells, az, el, out)
        np.testing.assert_array_equal(out, expected)


def test_ground_and_hit_points_equal_numpy():
    n = 4000
    origins = RNG.uniform([-1, -1, 0.2], [1, 1, 1.5], size=(n, 3))
    directions = unit_directions(n)
    rays = RNG.random(n) < 0.7
    max_range = 6.0
    for kernel in both(raycast_module._ground_into):
        body, dist = np.full(n, -1, dtype=np.int64), np.full(n, np.inf)
        kernel(rays, origins, directions, max_range, 0, body, dist)
        ref_body, ref_dist = np.full(n, -1, dtype=np.int64), np.full(n, np.inf)
        dz = directions[:, 2]
        down = np.flatnonzero(rays & (dz < 0.0))
        t = origins[down, 2] / -dz[down]
        ref_dist[down[t <= max_range]] = t[t <= max_range]
        ref_body[down[t <= max_range]] = 0
        assert 0 < (ref_body == 0).sum() < rays.sum()  # some beyond range, some up
        np.testing.assert_array_equal(body, ref_body)
        np.testing.assert_array_equal(dist, ref_dist)
    position = hit_points(origins, directions, dist)
    ref = directions * np.where(dist < np.inf, dist, 0.0)[:, None]
    ref += origins
    np.testing.assert_array_equal(position, ref)


# -- the scenery's closed-form cast -------------------------------------------------------------
@pytest.mark.parametrize("scenario", ["paper-3ms", "lab"])
def test_scenery_cast_equals_ground_then_primitives(scenario):
    env = gym.make("LidarPitch-v0", scenario=scenario, config=EnvConfig(ray_model="analytic"), disable_env_checker=True)
    env.reset(seed=1)
    world = env.unwrapped.world
    n = 3000
    origins = np.tile([0.05, 0.0, 1.0], (n, 1)) + RNG.normal(0, 0.01, (n, 3))
    directions = unit_directions(n)
    az, el = direction_angles(directions)
    need = world._static_mask.contains(az, el)
    assert need.any()
    positions, matrices, table = world._static
    max_range, ground = world.caster.max_range_m, world.caster.ground_id
    # the reference: what _cast_analytic did before the loop was fused
    body, ref_dist = np.full(n, -1, dtype=np.int64), np.full(n, np.inf)
    world.caster.ground_into(np.ones(n, dtype=bool), origins, directions, body, ref_dist)
    ref_owner = np.full(n, world_module.STATIC, dtype=np.int64)
    ref_owner[body >= 0] = world_module.GROUND
    hit_body = np.full(n, -1, dtype=np.int64)
    static_rays = np.flatnonzero(need)
    people_rays_module.cast_people(origins, directions, max_range, static_rays, np.ones((1, len(static_rays)), dtype=bool),
                                   positions, matrices, np.ones(1), *table, ref_dist, np.full(n, -1, dtype=np.int64),
                                   hit_body, np.zeros(1, dtype=np.int64))
    ref_owner[hit_body >= 0] = world_module.STATIC
    assert (hit_body >= 0).any() and (ref_owner == world_module.GROUND).any()
    for kernel in both(world_module._cast_scenery):
        dist, owner, segment = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
        kernel(origins, directions, max_range, ground >= 0, need, positions, matrices, *table, dist, owner, segment)
        np.testing.assert_array_equal(dist, ref_dist)
        np.testing.assert_array_equal(owner, ref_owner)
        assert (segment == -1).all()
    env.close()


def test_step_boxes_equal_numpy():
    n, dt = 7, 0.05
    vel0, vel1 = RNG.normal(0, 1.5, (n, 3)), RNG.normal(0, 1.5, (n, 3))
    boxes = [np.sort(RNG.normal(0, 3, (n, 2, 3)), axis=1) for _ in range(3)]
    v = np.maximum(np.hypot(*vel0[:, :2].T), np.hypot(*vel1[:, :2].T))
    margin = (world_module._MARGIN_SLACK_M + (world_module._LIMB_SPEED_FACTOR * v + world_module._LIMB_SPEED_M_S)
              * dt / 4.0)[:, None]
    lo = np.minimum(boxes[0][:, 0], boxes[1][:, 0]) - margin
    hi = np.maximum(boxes[0][:, 1], boxes[1][:, 1]) + margin
    for kernel in both(world_module._step_boxes):
        for third, (ref_lo, ref_hi) in ((world_module._NO_BOXES, (lo, hi)),
                                        (boxes[2], (np.minimum(lo, boxes[2][:, 0]), np.maximum(hi, boxes[2][:, 1])))):
            out_lo, out_hi = np.empty((n, 3)), np.empty((n, 3))
            kernel(vel0, vel1, boxes[0], boxes[1], third, dt, out_lo, out_hi)
            np.testing.assert_array_equal(out_lo, ref_lo)
            np.testing.assert_array_equal(out_hi, ref_hi)


# -- scan assembly -------------------------------------------------------------------------------
def fill_scans_numpy(scans, beams, ranges, range_max, partial, partial_index, last):
    """The loop over each scan's slice that the kernel replaced: ``(partial_index, scan or None)``."""
    values = encode_scan(ranges, range_max)
    done = None
    cuts = [0, *np.flatnonzero(np.diff(scans)).__add__(1).tolist(), len(scans)]
    for a, b in zip(cuts[:-1], cuts[1:]):
        k = int(scans[a])
        if k != partial_index:
            partial[:] = 1.0
            partial_index = k
        partial[beams[a:b]] = values[a:b]
        if beams[b - 1] == last:
            done = (k, partial.copy())
    return partial_index, done


def test_scan_assembly_equals_the_slice_loop():
    n_beams, last = 541, 540
    # three windows of a step's rays: the end of one scan, a whole one and the start of the next
    scans = np.repeat([4, 5, 6], [200, n_beams, 150])
    beams = np.concatenate([np.arange(341, n_beams), np.arange(n_beams), np.arange(150)])
    ranges = RNG.uniform(0.1, 25.0, len(scans))
    ranges[RNG.random(len(scans)) < 0.2] = np.inf
    for kernel in both(env_module._fill_scans_into):
        for window in (slice(0, 200), slice(0, len(scans)), slice(200, 400), slice(741, len(scans))):
            start = np.full(n_beams, 0.5, dtype=np.float32)
            ref_partial = start.copy()
            ref_index, ref_done = fill_scans_numpy(scans[window], beams[window], ranges[window], 20.0, ref_partial, 4,
                                                   last)
            partial, done_scan = start.copy(), np.empty(n_beams, dtype=np.float32)
            index, done = kernel(scans[window], beams[window], ranges[window], 20.0, partial, 4, last, done_scan)
            assert index == ref_index
            np.testing.assert_array_equal(partial, ref_partial)
            if ref_done is None:
                assert done == -1
            else:
                assert done == ref_done[0]
                np.testing.assert_array_equal(done_scan, ref_done[1])


# -- the sweep scorer's fast path -----------------------------------------------------------------
def extreme_python(values, d, best, h):
    k_best = -1
    for k, a in enumerate(values.tolist()):
        if d * a > best:
            best, k_best = d * a, k
        elif best - d * a > h:
            return -2
    return k_best


def test_sweep_fast_path_equals_the_python_loop():
    h = 0.002
    cases = [np.linspace(0.1, 0.2, 50), np.linspace(0.2, 0.1, 50), np.full(50, 0.15),
             np.concatenate([np.linspace(0.1, 0.2, 30), np.linspace(0.2, 0.19, 20)]),
             np.concatenate([np.linspace(0.1, 0.2, 30), np.linspace(0.2, 0.199, 20)]), np.zeros(0)]
    results = set()
    for values in cases:
        for d in (1, -1):
            for best in (d * 0.12, d * 0.25, -1.0):
                expected = extreme_python(values, d, best, h)
                results.add(expected)
                for kernel in both(scores_module._extreme_before_reversal):
                    assert kernel(values, d, best, h) == expected
    assert {-2, -1} < results and max(results) >= 0  # every outcome met


# -- the MCU's ticks ------------------------------------------------------------------------------
def test_mcu_tick_arithmetic_equals_numpy():
    tol = onboard_module._TICK_TOL
    for t0, rate, k_done in ((0.0, 20.0, 3), (0.0137, 1000.0, 12), (2.5, 200.0, 500), (0.0, 1000.0, 0)):
        times = t0 + 0.2 + np.arange(60) * 0.001
        due = np.floor((times - t0) * rate + tol) > k_done
        expected = int(np.argmax(due)) if due.any() else len(times)
        for kernel in both(onboard_module._steps_before_tick):
            assert kernel(times, t0, rate, tol, k_done) == expected
        ks = np.floor((times - t0) * rate + tol).astype(np.int64)
        previous = np.maximum.accumulate(np.concatenate([[k_done], ks]))
        ticks = np.flatnonzero(ks > previous[:-1])
        dts = (ks[ticks] - previous[ticks]) / rate
        last = int(ks[ticks[-1]]) if len(ticks) else k_done
        for kernel in both(onboard_module._observer_ticks):
            got_ticks, got_dts, got_last = kernel(times, t0, rate, tol, k_done)
            np.testing.assert_array_equal(got_ticks, ticks)
            np.testing.assert_array_equal(got_dts, dts)
            assert got_last == last


def test_mcu_observe_refuses_a_tick_and_keeps_its_count():
    mcu = OnboardController(ControlConfig())
    mcu.reset(0.0, 0.0)
    mcu.update(0.0, 0.0)
    times = np.arange(1, 40) * 0.001  # before the PID's 50 ms tick
    mcu.observe(np.zeros(len(times)), times)
    assert mcu._k_observer == onboard_module._observer_ticks(times, 0.0, mcu._observer_rate, onboard_module._TICK_TOL,
                                                             0)[2]
    with pytest.raises(ValueError, match="PID tick"):
        mcu.observe(np.zeros(20), 0.040 + np.arange(20) * 0.001)


# -- people's pose slots in one compiled loop ----------------------------------------------------
def slots_reference(world, times_s, origins, directions, t0_s, t1_s, masks, person_rays, dist, owner, segment):
    """The loop over pose slots that ``cast_slots`` replaced, its people posed as PersonPose objects,
    every (ray, person) pair tried on every segment (no body-sphere shortcut); returns the rays'
    local hit coordinates."""
    from lidar_pitch_env.people import _quat as quat
    from lidar_pitch_env.people.person import poses_at

    candidates = np.flatnonzero(person_rays)
    local = np.zeros((len(times_s), 3))
    if not len(candidates):
        return local
    slot = np.floor(times_s[candidates] / world.pose_period_s).astype(np.int64)
    cuts = np.flatnonzero(slot[1:] != slot[:-1]) + 1
    may = masks[:, candidates]
    table = people_rays_module.shape_table()
    for a, b in zip([0, *cuts.tolist()], [*cuts.tolist(), len(candidates)]):
        who = np.flatnonzero(may[:, a:b].any(axis=1))
        t_pose = min(max((int(slot[a]) + 0.5) * world.pose_period_s, t0_s), t1_s)
        posed = poses_at([world.people[j] for j in who.tolist()], t_pose)
        positions = np.array([p.positions for p in posed])
        matrices = quat.matrices(np.array([p.orientations for p in posed]))
        rays = candidates[a:b]
        for col, i in enumerate(rays.tolist()):  # every pair, no body-sphere shortcut
            best, hit_n, hit_s = min(dist[i], world.caster.max_range_m), -1, -1
            for row_n, n in enumerate(who.tolist()):
                if may[n, a + col]:
                    best, s = people_rays_module._nearest_segment(origins, directions, i, positions[row_n],
                                                                  matrices[row_n], world._shape_scales[n], *table, best)
                    if s >= 0:
                        hit_n, hit_s = n, s
            if hit_n >= 0:
                dist[i], owner[i], segment[i] = best, hit_n, hit_s
        hit = rays[segment[rays] >= 0]
        row = np.zeros(len(world.people), dtype=np.int64)
        row[who] = np.arange(len(who))
        position = hit_points(origins[hit], directions[hit], dist[hit])
        r, seg = row[owner[hit]], segment[hit]
        local[hit] = world_module._to_local(position, positions[r, seg], matrices[r, seg])
    return local


def test_pose_slots_in_one_loop_equal_a_call_per_slot():
    from lidar_pitch_env.scenarios import crowd

    env = gym.make("LidarPitch-v0", scenario=crowd(8), config=EnvConfig(ray_model="analytic"), disable_env_checker=True)
    env.reset(seed=4)
    inner, world = env.unwrapped, env.unwrapped.world
    captured = []
    original = world._cast_analytic

    def spy(times_s, origins, directions, t0_s, t1_s, need_static, masks, person_rays):
        hits = original(times_s, origins, directions, t0_s, t1_s, need_static, masks, person_rays)
        captured.append((times_s, origins, directions, t0_s, t1_s, need_static, masks.copy(), person_rays, hits))
        return hits

    world._cast_analytic = spy
    for _ in range(60):  # a full pass of the sweep over the crowd
        env.step(np.array([1.0, 1.0, 0.3]))
    hit_people = 0
    for times_s, origins, directions, t0_s, t1_s, need_static, masks, person_rays, hits in captured:
        n = len(times_s)
        dist, owner, segment = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
        positions, matrices, table = world._static
        world_module._cast_scenery(origins, directions, world.caster.max_range_m, world.caster.ground_id >= 0,
                                   need_static, positions, matrices, *table, dist, owner, segment)
        local = slots_reference(world, times_s, origins, directions, t0_s, t1_s, masks, person_rays, dist, owner,
                                segment)
        np.testing.assert_array_equal(hits.distance_m, dist)
        np.testing.assert_array_equal(hits.owner, owner)
        np.testing.assert_array_equal(hits.segment, segment)
        np.testing.assert_array_equal(hits.local_m, local)
        hit_people += int((owner >= 0).sum())
    assert hit_people > 500 and len({int(o) for c in captured for o in c[-1].owner if o >= 0}) >= 3
    assert inner.world is world
    env.close()


def test_slot_plan_groups_runs_and_their_people():
    times = np.array([0.0001, 0.0012, 0.0049, 0.0051, 0.0052, 0.0101, 0.0149])
    candidates = np.arange(len(times))
    may = np.zeros((3, len(times)), dtype=bool)
    may[0, [0, 5]] = True
    may[2, [1, 3, 6]] = True
    may[1, [4]] = True
    for kernel in both(world_module._plan_slots):
        run_start, run_slot, entry_start, entry_person = kernel(times, candidates, 0.005, may)
        np.testing.assert_array_equal(run_start, [0, 3, 5, 7])
        np.testing.assert_array_equal(run_slot, [0, 1, 2])
        np.testing.assert_array_equal(entry_start, [0, 2, 4, 6])
        np.testing.assert_array_equal(entry_person, [0, 2, 1, 2, 0, 2])


def test_body_spheres_hold_every_segment_sphere():
    from lidar_pitch_env.people import _quat as quat
    from lidar_pitch_env.people.person import Person, pose_arrays
    from lidar_pitch_env.scenarios import crowd

    people = [Person(c, np.random.default_rng(i)) for i, c in enumerate(crowd(12).people)]
    positions, orientations = pose_arrays(people * 3, [0.3] * 12 + [2.1] * 12 + [5.7] * 12)
    matrices = quat.matrices(orientations)
    scales = np.array([p.shape_scale for p in people])
    kind, frame, size, bound, *_ = people_rays_module.shape_table()
    centres, radii = people_rays_module._body_spheres(positions, matrices, scales, np.arange(36) % 12, frame, bound)
    k = scales[np.arange(36) % 12][:, None]
    seg_centres = positions + k[:, :, None] * np.einsum("esij,sj->esi", matrices, frame)
    reach = np.linalg.norm(seg_centres - centres[:, None, :], axis=2) + k * bound[None, :]
    assert (reach <= radii[:, None] - 0.9e-6).all()
    assert (reach.max(axis=1) >= radii - 1.1e-6).all()  # tight: the farthest segment sphere touches it


def test_noise_and_range_gate_equal_numpy():
    dist = RNG.uniform(0.0, 25.0, 3000)
    dist[RNG.random(3000) < 0.3] = np.inf
    bias, sigma, r_min, r_max = 0.02, 0.5, 0.5, 20.0  # a large sigma: some returns cross the gates
    for count, measure in zip(both(env_module._count_finite), both(env_module._measure_into)):
        ref = dist + bias
        finite = np.flatnonzero(np.isfinite(ref))
        assert count(ref) == len(finite)
        noise = np.random.default_rng(3).normal(0.0, sigma, len(finite))
        ref[finite] += noise
        valid = (ref >= r_min) & (ref <= r_max)
        measured = dist + bias
        ranges, idx = np.empty(3000), np.empty(3000, dtype=np.int64)
        m = measure(measured, noise, r_min, r_max, ranges, idx)
        np.testing.assert_array_equal(measured, ref)
        np.testing.assert_array_equal(ranges, np.where(valid, ref, np.inf))
        np.testing.assert_array_equal(idx[:m], np.flatnonzero(valid))
        assert 0 < m < len(finite)
