"""The fast step does the same physics: each shortcut against the reference it replaces.

* the analytic, compiled head against the PyBullet multibody for the same voltage profile;
* the compiled kernels against their plain-Python functions (``py_func``);
* the MCU called at its PID ticks only (batched observer samples) against a call per 1 ms step;
* people posed together (a :class:`PoseBank` pass over any entries), and posed only where a
  batch's rays can reach them, against one by one and everyone in every batch;
* the compiled culling margins against their formula;
* a seeded episode on the analytic head against the same episode on the multibody;
* the one-pass camera boxes against a box per person from the whole mask.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import lidar_pitch_env  # noqa: F401
from lidar_pitch_device.config import DeviceConfig
from lidar_pitch_device.control import ControlConfig, OnboardController
from lidar_pitch_device.control import eso as eso_module
from lidar_pitch_device.control.eso import ExtendedStateObserver
from lidar_pitch_env import device as device_module
from lidar_pitch_env import world as world_module
from lidar_pitch_env.config import PersonConfig, ScenarioConfig
from lidar_pitch_env.device import PitchDevice
from lidar_pitch_env.people import _quat as quat
from lidar_pitch_env.people import person as person_module
from lidar_pitch_env.people import poses as pose_tables
from lidar_pitch_env.people.person import NUM_SEGMENTS, Person, PoseBank, fill_aabbs, poses_at
from lidar_pitch_env.scenarios import crowd, get_scenario
from policies import load_policy

H = 0.001


def voltage_profile(n: int) -> list[float]:
    """10 s of drive that reverses, rests in the dead zone, saturates and hits the upper stop."""
    out = []
    for j in range(n):
        t = j * H
        v = 6.0 * math.sin(2.0 * t) + (3.0 if (j // 700) % 2 else -2.0)
        if 6.0 < t < 6.5:
            v = 0.2  # inside the driver's dead zone: the head rests on the gear
        if 8.0 < t < 8.6:
            v = 30.0  # beyond the supply: saturated, into the end stop
        out.append(v)
    return out


def pair(seed: int = 3) -> tuple[PitchDevice, PitchDevice]:
    devices = PitchDevice(DeviceConfig(), H, backend="bullet"), PitchDevice(DeviceConfig(), H)
    for d in devices:
        d.reset(np.random.default_rng(seed), 0.0)
    return devices


def test_analytic_head_follows_the_pybullet_multibody():
    bullet, analytic = pair()
    assert analytic.inertia_kg_m2 == bullet.inertia_kg_m2
    ref, fast = [], []
    for volts in voltage_profile(10_000):
        ref.append(bullet.run(1, volts)[0][1])
        fast.append(analytic.run(1, volts)[0][1])
    ref, fast = np.array(ref), np.array(fast)
    assert ref.max() > math.radians(DeviceConfig().head.pitch_limits_deg[1])  # the profile reached the stop
    assert np.abs(ref - fast).max() < 1e-6  # the bound; measured: 1.1e-15 rad
    assert analytic.motor.phi_rad == pytest.approx(bullet.motor.phi_rad, abs=1e-6)
    bullet.close()


def test_compiled_kernel_equals_its_python_function():
    d = PitchDevice(DeviceConfig(), H)
    d.reset(np.random.default_rng(5), 0.1)
    x0 = np.array([d.pitch_rad, 0.0, 0.0, d.motor.phi_rad, 0.0, 0.0, 0.0])
    out = []
    for fn in (device_module._run_held, device_module._run_held.py_func):
        x, pitch, enc = x0.copy(), np.zeros(3001), np.zeros(3001)
        for k, volts in enumerate((5.0, -7.5, 0.3)):
            fn(1000, volts, x, d._params, pitch, enc, 1 + 1000 * k)
        out.append((x, pitch, enc))
    for a, b in zip(*out):
        np.testing.assert_array_equal(a, b)


def test_kernel_motor_equals_geared_motor_step():
    """The compiled loop's motor against GearedMotor.step, fed the same head states."""
    bullet, analytic = pair(seed=8)
    for volts in voltage_profile(3000):
        bullet.run(1, volts)
        analytic.run(1, volts)
        for name in ("current_a", "phi_rate_rad_s", "voltage_v"):
            assert getattr(analytic.motor, name) == pytest.approx(getattr(bullet.motor, name), rel=1e-9, abs=1e-9)
    bullet.close()


