"""A recorded episode as a ROS 2 bag (MCAP or sqlite3), written with ``rosbags`` (pure Python, no ROS).

Topics (frames: ``base_link`` on the ground under the pitch axis, x forward, z up: the env's
world frame; ``head_link`` on the pitch axis; ``laser``; ``camera_link``; ``camera_optical_frame``):

| topic | type | rate | what |
|---|---|---|---|
| ``/scan`` | ``sensor_msgs/LaserScan`` | 50 Hz | every complete LMS111 scan in ``laser``; stamp = its first beam's firing time |
| ``/joint_states`` | ``sensor_msgs/JointState`` | 1 kHz | ``head_pitch``: the encoder's angle (front up > 0) |
| ``/tf`` | ``tf2_msgs/TFMessage`` | 1 kHz | ``base_link`` -> ``head_link`` at the encoder's angle |
| ``/tf_static`` | ``tf2_msgs/TFMessage`` | once | ``head_link`` -> ``laser``, ``camera_link``; ``camera_link`` -> ``camera_optical_frame`` |
| ``/cloud`` | ``sensor_msgs/PointCloud2`` | per sweep | the assembled points of one sweep in ``base_link``: ``x y z`` float32, ``t`` float32 (s after the stamp, the sweep's start), ``ring`` uint16 (the scan within the sweep), ``beam`` uint16 |
| ``/camera/image_raw`` | ``sensor_msgs/Image`` | camera rate | ``rgb8``, in ``camera_optical_frame`` (with the camera on) |
| ``/camera/camera_info`` | ``sensor_msgs/CameraInfo`` | camera rate | the pinhole ``K`` the env renders with, no distortion |
| ``/ground_truth/people`` | ``visualization_msgs/MarkerArray`` | 20 Hz | per person a ``CUBE`` (the body's box) and a ``TEXT_VIEW_FACING`` label with its speed |
| ``/ground_truth/cloud`` | ``sensor_msgs/PointCloud2`` | per sweep | the same returns at their true positions, ``owner`` int16 (person index, -1 static, -2 ground) |

Each message's log time is when its data is complete (a scan's last beam, a sweep's end); the
header stamps are the env's clock plus ``time_origin_ns`` (default 0: stamp = env time).
A path ending in ``.mcap`` or ``.db3`` gets one storage file (Foxglove opens it; ``ros2 bag
play`` too, with ``-s mcap`` on Humble); any other path a rosbag2 directory
(``metadata.yaml`` and the storage file).
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lidar_pitch_device.calibration import HEAD_TO_CV

if TYPE_CHECKING:
    from lidar_pitch_env.recorder import EpisodeRecorder

FRAMES = {"base": "base_link", "head": "head_link", "laser": "laser", "camera": "camera_link",
          "optical": "camera_optical_frame"}
JOINT = "head_pitch"
_POINT_FIELDS = (("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("t", 12, 7), ("ring", 16, 4), ("beam", 18, 4))
_TRUTH_FIELDS = (("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("owner", 12, 3))  # 7 FLOAT32, 4 UINT16, 3 INT16


def _import_rosbags():
    try:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:  # pragma: no cover - the optional extra
        raise ImportError("ROS 2 bags need rosbags: pip install 'lidar-pitch[formats]'") from exc
    return StoragePlugin, Writer, get_typestore(Stores.ROS2_HUMBLE)


def _quaternion_of(matrix: np.ndarray) -> tuple[float, float, float, float]:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(matrix).as_quat()
    return float(x), float(y), float(z), float(w)


class _Messages:
    """Builders of the standard messages over one typestore."""

    def __init__(self, typestore, origin_ns: int) -> None:
        self.ts = typestore
        self.T = typestore.types
        self.origin_ns = int(origin_ns)

    def ns(self, t_s: float) -> int:
        return self.origin_ns + int(round(t_s * 1e9))

    def header(self, t_s: float, frame: str):
        ns = self.ns(t_s)
        return self.T["std_msgs/msg/Header"](stamp=self.T["builtin_interfaces/msg/Time"](sec=ns // 10**9,
                                                                                           nanosec=ns % 10**9),
                                             frame_id=frame)

    def transform(self, t_s: float, parent: str, child: str, xyz, quat):
        T = self.T
        return T["geometry_msgs/msg/TransformStamped"](
            header=self.header(t_s, parent), child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
                rotation=T["geometry_msgs/msg/Quaternion"](x=quat[0], y=quat[1], z=quat[2], w=quat[3])))

    def cloud(self, t_s: float, frame: str, fields, step: int, data: np.ndarray):
        T = self.T
        pf = T["sensor_msgs/msg/PointField"]
        n = len(data)
        return T["sensor_msgs/msg/PointCloud2"](
            header=self.header(t_s, frame), height=1, width=n,
            fields=[pf(name=name, offset=off, datatype=dt, count=1) for name, off, dt in fields],
            is_bigendian=False, point_step=step, row_step=step * n,
            data=np.frombuffer(data.tobytes(), dtype=np.uint8), is_dense=True)

    def serialize(self, msg) -> bytes:
        return self.ts.serialize_cdr(msg, msg.__msgtype__)


def write_bag(recording: EpisodeRecorder, path: str | os.PathLike, storage: str | None = None,
              time_origin_ns: int = 0) -> Path:
    """Write a recorded episode as a ROS 2 bag; see the module docstring for its topics.

    :param recording: an :class:`~lidar_pitch_env.recorder.EpisodeRecorder` after its episode.
    :param path: ``*.mcap`` or ``*.db3`` for one storage file, else a rosbag2 directory.
    :param storage: ``"mcap"`` (default, or as the suffix says) or ``"sqlite3"``.
    :param time_origin_ns: added to every stamp (e.g. a wall-clock epoch); 0 keeps the env's clock.
    :returns: the path written. An existing bag (file, or directory with ``metadata.yaml``) is
        replaced; any other existing directory is refused.
    """
    StoragePlugin, Writer, typestore = _import_rosbags()
    path = Path(path)
    suffix = path.suffix.lower()
    if storage is None:
        storage = "sqlite3" if suffix == ".db3" else "mcap"
    if storage not in ("mcap", "sqlite3"):
        raise ValueError(f"storage: must be 'mcap' or 'sqlite3', got {storage!r}")
    if suffix in (".mcap", ".db3") and suffix != {"mcap": ".mcap", "sqlite3": ".db3"}[storage]:
        raise ValueError(f"storage: {storage!r} does not write a {suffix} file")
    if suffix in (".mcap", ".db3") and path.is_dir():
        raise ValueError(f"path: {path} is a directory; a {suffix} path must name a file")
    if suffix not in (".mcap", ".db3") and path.exists() and not (path / "metadata.yaml").is_file():
        raise ValueError(f"path: {path} exists and is not a rosbag2 directory (no metadata.yaml): not replacing it")
    if not recording.records:
        raise ValueError("recording: no episode recorded (call reset() and step() first)")
    m = _Messages(typestore, time_origin_ns)
    messages = _episode_messages(recording, m)  # (log time ns, topic, type, bytes)
    topics: dict[str, str] = {}
    for _, topic, msgtype, _ in messages:
        topics.setdefault(topic, msgtype)
    messages.sort(key=lambda item: item[0])  # stable: equal times keep their topic order
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    path.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(dir=path.parent, prefix=".bag-"))
    try:
        bag_dir = work / (path.stem if suffix in (".mcap", ".db3") else path.name)
        with Writer(bag_dir, version=8, storage_plugin=plugin) as writer:
            conns = {topic: writer.add_connection(topic, msgtype, typestore=typestore,
                                                  offered_qos_profiles=_qos(topic))
                     for topic, msgtype in topics.items()}
            for log_ns, topic, _, data in messages:
                writer.write(conns[topic], log_ns, data)
        if suffix in (".mcap", ".db3"):
            os.replace(next(p for p in bag_dir.iterdir() if p.suffix == suffix), path)
        else:
            if path.exists():  # an earlier bag (checked above)
                shutil.rmtree(path)
            os.replace(bag_dir, path)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return path


def _qos(topic: str):
    """``/tf_static`` is offered transient-local, as ``tf2_ros`` publishes it (late joiners get it)."""
    if topic != "/tf_static":
        return ()
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    zero = QosTime(sec=0, nsec=0)
    return (Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, zero, zero,
                QosLiveliness.AUTOMATIC, zero, False),)


def _episode_messages(rec: EpisodeRecorder, m: _Messages) -> list[tuple[int, str, str, bytes]]:
    f = rec.facts
    out: list[tuple[int, str, str, bytes]] = []

    def add(log_s: float, topic: str, msg) -> None:
        out.append((m.ns(log_s), topic, msg.__msgtype__, m.serialize(msg)))

    T = m.T
    # static transforms, at the episode's start
    optical_q = _quaternion_of(HEAD_TO_CV.T)  # the optical axes expressed in camera_link
    static = T["tf2_msgs/msg/TFMessage"](transforms=[
        m.transform(0.0, FRAMES["head"], FRAMES["laser"], f.lidar_offset_m, (0.0, 0.0, 0.0, 1.0)),
        m.transform(0.0, FRAMES["head"], FRAMES["camera"], f.camera_offset_m, (0.0, 0.0, 0.0, 1.0)),
        m.transform(0.0, FRAMES["camera"], FRAMES["optical"], (0.0, 0.0, 0.0), optical_q),
    ])
    add(0.0, "/tf_static", static)
    # the head: joint state and base -> head at every encoder sample
    times, angles = rec.encoder()
    joint = T["sensor_msgs/msg/JointState"]
    tfm = T["tf2_msgs/msg/TFMessage"]
    pivot = (0.0, 0.0, f.pivot_height_m)
    empty = np.zeros(0, dtype=np.float64)
    for t, a in zip(times.tolist(), angles.tolist()):
        # the joint's axis is -y: a positive pitch lifts the front (a rotation of -a about y)
        add(t, "/joint_states", joint(header=m.header(t, ""), name=[JOINT], position=np.array([a]),
                                      velocity=empty, effort=empty))
        add(t, "/tf", tfm(transforms=[m.transform(t, FRAMES["base"], FRAMES["head"], pivot,
                                                  (0.0, -math.sin(a / 2.0), 0.0, math.cos(a / 2.0)))]))
    # the scans
    scan_t, ranges = rec.scans()
    scan = T["sensor_msgs/msg/LaserScan"]
    inc = float(f.beam_angles_rad[1] - f.beam_angles_rad[0])
    time_inc = float(f.fire_offsets_s[1] - f.fire_offsets_s[0])
    for t, r in zip(scan_t.tolist(), ranges):
        add(t + float(f.fire_offsets_s[-1]), "/scan", scan(
            header=m.header(t, FRAMES["laser"]), angle_min=float(f.beam_angles_rad[0]),
            angle_max=float(f.beam_angles_rad[-1]), angle_increment=inc, time_increment=time_inc,
            scan_time=float(f.scan_period_s), range_min=float(f.range_min_m), range_max=float(f.range_max_m),
            ranges=r.astype(np.float32), intensities=np.zeros(0, dtype=np.float32)))
    # the clouds, one per sweep
    for start, end, sel in sweep_slices(rec):
        cloud = rec.cloud
        k = np.round((cloud.time_s[sel] - f.fire_offsets_s[cloud.beam[sel]]) / f.scan_period_s).astype(np.int64)
        pts = np.zeros(len(k), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("t", "<f4"), ("ring", "<u2"),
                                      ("beam", "<u2")])
        xyz = cloud.xyz[sel]
        pts["x"], pts["y"], pts["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
        pts["t"] = cloud.time_s[sel] - start
        pts["ring"] = k - (k.min() if len(k) else 0)
        pts["beam"] = cloud.beam[sel]
        add(end, "/cloud", m.cloud(start, FRAMES["base"], _POINT_FIELDS, 20, pts))
        truth = np.zeros(len(k), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("owner", "<i2")])
        true_xyz = cloud.true_xyz[sel]
        truth["x"], truth["y"], truth["z"] = true_xyz[:, 0], true_xyz[:, 1], true_xyz[:, 2]
        truth["owner"] = cloud.owner[sel]
        add(end, "/ground_truth/cloud", m.cloud(start, FRAMES["base"], _TRUTH_FIELDS, 14, truth))
    # the camera
    w, h = f.image_size_px
    kmat = f.camera_intrinsics
    pmat = np.hstack([kmat, np.zeros((3, 1))])
    for r in rec.records:
        if r.image is None:
            continue
        add(r.time_s, "/camera/image_raw", T["sensor_msgs/msg/Image"](
            header=m.header(r.time_s, FRAMES["optical"]), height=h, width=w, encoding="rgb8", is_bigendian=0,
            step=3 * w, data=np.ascontiguousarray(r.image, dtype=np.uint8).reshape(-1)))
        add(r.time_s, "/camera/camera_info", T["sensor_msgs/msg/CameraInfo"](
            header=m.header(r.time_s, FRAMES["optical"]), height=h, width=w, distortion_model="plumb_bob",
            d=np.zeros(5), k=kmat.reshape(-1).astype(np.float64), r=np.eye(3).reshape(-1), p=pmat.reshape(-1),
            binning_x=0, binning_y=0,
            roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)))
    # the people's ground truth
    for r in rec.records:
        add(r.time_s, "/ground_truth/people", _people_markers(m, r))
    return out


def sweep_slices(rec: EpisodeRecorder):
    """``(start_s, end_s, mask)`` of the cloud's points in each sweep (empty sweeps left out)."""
    edges = rec.sweep_edges_s()
    times = rec.cloud.time_s
    idx = np.searchsorted(edges, times, side="right") - 1
    idx = np.clip(idx, 0, len(edges) - 2)
    for j in range(len(edges) - 1):
        sel = idx == j
        if sel.any():
            yield float(edges[j]), float(edges[j + 1]), sel


