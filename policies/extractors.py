"""Feature extractors for the SB3 agents, by name (saved in ``agent.pt``'s plain-JSON policy kwargs).

``scan-conv`` (:class:`ScanConvExtractor`) reads the stacked lidar scans as a 1-D image: the
frame stack is the channel axis and the beams the spatial one, so that the same small filters
look for a person-sized blob, and its change from frame to frame, at every bearing. SB3's
default for a Dict observation (``CombinedExtractor``) flattens the 541 beams of each stacked
frame into one vector, and the MLP on it has to learn a separate detector for each beam.

    python train.py agent --features scan --extractor scan-conv ...
"""

from __future__ import annotations

from typing import Any

import torch
from gymnasium.spaces.utils import flatdim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from lidar_pitch_device import validate as v


class ScanConvExtractor(BaseFeaturesExtractor):
    """Conv1d over the stacked scans, the other keys (pitch, encoder) flattened beside it.

    The stacked ``scan`` entry is ``frame_stack`` frames of ``beams`` ranges one after another
    (``VecFrameStack`` on the last axis, newest last); it is read as ``(frame_stack, beams)``.
    Three stride-2 convolutions (ReLU) keep the bearing axis (541 beams -> 68 positions), and a
    linear layer maps them to ``scan_features``.

    :param beams: ranges in one frame (the stack is the entry's length over it).
    :param channels: output channels of the three convolutions.
    :param scan_features: size of the scan's feature vector.
    """

    def __init__(self, observation_space: Any, beams: int = 541, channels: tuple[int, ...] = (16, 32, 32),
                 scan_features: int = 128, scan_key: str = "scan") -> None:
        v.require(scan_key in observation_space.spaces, "features_extractor",
                  f"scan-conv needs a {scan_key!r} observation, got {sorted(observation_space.spaces)}")
        n = int(observation_space[scan_key].shape[-1])
        v.require(beams > 0 and n % beams == 0 and len(observation_space[scan_key].shape) == 1, "features_extractor",
                  f"the {scan_key!r} entry ({n} values) is not a stack of {beams}-beam frames")
        others = {k: flatdim(s) for k, s in observation_space.spaces.items() if k != scan_key}
        super().__init__(observation_space, features_dim=scan_features + sum(others.values()))
        self.scan_key, self.beams, self.stack = scan_key, int(beams), n // int(beams)
        self.others = sorted(others)
        layers, c_in, kernels = [], self.stack, (7, 5, 5)
        for c_out, k in zip(channels, kernels, strict=True):
            layers += [nn.Conv1d(c_in, c_out, k, stride=2, padding=k // 2), nn.ReLU()]
            c_in = c_out
        self.conv = nn.Sequential(*layers)
        with torch.no_grad():
            flat = self.conv(torch.zeros(1, self.stack, self.beams)).numel()
        self.linear = nn.Sequential(nn.Flatten(), nn.Linear(flat, scan_features), nn.ReLU())

    def frames(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        """The stacked scans as ``(batch, frame_stack, beams)``, oldest frame first."""
        scan = observations[self.scan_key]
        return scan.reshape(scan.shape[0], self.stack, self.beams)

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        scan = self.frames(observations)
        parts = [self.linear(self.conv(scan))]
        parts += [observations[k].reshape(scan.shape[0], -1) for k in self.others]
        return torch.cat(parts, dim=1)


#: extractor name (``--extractor``, ``agent.pt``'s ``policy_kwargs.features_extractor``) -> class;
#: ``flatten`` is SB3's own ``CombinedExtractor`` (no entry needed)
EXTRACTORS: dict[str, type[BaseFeaturesExtractor]] = {"scan-conv": ScanConvExtractor}

__all__ = ["EXTRACTORS", "ScanConvExtractor"]