@pytest.mark.parametrize("kind", ["eso_is_pid", "kalman_is_pid", "learned"])
def test_mcu_at_its_ticks_equals_a_call_every_step(kind):
    """The chunked run (hold_steps, observe) against calling update() at every 1 ms step."""
    results = []
    for batched in (True, False):
        d = PitchDevice(DeviceConfig(), H)
        d.reset(np.random.default_rng(2), 0.0)
        mcu = OnboardController(ControlConfig(), kind)
        mcu.reset(d.encoder_rad)
        mcu.set_command(math.radians(-20), math.radians(25), math.radians(30))
        pitch, enc = [], []
        for step in range(120):  # 6 s: several reversals
            if step == 60:
                mcu.set_command(math.radians(-5), math.radians(5), math.radians(8))
            controller = mcu if batched else mcu.update  # a plain callable takes the per-step path
            p, e = d.run(50, 0.0, controller, step * 0.05)
            pitch.append(p)
            enc.append(e)
        state = (mcu.observer.angle, mcu.observer.speed, mcu.observer.acceleration, mcu.voltage, mcu.pid.integral)
        results.append((np.concatenate(pitch), np.concatenate(enc), state))
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])
    assert results[0][2] == results[1][2]


def test_observe_refuses_a_pid_tick():
    mcu = OnboardController(ControlConfig(), "eso_is_pid")
    mcu.reset(0.0)
    with pytest.raises(ValueError, match="PID tick"):
        mcu.observe(np.zeros(3), np.array([0.01, 0.03, 0.05]))


@pytest.mark.parametrize("split", [False, True])
def test_eso_batch_equals_single_updates(split):
    rng = np.random.default_rng(4)
    ys = np.cumsum(rng.normal(0, 0.004, 400))
    dts = np.full(400, 0.002)
    if split:
        dts = rng.choice([0.002, 0.005, 0.0021], 400)  # longer than max_step: split into sub-steps
    cfg = ControlConfig()
    make = lambda: ExtendedStateObserver(betas=cfg.eso_betas, delta_rad=cfg.eso_delta_rad, b0=0.5,  # noqa: E731
                                         max_step_s=cfg.eso_max_step_s)
    one, many = make(), make()
    for y, dt in zip(ys.tolist(), dts.tolist()):
        one.update(y, dt, 1.5)
    many.update_many(ys, dts, 1.5)
    assert (many.angle, many.speed, many.acceleration) == (one.angle, one.speed, one.acceleration)
    z_jit, z_py = np.zeros(3), np.zeros(3)
    p = np.array([*cfg.eso_betas, cfg.eso_delta_rad, one._lin2, one._lin3, cfg.eso_max_step_s])
    eso_module._eso_run(z_jit, ys, dts, 0.75, p)
    eso_module._eso_run.py_func(z_py, ys, dts, 0.75, p)
    np.testing.assert_array_equal(z_jit, z_py)


def reference_pose(person: Person, t_s: float):
    """The per-person pose arithmetic as it was before poses were batched (one person at a time)."""
    x, y, heading, speed, row = person._pose_row(t_s)
    c, sn = math.cos(heading), math.sin(heading)
    k = person._scale
    to_world = np.array([[k * c, -k * sn, 0.0], [k * sn, k * c, 0.0], [0.0, 0.0, k]])
    positions = row[pose_tables.POS].reshape(NUM_SEGMENTS, 3) @ to_world.T
    positions[:, 0] += x
    positions[:, 1] += y
    ch, sh = math.cos(0.5 * heading), math.sin(0.5 * heading)
    yaw_left = np.array([[ch, -sh, 0.0, 0.0], [sh, ch, 0.0, 0.0], [0.0, 0.0, ch, sh], [0.0, 0.0, -sh, ch]])
    rot = row[pose_tables.ROT].reshape(NUM_SEGMENTS, 4) @ yaw_left.T
    orientations = rot / np.sqrt(np.einsum("ij,ij->i", rot, rot))[:, None]
    return positions, orientations, np.array([speed * c, speed * sn, 0.0])