def _people_markers(m: _Messages, r):
    T = m.T
    marker, point, pose = T["visualization_msgs/msg/Marker"], T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Pose"]
    q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
    duration = T["builtin_interfaces/msg/Duration"]
    colour = T["std_msgs/msg/ColorRGBA"]
    items = []
    for k, p in enumerate(r.people):
        centre = 0.5 * (p.box_min_m + p.box_max_m)
        size = p.box_max_m - p.box_min_m
        common = dict(header=m.header(r.time_s, FRAMES["base"]), lifetime=duration(sec=0, nanosec=0),
                      frame_locked=False, points=[], colors=[], texture_resource="",
                      texture=T["sensor_msgs/msg/CompressedImage"](header=m.header(r.time_s, ""), format="",
                                                                   data=np.zeros(0, dtype=np.uint8)),
                      uv_coordinates=[], mesh_resource="", mesh_use_embedded_materials=False,
                      mesh_file=T["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, dtype=np.uint8)))
        items.append(marker(ns="people", id=k, type=1, action=0,  # CUBE, ADD
                            pose=pose(position=point(x=float(centre[0]), y=float(centre[1]), z=float(centre[2])),
                                      orientation=q),
                            scale=T["geometry_msgs/msg/Vector3"](x=float(size[0]), y=float(size[1]), z=float(size[2])),
                            color=colour(r=1.0, g=0.3, b=0.1, a=0.4), text="", **common))
        speed = float(np.hypot(*p.velocity_m_s[:2]))
        items.append(marker(ns="people_labels", id=k, type=9, action=0,  # TEXT_VIEW_FACING
                            pose=pose(position=point(x=float(centre[0]), y=float(centre[1]),
                                                     z=float(p.box_max_m[2] + 0.2)), orientation=q),
                            scale=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.25),
                            color=colour(r=1.0, g=1.0, b=1.0, a=1.0),
                            text=f"person {k}: {p.height_m:.2f} m, {speed:.2f} m/s", **common))
    return T["visualization_msgs/msg/MarkerArray"](markers=items)


__all__ = ["FRAMES", "JOINT", "sweep_slices", "write_bag"]
