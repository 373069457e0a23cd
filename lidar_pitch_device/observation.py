"""The observation codec: how the env writes what the device measures, and how policies read it.

One place for the conventions of ``LidarPitch-v0``'s observation (the env encodes with the
``encode_*`` functions, policies decode with :class:`ObservationCodec`):

| key | encoding |
|---|---|
| ``scan`` | ranges / ``range_max_m``, float32; 1.0 = no return |
| ``pitch`` | encoder angle now and at the scan's mid time, each / (pi/2), clipped to [-1, 1] |
| ``encoder`` | the encoder's counts at each 1 ms sample of the last step: ``round(angle / q - 0.5)``, so a count ``c`` stands for the angle ``(c + 0.5) q`` (the middle of its quantum ``q``) |
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lidar_pitch_device import validate as v
from lidar_pitch_device.config import DeviceConfig

PITCH_SCALE_RAD = math.pi / 2  # obs["pitch"] = angle / (pi / 2)


def encoder_quantum_rad(counts_per_turn: int) -> float:
    """One encoder count, ``q = 2 pi / counts_per_turn`` (rad)."""
    v.require(
        isinstance(counts_per_turn, int) and counts_per_turn > 0,
        "counts_per_turn",
        f"must be a positive integer, got {counts_per_turn!r}",
    )
    return 2.0 * math.pi / counts_per_turn


def encode_pitch(now_rad: float, scan_mid_rad: float) -> np.ndarray:
    """``obs["pitch"]`` of the encoder angle now and at the latest scan's mid time."""
    return np.clip(np.array([now_rad, scan_mid_rad], dtype=np.float32) / PITCH_SCALE_RAD, -1.0, 1.0)


def encode_counts(angles_rad: np.ndarray, quantum_rad: float) -> np.ndarray:
    """``obs["encoder"]``: the counts of encoder readings (each reading the middle of its count)."""
    return np.round(np.asarray(angles_rad) / quantum_rad - 0.5).astype(np.float32)


def encode_scan(ranges_m: np.ndarray, range_max_m: float) -> np.ndarray:
    """``obs["scan"]`` of ranges (m; ``inf`` for no return)."""
    values = np.asarray(ranges_m, dtype=np.float64) / range_max_m
    values[~np.isfinite(values)] = 1.0
    return values.astype(np.float32)


@dataclass(frozen=True)
class ObservationCodec:
    """Reads an observation back into SI units.

    :param device: the device whose observation it reads (encoder resolution, lidar range).
    """

    device: DeviceConfig

    @property
    def quantum_rad(self) -> float:
        return encoder_quantum_rad(self.device.encoder.counts_per_turn)

    def pitch_now_rad(self, obs) -> float:
        """The encoder angle at the observation's time."""
        return float(obs["pitch"][0]) * PITCH_SCALE_RAD

    def scan_pitch_rad(self, obs) -> float:
        """The encoder angle at the latest scan's mid time."""
        return float(obs["pitch"][1]) * PITCH_SCALE_RAD

    def encoder_rad(self, obs) -> list[float]:
        """The angles of the last step's 1 ms encoder samples, oldest first (Python floats)."""
        q = self.quantum_rad
        return [(c + 0.5) * q for c in np.asarray(obs["encoder"], dtype=np.float64).tolist()]

    def scan_ranges_m(self, obs) -> np.ndarray:
        """The latest scan's ranges (m, float64); no return becomes ``inf``."""
        s = np.asarray(obs["scan"], dtype=np.float64)
        return np.where(s < 1.0, s * self.device.lidar.range_max_m, np.inf)