def test_batched_poses_equal_one_by_one():
    configs = [*crowd(24).people, *get_scenario("stop-and-go").people, *get_scenario("paper-5ms").people,
               PersonConfig(motion="line", speed_m_s=2.2)]  # walk-run blend near 2 m/s
    people = [Person(c, np.random.default_rng(i)) for i, c in enumerate(configs)]
    for t in np.linspace(-0.3, 14.0, 60).tolist():
        batch = poses_at(people, t)
        fill_aabbs(batch)
        for person, pose in zip(people, batch):
            positions, orientations, velocity = reference_pose(person, t)
            np.testing.assert_array_equal(pose.positions, positions)
            np.testing.assert_array_equal(pose.orientations, orientations)
            np.testing.assert_array_equal(pose.velocity, velocity)
            centres = quat.matrices(orientations) @ (person._scale * _bound_columns())
            centres += positions[:, :, None]
            r = person._scale * _bound_radii() + 0.03
            # the box's rotations are written out, not BLAS products: last bits only (it decides
            # which rays are tested, with a 3 cm margin, so no hit can feel them)
            np.testing.assert_allclose(pose.aabb[0], (centres - r).min(axis=(0, 2)), rtol=0, atol=1e-12)
            np.testing.assert_allclose(pose.aabb[1], (centres + r).max(axis=(0, 2)), rtol=0, atol=1e-12)


def _bank_people() -> list[Person]:
    configs = [*crowd(6).people, *get_scenario("stop-and-go").people, *get_scenario("paper-5ms").people,
               PersonConfig(motion="line", speed_m_s=2.2), PersonConfig(motion="static")]  # a blend; standing
    return [Person(c, np.random.default_rng(40 + i)) for i, c in enumerate(configs)]


def test_pose_bank_poses_any_entries_as_one_by_one():
    """Entries of many people at many times (repeats, before 0, past the first 10 s grid chunk,
    blends, standing) posed in one pass equal the one-person reference, bit for bit."""
    people = _bank_people()
    bank = PoseBank(people)
    rng = np.random.default_rng(3)
    index = rng.integers(0, len(people), 200)
    times = np.concatenate([[-0.25, 0.0, 31.7], rng.uniform(0.0, 24.0, 197)])
    assert bank._length.max() < 24.0 / 0.01  # the pass must extend the grids it reads
    _, positions, orientations, velocity, scales = bank.arrays(index, times)
    for e in range(len(index)):
        ref = reference_pose(people[index[e]], float(times[e]))
        np.testing.assert_array_equal(positions[e], ref[0])
        np.testing.assert_array_equal(orientations[e], ref[1])
        np.testing.assert_array_equal(velocity[e], ref[2])
        assert scales[e] == people[index[e]]._scale
    for t in (-0.4, 0.0, 7.123, 33.3):  # every person's path point, one pass
        ground = bank.ground(t)
        assert ground.tolist() == [list(p.ground_position(t)) for p in people]


def test_pose_bank_kernels_equal_their_python_functions():
    people = _bank_people()
    bank = PoseBank(people)
    bank.arrays(np.arange(len(people)), 19.0)  # grids to 20 s
    rng = np.random.default_rng(4)
    m = 120
    index, times = rng.integers(0, len(people), m), np.concatenate([[-1.0, 25.0], rng.uniform(0.0, 19.0, m - 2)])
    out = []
    for fn in (person_module._bank_rows_into, person_module._bank_rows_into.py_func):
        arrays = [np.zeros((m, pose_tables.ROW_LENGTH)), np.zeros((m, 6)), np.zeros(m, np.int8), np.zeros(m),
                  np.zeros((m, 3, 3)), np.zeros((m, 4, 4)), np.zeros((m, 3))]
        code = fn(bank._grid, bank._length, bank.scales, index, times, person_module._WALK_ROWS,
                  person_module._RUN_ROWS, person_module._STAND_ROW, *arrays)
        out.append((code, arrays))
    assert out[0][0] == out[1][0] == person_module._GRID_SHORT  # 25 s is past the grids
    assert set(out[0][1][2].tolist()) == {0, 1, 2}  # done, one by one (before 0, blends), short
    for a, b in zip(out[0][1], out[1][1]):
        np.testing.assert_array_equal(a, b)
    ground = [np.zeros((len(people), 2)), np.zeros((len(people), 2))]
    assert person_module._bank_ground_into(bank._grid, bank._length, 12.5, ground[0])
    assert person_module._bank_ground_into.py_func(bank._grid, bank._length, 12.5, ground[1])
    np.testing.assert_array_equal(*ground)
    assert not person_module._bank_ground_into(bank._grid, bank._length, -0.1, ground[0])


