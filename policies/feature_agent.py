"""The learned planner on perception features: ``sb3-mtrs`` and ``sb3-oracle``.

An SB3 agent trained by ``python train.py agent --features oracle`` (:mod:`policies.features`)
acts on a :class:`~policies.features.FeatureExtractor`'s features, computed here from the
env's raw observation (and, for the oracle, ``info["ground_truth"]``) and the agent's own
last action, exactly as the training wrapper computed them:

* ``sb3-mtrs``: the cascade's MTRS (camera, detector, box selection, SDSN) in the loop: the
  same perception as ``cascade``; the agent in ``models/agent_mtrs.pt`` is a behaviour clone of
  ``cascade`` on these real features (``train.py agent --features mtrs --bc-teacher cascade``;
  ``models/README.md``);
* ``sb3-oracle``: ground-truth features (no noise), against ``cascade-oracle``;
  ``models/agent_oracle.pt``.

    from policies import load_policy
    agent = load_policy("sb3-oracle")
    agent = load_policy("sb3-mtrs", path="runs/.../best_agent.pt")
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from lidar_pitch_device import validate as v
from policies.base import Policy
from policies.features import make_extractor, pass_state_of
from policies.sb3_agent import Sb3Agent

MODELS = Path(__file__).resolve().parent.parent / "models"
DEFAULT_PATHS = {"mtrs": MODELS / "agent_mtrs.pt", "oracle": MODELS / "agent_oracle.pt"}


class FeatureAgent(Policy):
    """An SB3 agent (``agent.pt`` of a ``--features`` run) on the MTRS's or the truth's features.

    :param features: ``"mtrs"`` (the real perception; needs the camera) or ``"oracle"``.
    :param path: the checkpoint (default ``models/agent_<features>.pt``).
    :param feature_noise: for ``"oracle"``: ``"none"`` (default) or ``"measured"`` (the noise
        of the MTRS, as in training ``sb3-mtrs``'s agent).
    :param seed: of that noise, drawn again from it at every episode start (the same episode
        from the same env seed).
    """

    def __init__(self, features: str = "oracle", path: str | Path | None = None, feature_noise: str = "none",
                 seed: int = 0, **kwargs: Any) -> None:
        self.agent = Sb3Agent(path or DEFAULT_PATHS.get(features), **kwargs)
        super().__init__(action_type=self.agent.action_type, sweep=self.agent.sweep, dt_s=self.agent.dt_s)
        cfg = self.agent.config
        v.require(cfg.get("features") in ("mtrs", "oracle"), "path",
                  f"{self.agent.path} was not trained on perception features (features={cfg.get('features')!r})")
        pass_state = pass_state_of(cfg.get("feature_layout"))
        v.require(pass_state is not None, "path", f"{self.agent.path}: its feature layout differs from policies.features'")
        self.extractor = make_extractor(features, noise=feature_noise if features == "oracle" else None, seed=seed,
                                        pass_state=pass_state)
        self.features_kind = features
        self._seed = int(seed)
        self.name = "sb3-mtrs" if features == "mtrs" else "sb3-oracle"
        self.uses_ground_truth = self.extractor.uses_ground_truth
        self.requires_camera = self.extractor.requires_camera
        self.camera_frame_rate_hz = getattr(self.extractor, "camera_frame_rate_hz", None)
        self._last: np.ndarray | None = None

    def reset(self) -> None:
        self.agent.reset()
        self.extractor.reset(self._seed)
        self._last = np.zeros(3, dtype=np.float32)

    def observe_info(self, info: dict[str, Any]) -> None:
        self.extractor.observe_info(info)

    def weight_files(self) -> list[Path]:
        """The agent's checkpoint and what its features come from (the MTRS's weights, the noise)."""
        return [*self.agent.weight_files(), *self.extractor.weight_files()]

    def settings(self) -> dict:
        """What the features depend on besides files (the MTRS's decoding); see ``Policy.settings``."""
        return self.extractor.settings()

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        if self._last is None:
            self.reset()
        feats = self.extractor.features(observation, self._last)
        action = self.agent.act(feats)
        self._last = np.clip(np.asarray(action, dtype=np.float32).reshape(-1), -1.0, 1.0)
        return action

    def __repr__(self) -> str:
        return f"FeatureAgent(name={self.name!r}, agent={self.agent!r})"

__all__ = ["DEFAULT_PATHS", "FeatureAgent"]
