"""The interface every policy shares: Stable-Baselines3's ``predict`` call.

``predict(observation, state=None, episode_start=None, deterministic=True) -> (action, state)``,
so that ``evaluate.py`` runs an analytic policy and a trained SB3 model alike. A policy reads
only the observation (what the device measures); a policy that reads ground truth from
``info`` says so in its name (``-oracle``) and gets it through :meth:`Policy.observe_info`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from lidar_pitch_device.config import SweepLimits


class Policy:
    """Base class of the named policies.

    :param action_type: the env's action type this policy outputs (``sweep`` or ``voltage``).
    :param sweep: the env's sweep-action mapping (part of the action space, not of the state).
    :param dt_s: the env's control period.
    """

    name = "policy"
    uses_ground_truth = False  # reads info["ground_truth"] (an oracle, named so)
    requires_camera = False  # needs obs["image"] (the env must be made with camera=True)
    camera_frame_rate_hz: float | None = None  # the camera rate it is run with (None: the env's default)

    def __init__(self, action_type: str = "sweep", sweep: SweepLimits | None = None, dt_s: float = 0.05) -> None:
        if action_type not in ("sweep", "voltage"):
            raise ValueError(f"action_type: must be 'sweep' or 'voltage', got {action_type!r}")
        self.action_type = action_type
        self.sweep = sweep or SweepLimits()
        self.dt_s = dt_s

    def reset(self) -> None:
        """Forget the last episode (called on ``episode_start``)."""

    def observe_info(self, info: dict[str, Any]) -> None:
        """Oracle policies read ground truth here; the others ignore it."""

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        raise NotImplementedError

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """SB3's call: returns ``(action, state)``; ``state`` is passed through unchanged."""
        if episode_start is not None and bool(np.any(episode_start)):
            self.reset()
        return self.act(observation), state

    def weight_files(self) -> list[Path]:
        """The files of trained weights (or measured data) this policy acts on: what changes its
        episodes besides its code and options. The comparison keys its episode log on their digest,
        so that ``--resume`` after new weights are shipped runs those policies' episodes again."""
        return []

    def settings(self) -> dict[str, Any]:
        """The options besides its weights that change this policy's episodes (its configuration,
        decoding thresholds), as plain data. The comparison keys its episode log on them with
        :meth:`weight_files`, so that ``--resume`` after a changed default runs those episodes
        again (a policy whose name says all, like ``fixed-12``, has none)."""
        return {}

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, action_type={self.action_type!r})"