def test_pose_bank_refuses_bad_entries():
    bank = PoseBank(_bank_people()[:3])
    with pytest.raises(ValueError, match=r"index: must lie in \[0, 2\]"):
        bank.arrays([0, 3], 1.0)
    with pytest.raises(ValueError, match="t_s: must be finite, got inf"):
        bank.arrays([0, 1], [1.0, math.inf])
    with pytest.raises(ValueError, match="one time or one per entry"):
        bank.arrays([0, 1], [1.0])
    one = bank.arrays([0, 2], np.int64(2))[1]  # a numpy scalar is one time for all
    np.testing.assert_array_equal(one, bank.arrays([0, 2], [2.0, 2.0])[1])
    assert bank.arrays([], 1.0)[1].shape == (0, NUM_SEGMENTS, 3)  # no entries
    assert PoseBank([]).ground(1.0).shape == (0, 2) and PoseBank([]).poses(None, 0.5) == []


def test_angular_margins_kernel_equals_the_formula():
    """The compiled culling margins against the formula written in Python (a lever arm: the
    parallax terms; none: the slack alone)."""
    rng = np.random.default_rng(6)
    centre = np.column_stack([rng.uniform(-25, 25, 500), rng.uniform(-25, 25, 500), rng.uniform(0, 1.8, 500)])
    half = rng.uniform(0.1, 1.0, (500, 3))
    lo, hi, pivot = centre - half, centre + half, np.array([0.0, 0.0, 0.55])
    for lever in (0.0, 0.09, 40.0):
        out = np.empty(500)
        world_module._angular_margins_into(lo, hi, pivot, lever, out)
        for j in range(500):
            gap = np.maximum(np.maximum(lo[j] - pivot, 0.0), pivot - hi[j])
            d = math.sqrt(float(gap @ gap))
            if lever == 0.0:
                ref = 0.01
            elif d <= lever:
                ref = math.pi
            else:
                steep = max(abs(lo[j, 2] - pivot[2]), abs(hi[j, 2] - pivot[2]))
                el = min(math.atan2(steep, max(math.hypot(gap[0], gap[1]), 1e-9)) + math.asin(lever / d), 1.5)
                ref = 0.01 + math.asin(lever / d) / max(math.cos(el), 1e-3)
            assert out[j] == pytest.approx(ref, rel=1e-14, abs=0)


def _bound_columns():
    from lidar_pitch_env.people.person import _BOUND_COLUMNS

    return _BOUND_COLUMNS


def _bound_radii():
    from lidar_pitch_env.people.person import _BOUND_RADII

    return _BOUND_RADII


def test_posing_only_reachable_people_gives_the_same_hits():
    """Each batch poses only the people its rays may meet; against posing everyone every batch."""
    scenario = crowd(12)
    out = []
    for everyone in (False, True):
        env = gym.make("LidarPitch-v0", scenario=scenario, disable_env_checker=True)
        world = env.unwrapped.world
        if everyone:
            pose_some = world._pose_some
            world._pose_some = lambda who, t, f=pose_some, w=world: f(list(range(len(w.people))), t)
        hits = []
        inner = world.cast
        world.cast = lambda *a, f=inner, log=hits: log.append(f(*a)) or log[-1]
        policy = load_policy("fixed-12")
        obs, _ = env.reset(seed=21)
        for _ in range(60):
            obs, *_ = env.step(policy.predict(obs)[0])
        out.append(hits)
        env.close()
    n_person = 0
    for a, b in zip(*out):
        np.testing.assert_array_equal(a.owner, b.owner)
        np.testing.assert_array_equal(a.segment, b.segment)
        # a ground hit answered by Bullet or by the plane differs in the last bits
        np.testing.assert_allclose(a.distance_m, b.distance_m, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.local_m, b.local_m, rtol=0, atol=1e-12)
        n_person += int((a.owner >= 0).sum())
    assert n_person > 100  # the crowd was hit


