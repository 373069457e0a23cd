"""The episode's assembled 3D point cloud: per-point time, pitch, beam and hit owner; PLY export.

Points are placed the way a real assembler places them (paper Eq. 1 with the measured range and
the encoder's pitch), not at the true hit points; ``true_xyz`` keeps the ground truth beside
them for scoring and pictures.
"""

from __future__ import annotations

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
        """Write a binary little-endian PLY (x, y, z, time, pitch, beam, owner), atomically.

        ``points`` replaces the assembled positions (e.g. a deskewed copy, or ``true_xyz``).
        """
        a = self._arrays()
        xyz = a["xyz"] if points is None else np.asarray(points)
        if xyz.shape != a["xyz"].shape:
            raise ValueError(f"points: expected shape {a['xyz'].shape}, got {xyz.shape}")
        n = len(xyz)
        dtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("time", "<f4"), ("pitch", "<f4"),
                          ("beam", "<i4"), ("owner", "<i4")])
        rec = np.empty(n, dtype=dtype)
        rec["x"], rec["y"], rec["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
        rec["time"], rec["pitch"] = a["time_s"], a["encoder_rad"]
        rec["beam"], rec["owner"] = a["beam"], a["owner"]
        header = (
            "ply\nformat binary_little_endian 1.0\ncomment lidar-pitch assembled cloud; owner: person index, "
            "-1 static, -2 ground\n"
            f"element vertex {n}\nproperty float x\nproperty float y\nproperty float z\nproperty float time\n"
            "property float pitch\nproperty int beam\nproperty int owner\nend_header\n"
        )
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(header.encode("ascii"))
            f.write(rec.tobytes())
        os.replace(tmp, path)
        return path


def read_ply(path: str | os.PathLike) -> np.ndarray:
    """Read a PLY written by :meth:`PointCloud.save_ply` into a structured array."""
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    n = next(int(line.split()[-1]) for line in header if line.startswith("element vertex"))
    dtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("time", "<f4"), ("pitch", "<f4"),
                      ("beam", "<i4"), ("owner", "<i4")])
    return np.frombuffer(data[end:], dtype=dtype, count=n)
