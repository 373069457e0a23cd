"""An episode in the formats robotics tools open, each read back by an independent reader:
ROS 2 bags with ``rosbags``, PLY with ``plyfile``, LAS 1.4 with ``laspy``."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import lidar_pitch_env  # noqa: F401
from lidar_pitch_env.recorder import EpisodeRecorder
from policies import load_policy

rosbags = pytest.importorskip("rosbags")
from rosbags.rosbag2 import Reader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

STEPS = 40  # 2 s: two sweep reversals of fixed-24 over its 50 deg range would take longer; one is enough


@pytest.fixture(scope="module")
def episode():
    """A 2 s episode with the camera, recorded; what the policy saw kept beside it."""
    env = EpisodeRecorder(gym.make("LidarPitch-v0", scenario="paper-3ms", camera=True, disable_env_checker=True))
    policy = load_policy("fixed-24")
    obs, info = env.reset(seed=3)
    policy.reset()
    seen = [obs]
    for _ in range(STEPS):
        action, _ = policy.predict(obs, deterministic=True)
        obs, *_ = env.step(action)
        seen.append(obs)
    yield env, seen
    env.close()


def _read(path):
    """Every message of a bag: topic -> list of (log time ns, message), and the connections."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    out: dict[str, list] = {}
    with Reader(path) as reader:
        conns = {c.topic: c for c in reader.connections}
        for conn, log_ns, raw in reader.messages():
            out.setdefault(conn.topic, []).append((log_ns, store.deserialize_cdr(raw, conn.msgtype)))
    return out, conns