def episode(backend: str, scenario: str, seed: int, steps: int):
    env = gym.make("LidarPitch-v0", scenario=scenario, disable_env_checker=True)
    u = env.unwrapped
    if backend == "bullet":
        u.device.close()
        u.device = PitchDevice(u.device_config, u._h, backend="bullet")
    policy = load_policy("fixed-24")
    obs, _ = env.reset(seed=seed)
    observations, rewards = [], []
    for _ in range(steps):
        obs, reward, _, _, _ = env.step(policy.predict(obs)[0])
        observations.append(obs)
        rewards.append(reward)
    cloud = u.cloud
    env.close()
    return observations, rewards, cloud


def test_episode_on_the_analytic_head_matches_the_multibody():
    """Same observations bit for bit; rewards within 1e-9 (measured: 1.8e-15 over these 120 steps,
    1.2e-12 over 400: the scores read true geometry); the cloud's true points within 1e-9 m (measured: 3e-12 m over
    20 s), all from the head's angle differing in the last bits."""
    ref = episode("bullet", "multi-target", 3, 120)
    fast = episode("analytic", "multi-target", 3, 120)
    for a, b in zip(ref[0], fast[0]):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    np.testing.assert_allclose(ref[1], fast[1], rtol=0, atol=1e-9)
    ca, cb = ref[2], fast[2]
    np.testing.assert_array_equal(ca.owner, cb.owner)
    np.testing.assert_array_equal(ca.encoder_rad, cb.encoder_rad)
    np.testing.assert_allclose(ca.true_xyz, cb.true_xyz, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ca.pitch_rad, cb.pitch_rad, rtol=0, atol=1e-12)


def test_camera_boxes_equal_a_box_per_person_from_the_whole_mask():
    env = gym.make("LidarPitch-v0", scenario=crowd(10), camera=True, disable_env_checker=True)
    env.reset(seed=4)
    world = env.unwrapped.world
    cam, owners = world.camera, world._owner_of_body
    seen = 0
    for pitch in (-0.3, 0.0, 0.25):
        _, seg = cam.render(world.client, pitch, world.lighting)
        boxes = cam.boxes_from_mask(seg, owners, len(world.people))
        seg = seg.astype(np.int64)
        for k in range(len(world.people)):
            mine = (seg >= 0) & (seg < len(owners))
            mine[mine] = owners[seg[mine]] == k
            rows, cols = np.nonzero(mine)
            expected = None
            if len(rows) >= cam.config.min_box_pixels:
                expected = [float(cols.min()), float(rows.min()), float(cols.max() + 1), float(rows.max() + 1)]
            assert boxes[k] == expected
            seen += expected is not None
    assert seen > 5
    env.close()


def test_crowd_scenario_and_the_people_cap():
    scenario = get_scenario("crowd")
    assert len(scenario.people) == 20
    assert sum(p.motion == "static" for p in scenario.people) == 4
    walker = next(p for p in scenario.people if p.motion == "random")
    assert walker.speed_m_s == 2.0  # random pieces walk at 0.4-1 of it: 0.8-2 m/s
    ScenarioConfig(people=(PersonConfig(),) * 64)
    with pytest.raises(ValueError, match="people"):
        ScenarioConfig(people=(PersonConfig(),) * 65)
    with pytest.raises(ValueError, match="standing"):
        crowd(5, standing=6)
    env = gym.make("LidarPitch-v0", scenario=crowd(32), disable_env_checker=True)
    obs, info = env.reset(seed=0)
    for _ in range(5):
        obs, _, _, _, info = env.step(np.zeros(3))
    assert len(info["ground_truth"]) == 32
    env.close()


def test_compiled_path_integration_equals_the_python_loop():
    configs = [*crowd(5).people, *get_scenario("stop-and-go").people, *get_scenario("paper-random").people,
               *get_scenario("multi-target").people, PersonConfig(motion="random", speed_m_s=3.0, segment_s=0.005),
               PersonConfig(motion="line", speed_m_s=2.5, gait="run")]
    for i, config in enumerate(configs):
        fast, ref = (Person(config, np.random.default_rng(i)).path for _ in range(2))
        for _ in range(2):
            fast._extend()
            ref._extend_python()
        np.testing.assert_array_equal(fast._rows, ref._rows)
        assert fast._state == ref._state
        assert (fast._pieces, fast._piece_heading) == (ref._pieces, ref._piece_heading)
        if config.motion == "random":  # the draws go on as if none had been made ahead
            assert fast._draw_waypoint() == ref._draw_waypoint()
