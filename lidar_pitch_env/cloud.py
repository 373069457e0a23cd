"""The episode's assembled 3D point cloud: per-point time, pitch, beam and hit owner; PLY and LAS export.

Points are placed the way a real assembler places them (paper Eq. 1 with the measured range and
the encoder's pitch), not at the true hit points; ``true_xyz`` keeps the ground truth beside
them for scoring and pictures.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

import numpy as np

_FIELDS = ("xyz", "true_xyz", "time_s", "pitch_rad", "encoder_rad", "beam", "range_m", "owner")


class PointCloud:
    """A growing cloud; ``append`` takes one step's returns, the properties concatenate."""

    def __init__(self) -> None:
        self._chunks: dict[str, list[np.ndarray]] = {name: [] for name in _FIELDS}
        self._cache: dict[str, np.ndarray] | None = None

    def append(self, **arrays: np.ndarray) -> None:
        """Add returns; keyword names are the fields (``xyz``, ``true_xyz``, ``time_s``, ...)."""
        missing = set(_FIELDS) - set(arrays)
        if missing:
            raise ValueError(f"PointCloud.append: missing fields {sorted(missing)}")
        for name in _FIELDS:
            self._chunks[name].append(np.asarray(arrays[name]))
        self._cache = None

    def _arrays(self) -> dict[str, np.ndarray]:
        if self._cache is None:
            empty = {"xyz": np.zeros((0, 3)), "true_xyz": np.zeros((0, 3))}
            self._cache = {
                name: (np.concatenate(chunks) if chunks else empty.get(name, np.zeros(0)))
                for name, chunks in self._chunks.items()
            }
            self._chunks = {name: [arr] for name, arr in self._cache.items()}
        return self._cache

    def __len__(self) -> int:
        return len(self._arrays()["time_s"])

    def __getattr__(self, name: str) -> np.ndarray:
        if name in _FIELDS:
            return self._arrays()[name]
        raise AttributeError(name)

    def deskewed(self, velocity_m_s: np.ndarray, reference_time_s: float, mask: np.ndarray | None = None) -> np.ndarray:
        """Points moved to where they would be at ``reference_time_s`` under a constant velocity.

        ``p' = p + v (t_ref - t)`` for the points in ``mask`` (all by default); the others keep
        their place. Returns a new (K, 3) array.
        """
        a = self._arrays()
        out = a["xyz"].copy()
        sel = np.ones(len(out), dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        dt = reference_time_s - a["time_s"][sel]
        out[sel] += dt[:, None] * np.asarray(velocity_m_s, dtype=float)[None, :]
        return out

    def save_ply(self, path: str | os.PathLike, points: np.ndarray | None = None) -> Path:
        """Write a binary little-endian PLY, atomically: per point ``x y z`` (float), ``time``
        (double, s since the episode's start: each ray's own firing time), ``pitch`` (float, the
        encoder's angle at that time, rad), ``beam`` (int, 0 = the rightmost of the 270 deg field),
        ``range`` (float, the measured range, m) and ``owner`` (int: person index, -1 static,
        -2 ground; ground truth).

        ``points`` replaces the assembled positions (e.g. a deskewed copy, or ``true_xyz``).
        """
        xyz = self._positions(points)
        a = self._arrays()
        rec = np.empty(len(xyz), dtype=PLY_DTYPE)
        rec["x"], rec["y"], rec["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
        rec["time"], rec["pitch"] = a["time_s"], a["encoder_rad"]
        rec["beam"], rec["range"], rec["owner"] = a["beam"], a["range_m"], a["owner"]
        props = "".join(f"property {_PLY_TYPES[rec.dtype[name].str]} {name}\n" for name in PLY_DTYPE.names)
        header = (
            "ply\nformat binary_little_endian 1.0\ncomment lidar-pitch assembled cloud; time: s since the "
            "episode's start; pitch: encoder angle, rad; owner: person index, -1 static, -2 ground\n"
            f"element vertex {len(rec)}\n{props}end_header\n"
        )
        return _atomic_write(path, lambda f: (f.write(header.encode("ascii")), f.write(rec.tobytes())))

    def save_las(self, path: str | os.PathLike, points: np.ndarray | None = None,
                 scale_m: float = 1e-4) -> Path:
        """Write LAS 1.4 (point format 6) with ``laspy`` (the ``formats`` extra), atomically.

        ``gps_time`` is each point's firing time (s since the episode's start), positions are
        stored to ``scale_m`` (0.1 mm), ``classification`` is 2 (ground) for ground returns, 1
        (unclassified) otherwise, and the extra dimensions ``pitch`` (float32, rad), ``beam``
        (uint16), ``range`` (float32, m) and ``owner`` (int16: person index, -1 static, -2
        ground; ground truth) keep the rest.
        """
        try:
            import laspy
        except ImportError as exc:  # pragma: no cover - the optional extra
            raise ImportError("LAS files need laspy: pip install 'lidar-pitch[formats]'") from exc
        xyz = self._positions(points)
        a = self._arrays()
        header = laspy.LasHeader(point_format=6, version="1.4")
        header.scales = np.full(3, scale_m)
        header.offsets = np.floor(xyz.min(axis=0)) if len(xyz) else np.zeros(3)
        header.add_extra_dims([laspy.ExtraBytesParams(name="pitch", type=np.float32, description="encoder rad"),
                               laspy.ExtraBytesParams(name="beam", type=np.uint16, description="beam index"),
                               laspy.ExtraBytesParams(name="range", type=np.float32, description="range m"),
                               laspy.ExtraBytesParams(name="owner", type=np.int16, description="person/-1/-2")])
        las = laspy.LasData(header)
        las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
        las.gps_time = a["time_s"]
        las.classification = np.where(a["owner"] == -2, 2, 1).astype(np.uint8)
        las.pitch = a["encoder_rad"].astype(np.float32)
        las.beam = a["beam"].astype(np.uint16)
        las.range = a["range_m"].astype(np.float32)
        las.owner = a["owner"].astype(np.int16)
        return _atomic_write(path, las.write)

    def _positions(self, points: np.ndarray | None) -> np.ndarray:
        a = self._arrays()
        xyz = a["xyz"] if points is None else np.asarray(points)
        if xyz.shape != a["xyz"].shape:
            raise ValueError(f"points: expected shape {a['xyz'].shape}, got {xyz.shape}")
        return xyz


#: the PLY's vertex record (``save_ply``)
PLY_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("time", "<f8"), ("pitch", "<f4"),
                      ("beam", "<i4"), ("range", "<f4"), ("owner", "<i4")])
_PLY_TYPES = {"<f4": "float", "<f8": "double", "<i4": "int", "<u1": "uchar", "<i2": "short", "<u2": "ushort"}


def _atomic_write(path: str | os.PathLike, write) -> Path:
    """Write a file through ``write(file_object)`` to a temporary beside it, then rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes the file private; the cloud is not
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def read_ply(path: str | os.PathLike) -> np.ndarray:
    """Read a binary little-endian PLY of one vertex element (as :meth:`PointCloud.save_ply`
    writes) into a structured array named by its properties."""
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    if "format binary_little_endian 1.0" not in header:
        raise ValueError(f"{path}: not a binary little-endian PLY")
    n = next(int(line.split()[-1]) for line in header if line.startswith("element vertex"))
    names = {v: k for k, v in _PLY_TYPES.items()}
    fields = [(line.split()[2], names[line.split()[1]]) for line in header if line.startswith("property ")]
    return np.frombuffer(data[end:], dtype=np.dtype(fields), count=n)