def _stamp_s(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _points(msg, dtype) -> np.ndarray:
    names = [f.name for f in msg.fields]
    assert names == list(dtype.names)
    assert [f.offset for f in msg.fields] == [dtype.fields[n][1] for n in dtype.names]
    assert msg.point_step == dtype.itemsize and msg.width * msg.point_step == len(msg.data)
    return np.frombuffer(bytes(msg.data), dtype=dtype)


@pytest.fixture(scope="module")
def bag_path(episode, tmp_path_factory):
    env, _ = episode
    return env.write_bag(tmp_path_factory.mktemp("bag") / "episode.mcap")


@pytest.fixture(scope="module")
def bag(bag_path):
    return _read(bag_path)


def test_bag_is_an_mcap_file_foxglove_can_decode(bag_path, bag):
    """Foxglove's own MCAP reader (the ``mcap`` package): CRCs, ros2msg schemas with their text, CDR,
    messages in log-time order through the file."""
    reader_mod = pytest.importorskip("mcap.reader")
    msgs, _ = bag
    with open(bag_path, "rb") as f:
        reader = reader_mod.make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        logs = [message.log_time for _, _, message in reader.iter_messages(log_time_order=False)]
    assert summary.statistics.message_count == len(logs) == sum(len(v) for v in msgs.values())
    assert logs == sorted(logs)
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg" and len(schema.data) > 0


def test_bag_topics_types_and_counts(episode, bag):
    env, _ = episode
    msgs, conns = bag
    types = {t: c.msgtype for t, c in conns.items()}
    assert types == {
        "/tf_static": "tf2_msgs/msg/TFMessage", "/tf": "tf2_msgs/msg/TFMessage",
        "/joint_states": "sensor_msgs/msg/JointState", "/scan": "sensor_msgs/msg/LaserScan",
        "/cloud": "sensor_msgs/msg/PointCloud2", "/ground_truth/cloud": "sensor_msgs/msg/PointCloud2",
        "/camera/image_raw": "sensor_msgs/msg/Image", "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
        "/ground_truth/people": "visualization_msgs/msg/MarkerArray",
    }
    assert len(msgs["/joint_states"]) == len(msgs["/tf"]) == 1 + 50 * STEPS  # 1 kHz, and the reset's sample
    end_s = STEPS * 0.05
    assert len(msgs["/scan"]) == math.floor((end_s - 0.015) / 0.02) + 1  # complete 50 Hz scans
    assert len(msgs["/camera/image_raw"]) == len(msgs["/camera/camera_info"]) == STEPS + 1  # 20 Hz from reset
    assert len(msgs["/ground_truth/people"]) == STEPS + 1
    assert len(msgs["/cloud"]) == len(msgs["/ground_truth/cloud"]) == len(env.sweep_edges_s()) - 1 >= 2


def test_bag_stamps_follow_the_env_clock(episode, bag):
    env, _ = episode
    msgs, _ = bag
    for topic, items in msgs.items():
        logs = [t for t, _ in items]
        assert logs == sorted(logs), topic
        if topic != "/tf_static":
            stamps = [_stamp_s(m) if hasattr(m, "header") else _stamp_s(m.transforms[0] if topic == "/tf"
                                                                           else m.markers[0]) for _, m in items]
            assert np.all(np.diff(stamps) > 0), topic
            assert all(log * 1e-9 >= s - 1e-9 for log, s in zip(logs, stamps)), topic  # logged once complete
    joint_t = np.array([_stamp_s(m) for _, m in msgs["/joint_states"]])
    np.testing.assert_allclose(joint_t, np.concatenate([[0.0], np.arange(1, 50 * STEPS + 1) * 1e-3]), atol=1e-9)
    scan_t = np.array([_stamp_s(m) for _, m in msgs["/scan"]])
    np.testing.assert_allclose(scan_t, np.arange(len(scan_t)) * 0.02, atol=1e-9)
    frame_t = np.array([_stamp_s(m) for _, m in msgs["/camera/image_raw"]])
    np.testing.assert_allclose(frame_t, [r.time_s for r in env.records], atol=1e-9)
    np.testing.assert_allclose(frame_t, np.arange(STEPS + 1) * 0.05, atol=1e-9)
    cloud_t = [_stamp_s(m) for _, m in msgs["/cloud"]]
    np.testing.assert_allclose(cloud_t, env.sweep_edges_s()[:-1], atol=1e-9)


def test_bag_frames_and_the_head_transform(episode, bag):
    env, seen = episode
    msgs, _ = bag
    (_, static), = msgs["/tf_static"]
    pairs = {(t.header.frame_id, t.child_frame_id) for t in static.transforms}
    assert pairs == {("head_link", "laser"), ("head_link", "camera_link"), ("camera_link", "camera_optical_frame")}
    assert {(m.transforms[0].header.frame_id, m.transforms[0].child_frame_id) for _, m in msgs["/tf"]} == {
        ("base_link", "head_link")}
    assert {m.header.frame_id for _, m in msgs["/scan"]} == {"laser"}
    assert {m.header.frame_id for _, m in msgs["/cloud"]} == {"base_link"}
    assert {m.header.frame_id for _, m in msgs["/camera/image_raw"]} == {"camera_optical_frame"}
    # the joint is the encoder: the bag's last 50 samples of each step decode the step's obs["encoder"]
    q = 2 * math.pi / 4096
    joint = np.array([m.position[0] for _, m in msgs["/joint_states"]])
    np.testing.assert_allclose(joint[1:].reshape(STEPS, 50), (np.stack([o["encoder"] for o in seen[1:]]) + 0.5) * q)
    # the transform base -> head at a return's firing time carries the laser's ray onto the assembled point
    tf_t = np.array([_stamp_s(m.transforms[0]) for _, m in msgs["/tf"]])
    quats = np.array([[m.transforms[0].transform.rotation.__getattribute__(a) for a in "xyzw"] for _, m in msgs["/tf"]])
    trans = np.array([[getattr(m.transforms[0].transform.translation, a) for a in "xyz"] for _, m in msgs["/tf"]])
    from scipy.spatial.transform import Rotation

    cloud = env.cloud
    pick = np.random.default_rng(0).choice(len(cloud), 500, replace=False)
    j = np.clip(np.searchsorted(tf_t, cloud.time_s[pick]), 0, len(tf_t) - 1)  # the sample at or after
    alpha = env.facts.beam_angles_rad[cloud.beam[pick]]
    r = cloud.range_m[pick]
    in_laser = np.stack([r * np.cos(alpha), r * np.sin(alpha), np.zeros_like(r)], axis=1)
    world = Rotation.from_quat(quats[j]).apply(in_laser) + trans[j]
    err = np.linalg.norm(world - cloud.xyz[pick], axis=1)
    assert np.all(err <= 2.5 * q * r + 1e-4)  # within the encoder's quantum and the 1 ms sampling


def test_bag_scans_are_the_env_scans(episode, bag):
    env, seen = episode
    msgs, _ = bag
    scans = [m for _, m in msgs["/scan"]]
    s = scans[0]
    assert s.angle_min == pytest.approx(-math.radians(135)) and s.angle_max == pytest.approx(math.radians(135))
    assert s.angle_increment == pytest.approx(math.radians(0.5)) and len(s.ranges) == 541
    assert s.scan_time == pytest.approx(0.02) and s.time_increment == pytest.approx(0.75 * 0.02 / 540)
    assert (s.range_min, s.range_max) == (0.5, 20.0)
    # obs["scan"] is the latest complete scan at each step's end: the bag's scan of that index
    for step, obs in enumerate(seen[1:], start=1):
        k = math.floor((step * 0.05 - 0.015) / 0.02 - 1e-9)
        ranges = np.asarray(scans[k].ranges, dtype=np.float64)
        expect = np.where(np.isfinite(ranges), ranges / 20.0, 1.0)
        np.testing.assert_allclose(obs["scan"], expect, atol=2e-7)
    assert sum(int(np.isfinite(m.ranges).sum()) for m in scans) <= len(env.cloud)


def test_bag_clouds_are_the_env_cloud(episode, bag):
    env, _ = episode
    msgs, _ = bag
    dtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("t", "<f4"), ("ring", "<u2"), ("beam", "<u2")])
    parts = [(_stamp_s(m), _points(m, dtype)) for _, m in msgs["/cloud"]]
    pts = np.concatenate([p for _, p in parts])
    cloud = env.cloud
    assert len(pts) == len(cloud)
    np.testing.assert_array_equal(np.stack([pts["x"], pts["y"], pts["z"]], axis=1), cloud.xyz.astype(np.float32))
    times = np.concatenate([stamp + p["t"].astype(np.float64) for stamp, p in parts])
    np.testing.assert_allclose(times, cloud.time_s, atol=2e-6)  # float32 offsets
    np.testing.assert_array_equal(pts["beam"], cloud.beam)
    for _, p in parts:  # ring: the scan within the sweep, from 0, never decreasing
        assert p["ring"][0] == 0 and np.all(np.diff(p["ring"].astype(int)) >= 0)
    truth = np.concatenate([_points(m, np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("owner", "<i2")]))
                            for _, m in msgs["/ground_truth/cloud"]])
    np.testing.assert_array_equal(truth["owner"], cloud.owner)
    np.testing.assert_array_equal(truth["x"], cloud.true_xyz[:, 0].astype(np.float32))


def test_bag_camera_and_people(episode, bag):
    env, seen = episode
    msgs, _ = bag
    info = msgs["/camera/camera_info"][0][1]
    np.testing.assert_allclose(np.asarray(info.k).reshape(3, 3), env.unwrapped.world.camera.intrinsics)
    assert (info.width, info.height) == (320, 240)
    for (_, img), obs in zip(msgs["/camera/image_raw"], seen):
        assert img.encoding == "rgb8" and img.step == 960
        np.testing.assert_array_equal(np.asarray(img.data).reshape(240, 320, 3), obs["image"])
    for (_, markers), rec in zip(msgs["/ground_truth/people"], env.records):
        cubes = [m for m in markers.markers if m.ns == "people"]
        assert len(cubes) == len(rec.people) == 1 and cubes[0].type == 1
        person = rec.people[0]
        centre = np.array([cubes[0].pose.position.x, cubes[0].pose.position.y])
        np.testing.assert_allclose(centre, person.position_m[:2], atol=0.5)
        assert cubes[0].scale.z == pytest.approx(person.box_max_m[2] - person.box_min_m[2])


def test_bag_sqlite3_and_directory_storage(episode, tmp_path):
    env, _ = episode
    db3 = env.write_bag(tmp_path / "episode.db3")
    directory = env.write_bag(tmp_path / "episode_bag", storage="sqlite3")
    assert (directory / "metadata.yaml").exists()
    for path in (db3, directory):
        with Reader(path) as reader:
            counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts["/tf"] == 1 + 50 * STEPS and counts["/camera/image_raw"] == STEPS + 1
    with pytest.raises(ValueError, match="storage"):
        env.write_bag(tmp_path / "x.mcap", storage="sqlite3")
    assert env.write_bag(directory, storage="sqlite3") == directory  # an earlier bag is replaced
    other = tmp_path / "not_a_bag"
    other.mkdir()
    (other / "keep.txt").write_text("x")
    with pytest.raises(ValueError, match="not a rosbag2 directory"):
        env.write_bag(other)
    assert (other / "keep.txt").exists()


def test_ply_reads_back_with_plyfile(episode, tmp_path):
    plyfile = pytest.importorskip("plyfile")
    env, _ = episode
    cloud = env.cloud
    path = env.unwrapped.save_cloud(tmp_path / "cloud.ply")
    vertex = plyfile.PlyData.read(str(path))["vertex"]
    assert vertex.count == len(cloud) > 1000
    assert [p.name for p in vertex.properties] == ["x", "y", "z", "time", "pitch", "beam", "range", "owner"]
    np.testing.assert_array_equal(vertex["x"], cloud.xyz[:, 0].astype(np.float32))
    np.testing.assert_array_equal(vertex["time"], cloud.time_s)  # double: each ray's own firing time
    np.testing.assert_array_equal(vertex["pitch"], cloud.encoder_rad.astype(np.float32))
    np.testing.assert_array_equal(vertex["beam"], cloud.beam)
    np.testing.assert_array_equal(vertex["owner"], cloud.owner)
    assert set(np.unique(vertex["owner"])) >= {0, -2}  # the person and the ground


def test_las_reads_back_with_laspy(episode, tmp_path):
    laspy = pytest.importorskip("laspy")
    env, _ = episode
    cloud = env.cloud
    path = cloud.save_las(tmp_path / "cloud.las")
    las = laspy.read(str(path))
    assert (las.header.version.major, las.header.version.minor) == (1, 4) and las.header.point_format.id == 6
    assert las.header.point_count == len(cloud)
    np.testing.assert_allclose(np.stack([las.x, las.y, las.z], axis=1), cloud.xyz, atol=0.6e-4)  # 0.1 mm grid
    np.testing.assert_array_equal(np.asarray(las.gps_time), cloud.time_s)
    np.testing.assert_array_equal(np.asarray(las.owner), cloud.owner)
    np.testing.assert_array_equal(np.asarray(las.beam), cloud.beam)
    np.testing.assert_allclose(np.asarray(las.pitch), cloud.encoder_rad, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(las.classification) == 2, cloud.owner == -2)


def test_video_mp4_has_a_frame_per_step(episode, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    import json
    import shutil
    import subprocess

    env, _ = episode
    path = env.write_video(tmp_path / "episode.mp4", title="test")
    ffprobe = shutil.which("ffprobe")
    if ffprobe is not None:  # Debian's ffmpeg: an independent reader
        out = subprocess.run([ffprobe, "-v", "error", "-count_frames", "-select_streams", "v:0", "-show_entries",
                              "stream=nb_read_frames,width,height,codec_name,avg_frame_rate", "-of", "json",
                              str(path)], capture_output=True, text=True, check=True)
        stream = json.loads(out.stdout)["streams"][0]
        assert int(stream["nb_read_frames"]) == STEPS + 1
        assert (stream["width"], stream["height"], stream["codec_name"]) == (1072, 400, "h264")
        assert stream["avg_frame_rate"] == "20/1"
    else:  # the ffmpeg binary imageio-ffmpeg ships
        import imageio.v2 as imageio

        with imageio.get_reader(path) as reader:
            assert sum(1 for _ in reader) == STEPS + 1


def test_video_gif_and_its_boxes(episode, tmp_path):
    from PIL import Image

    from lidar_pitch_env.video import _DETECTION, _TRUTH, frames

    env, _ = episode
    gif = Image.open(env.write_video(tmp_path / "episode.gif"))
    assert gif.n_frames == STEPS // 2 + 1  # every other step at half size
    assert gif.size == (536, 200)
    # without detections the camera panel draws the ground-truth boxes in their colour, with them the detector's
    seen_truth = any(p.bbox_px is not None for r in env.records for p in r.people)
    assert seen_truth
    first = next(frames(env))  # the reset's frame: the person in view
    assert np.any(np.all(first == _TRUTH, axis=-1))
    env.annotate(detections=np.array([[10.0, 20.0, 60.0, 120.0, 0.9]]))
    try:
        shown = list(frames(env))[-1]
        assert np.any(np.all(shown == _DETECTION, axis=-1))
    finally:
        env.records[-1].annotations.clear()


def test_recording_does_not_change_the_episode(episode):
    env, seen = episode
    plain = gym.make("LidarPitch-v0", scenario="paper-3ms", camera=True, disable_env_checker=True)
    policy = load_policy("fixed-24")
    obs, _ = plain.reset(seed=3)
    policy.reset()
    for k in range(1, 11):
        action, _ = policy.predict(obs, deterministic=True)
        obs, *_ = plain.step(action)
        for key in obs:
            np.testing.assert_array_equal(obs[key], seen[k][key])
    n = len(plain.unwrapped.cloud)
    np.testing.assert_array_equal(plain.unwrapped.cloud.xyz, env.cloud.xyz[:n])
    plain.close()


def test_cloud_files_are_not_private(episode, tmp_path):
    import os
    import stat

    env, _ = episode
    umask = os.umask(0o022)
    try:
        for path in (env.cloud.save_ply(tmp_path / "c.ply"), env.cloud.save_las(tmp_path / "c.las")):
            assert stat.S_IMODE(path.stat().st_mode) == 0o644
    finally:
        os.umask(umask)
