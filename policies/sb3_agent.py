"""The Stable-Baselines3 baseline as a named policy (``sb3``), from a checkpoint that unpickles nothing.

``python train.py agent`` (:mod:`training.agent`) writes ``agent.pt``: the SB3 policy's
``state_dict``, a plain-JSON configuration (algorithm, network, frame stack, spaces, scenario
mix, seed, timesteps) and the ``VecNormalize`` observation statistics, all loadable with
``torch.load(path, weights_only=True)``. SB3's own zip and ``VecNormalize.save`` are pickles;
the project never unpickles a file a user did not ask for, so the shipped agent is this file.

:class:`Sb3Agent` rebuilds the policy network from the configuration, loads the weights, and
applies, in the training wrappers' order, the saved normalisation (``VecNormalize``), its own
frame stack (``VecFrameStack``: zeros after an episode start, newest frame last) and, for the
camera, the channel transpose (``VecTransposeImage``); it then predicts deterministically.

    from policies import load_policy
    agent = load_policy("sb3")                       # models/agent.pt
    agent = load_policy("sb3", path="runs/LidarPitch-v0__ppo__1/agent.pt")
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from lidar_pitch_device import validate as v
from policies.base import Policy

FORMAT = "lidar-pitch-sb3-agent"
VERSION = 1
DEFAULT_PATH = Path(__file__).resolve().parent.parent / "models" / "agent.pt"

# algorithm name -> (module, SB3 policy class for Dict observations)
POLICY_CLASSES: dict[str, tuple[str, str]] = {
    "ppo": ("stable_baselines3.common.policies", "MultiInputActorCriticPolicy"),
    "sac": ("stable_baselines3.sac.policies", "MultiInputPolicy"),
    "recurrent-ppo": ("sb3_contrib.common.recurrent.policies", "RecurrentMultiInputActorCriticPolicy"),
}
ACTIVATIONS = ("Tanh", "ReLU", "ELU", "LeakyReLU", "GELU", "SiLU")


# --- spaces as plain JSON -----------------------------------------------------------------------


def describe_box(space: Any) -> dict[str, Any]:
    """A ``Box`` as JSON: shape, dtype and bounds (one number when the bound is uniform)."""
    low, high = np.asarray(space.low), np.asarray(space.high)

    def bound(b: np.ndarray) -> float | list:
        flat = b.reshape(-1)
        return float(flat[0]) if flat.size and np.all(flat == flat[0]) else b.tolist()

    return {"shape": list(space.shape), "dtype": str(space.dtype), "low": bound(low), "high": bound(high)}


def build_box(desc: dict[str, Any]) -> Any:
    """The ``Box`` that :func:`describe_box` describes."""
    from gymnasium import spaces

    shape = tuple(int(n) for n in desc["shape"])
    dtype = np.dtype(desc["dtype"])
    low = np.broadcast_to(np.asarray(desc["low"], dtype=dtype), shape)
    high = np.broadcast_to(np.asarray(desc["high"], dtype=dtype), shape)
    return spaces.Box(low=low, high=high, shape=shape, dtype=dtype)


def describe_space(space: Any) -> dict[str, Any]:
    """A ``Dict`` of ``Box`` spaces (or one ``Box``) as JSON."""
    from gymnasium import spaces

    if isinstance(space, spaces.Dict):
        return {"type": "Dict", "spaces": {k: describe_box(s) for k, s in space.spaces.items()}}
    if isinstance(space, spaces.Box):
        return {"type": "Box", **describe_box(space)}
    raise ValueError(f"space: only Box and Dict of Box are supported, got {type(space).__name__}")


def build_space(desc: dict[str, Any]) -> Any:
    """The space that :func:`describe_space` describes."""
    from gymnasium import spaces

    if desc.get("type") == "Dict":
        return spaces.Dict({k: build_box(d) for k, d in desc["spaces"].items()})
    if desc.get("type") == "Box":
        return build_box(desc)
    raise ValueError(f"space: unknown description type {desc.get('type')!r}")


# --- the checkpoint -----------------------------------------------------------------------------


def policy_kwargs_to_sb3(policy_kwargs: dict[str, Any]) -> dict[str, Any]:
    """JSON policy kwargs (activation and features extractor by name) as SB3 takes them (classes)."""
    import torch

    kwargs = dict(policy_kwargs)
    name = kwargs.pop("activation_fn", "Tanh")
    v.one_of(name, ACTIVATIONS, "policy_kwargs.activation_fn")
    kwargs["activation_fn"] = getattr(torch.nn, name)
    extractor = kwargs.pop("features_extractor", "flatten")
    if extractor != "flatten":
        from policies.extractors import EXTRACTORS

        v.one_of(extractor, ("flatten", *EXTRACTORS), "policy_kwargs.features_extractor")
        kwargs["features_extractor_class"] = EXTRACTORS[extractor]
        kwargs["features_extractor_kwargs"] = dict(kwargs.get("features_extractor_kwargs", {}))
    return kwargs


def policy_class(algo: str) -> type:
    """The SB3 policy class that ``algo`` trains on Dict observations."""
    import importlib

    v.one_of(algo, tuple(POLICY_CLASSES), "algo")
    module, name = POLICY_CLASSES[algo]
    return getattr(importlib.import_module(module), name)


def save_checkpoint(path: str | Path, policy: Any, config: dict[str, Any], vec_normalize: Any | None) -> Path:
    """Write ``agent.pt``: the policy's weights, ``config`` (JSON-able) and the observation statistics.

    :param path: where to write (parent folders are made); written to a temporary name and
        renamed, so a reader never sees half a file.
    :param policy: the SB3 policy (``model.policy``).
    :param config: the plain configuration (see :mod:`training.agent`); must hold
        ``algo``, ``policy_kwargs``, ``observation_space`` (the policy's, stacked) and
        ``action_space``.
    :param vec_normalize: the training ``VecNormalize`` (its ``obs_rms``, ``clip_obs``,
        ``epsilon`` and ``norm_obs_keys`` are saved), or ``None`` for no normalisation.
    """
    import torch

    for key in ("algo", "policy_kwargs", "observation_space", "frame_observation_space", "action_space",
                "frame_stack"):
        v.require(key in config, "config", f"needs {key!r}")
    try:
        config = json.loads(json.dumps(config))
    except (TypeError, ValueError) as err:
        raise ValueError(f"config: must be JSON-able ({err})") from err
    obs_rms: dict[str, dict[str, Any]] = {}
    norm_keys: list[str] = []
    clip_obs, epsilon = float("inf"), 1e-8
    if vec_normalize is not None and vec_normalize.norm_obs:
        norm_keys = list(vec_normalize.norm_obs_keys or [])
        for key in norm_keys:
            rms = vec_normalize.obs_rms[key]
            obs_rms[key] = {"mean": torch.as_tensor(rms.mean, dtype=torch.float64).clone(),
                            "var": torch.as_tensor(rms.var, dtype=torch.float64).clone(),
                            "count": float(rms.count)}
        clip_obs, epsilon = float(vec_normalize.clip_obs), float(vec_normalize.epsilon)
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "policy_state_dict": {k: t.detach().cpu().clone() for k, t in policy.state_dict().items()},
        "config": config,
        "obs_rms": obs_rms,
        "norm_obs_keys": norm_keys,
        "clip_obs": clip_obs,
        "epsilon": epsilon,
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read ``agent.pt`` with ``weights_only=True`` (nothing is unpickled); check its format."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"path: no agent checkpoint at {path} (train one: python train.py agent)")
    payload = torch.load(path, map_location="cpu", weights_only=True)
    v.require(isinstance(payload, dict) and payload.get("format") == FORMAT, "path",
              f"{path} is not a {FORMAT} checkpoint")
    v.require(payload.get("version") == VERSION, "path",
              f"{path}: checkpoint version {payload.get('version')!r}, expected {VERSION}")
    return payload


def build_sb3_policy(payload: dict[str, Any]) -> Any:
    """Rebuild the SB3 policy network from a checkpoint's configuration and load its weights."""
    cfg = payload["config"]
    cls = policy_class(cfg["algo"])
    kwargs = policy_kwargs_to_sb3(cfg["policy_kwargs"])
    policy = cls(build_space(cfg["observation_space"]), build_space(cfg["action_space"]),
                 lambda _progress: 0.0, **kwargs)
    policy.load_state_dict(payload["policy_state_dict"], strict=True)
    policy.set_training_mode(False)
    return policy


# --- the named policy ---------------------------------------------------------------------------


class Sb3Agent(Policy):
    """A trained Stable-Baselines3 agent (PPO, SAC or RecurrentPPO) from a self-contained ``agent.pt``.

    Takes the env's raw observations, one (unbatched) or a batch (a leading env axis), and
    does what the training wrappers did, in their order (``wrapper_order``): normalise (saved
    ``VecNormalize`` statistics, clipped) and stack the last ``frame_stack`` frames (zeros
    before the episode's first), transposing camera images to channels first; then predicts
    with the rebuilt SB3 policy.

    :param path: the checkpoint (default ``models/agent.pt``). A missing file raises
        ``FileNotFoundError``; a file of another format ``ValueError``.
    :param kwargs: :class:`~policies.base.Policy`'s (``action_type`` must match the agent's).
    """

    name = "sb3"

    def __init__(self, path: str | Path | None = None, **kwargs: Any) -> None:
        import torch

        payload = load_checkpoint(path or DEFAULT_PATH)
        cfg = payload["config"]
        kwargs.setdefault("action_type", cfg.get("action_type", "sweep"))
        super().__init__(**kwargs)
        v.require(self.action_type == cfg.get("action_type", "sweep"), "action_type",
                  f"the agent outputs {cfg.get('action_type')!r} actions, asked for {self.action_type!r}")
        self.path = Path(path or DEFAULT_PATH)
        self.config = cfg
        self.frame_stack = int(cfg["frame_stack"])
        # the training chain's order (training.agent.wrapper_order); agents saved before
        # the key existed were all normalise-then-stack
        self.stack_first = cfg.get("wrapper_order", "normalize_then_stack") == "stack_then_normalize"
        self.transpose_keys = tuple(cfg.get("transpose_keys", ()))
        self.clip_obs = float(payload["clip_obs"])
        self.epsilon = float(payload["epsilon"])
        self._rms = {k: (d["mean"].numpy(), np.sqrt(d["var"].numpy() + self.epsilon))
                     for k, d in payload["obs_rms"].items()}
        self.frame_space = build_space(cfg["frame_observation_space"])
        with torch.no_grad():
            self.net = build_sb3_policy(payload)
        self.recurrent = cfg["algo"] == "recurrent-ppo"
        self.requires_camera = bool(cfg.get("camera", False))  # the env must be made with camera=True
        self._stacks: dict[str, np.ndarray] | None = None
        self._state: Any = None

    def reset(self) -> None:
        """Forget the frame stack and the recurrent state (the next observation starts an episode)."""
        self._stacks = None
        self._state = None

    def _normalise(self, key: str, x: np.ndarray) -> np.ndarray:
        """``VecNormalize``: ``clip((x - mean) / sqrt(var + eps), -clip_obs, clip_obs)``."""
        if key not in self._rms:
            return x
        mean, std = self._rms[key]
        return np.clip((x - mean) / std, -self.clip_obs, self.clip_obs).astype(np.float32)

    def _stack(self, frames: dict[str, np.ndarray], starts: np.ndarray) -> dict[str, np.ndarray]:
        """``VecFrameStack`` along the last axis: roll one frame out, write the newest at the end."""
        n = len(starts)
        if self._stacks is None or next(iter(self._stacks.values())).shape[0] != n:
            self._stacks = {}
            for key, x in frames.items():
                shape = (*x.shape[1:-1], x.shape[-1] * self.frame_stack)
                self._stacks[key] = np.zeros((n, *shape), dtype=x.dtype)
            starts = np.ones(n, dtype=bool)
        out = {}
        for key, x in frames.items():
            buf = self._stacks[key]
            buf[starts] = 0
            width = x.shape[-1]
            buf[..., :-width] = buf[..., width:].copy()
            buf[..., -width:] = x
            out[key] = np.transpose(buf, (0, 3, 1, 2)) if key in self.transpose_keys else buf.copy()
        return out

    def predict(self, observation: dict[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3's call on raw env observations; ``episode_start`` (per env) restarts the history.

        The recurrent state is kept inside (as the frame stack is); ``state`` is passed through.
        """
        keys = list(self.frame_space.spaces)
        missing = [k for k in keys if k not in observation]
        v.require(not missing, "observation", f"missing keys {missing}")
        first = np.asarray(observation[keys[0]])
        single = first.shape == self.frame_space.spaces[keys[0]].shape
        frames = {k: np.asarray(observation[k], dtype=self.frame_space.spaces[k].dtype) for k in keys}
        if single:
            frames = {k: x[None] for k, x in frames.items()}
        n = frames[keys[0]].shape[0]
        for k in keys:
            v.require(frames[k].shape[1:] == self.frame_space.spaces[k].shape, "observation",
                      f"{k!r} has shape {frames[k].shape}, expected (n, {self.frame_space.spaces[k].shape})")
        if episode_start is None:
            starts = np.zeros(n, dtype=bool) if self._stacks is not None else np.ones(n, dtype=bool)
        else:
            starts = np.broadcast_to(np.asarray(episode_start, dtype=bool).reshape(-1), (n,)).copy()
        if self._stacks is None:
            starts[:] = True
        if self.stack_first:  # base -> stack -> normalise (the statistics are of stacked frames)
            stacked = {k: self._normalise(k, x) for k, x in self._stack(frames, starts).items()}
        else:  # base -> normalise -> stack
            stacked = self._stack({k: self._normalise(k, x) for k, x in frames.items()}, starts)
        net_state = self._state if self.recurrent else None
        actions, new_state = self.net.predict(stacked, state=net_state, episode_start=starts,
                                              deterministic=deterministic)
        if self.recurrent:
            self._state = new_state
        actions = np.asarray(actions, dtype=np.float32)
        return (actions[0] if single else actions), state

    def weight_files(self) -> list[Path]:
        return [self.path]

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        return self.predict(observation)[0]

    def __repr__(self) -> str:
        return (f"Sb3Agent(path={str(self.path)!r}, algo={self.config['algo']!r}, "
                f"frame_stack={self.frame_stack}, timesteps={self.config.get('timesteps')})")


__all__ = ["DEFAULT_PATH", "Sb3Agent", "build_sb3_policy", "load_checkpoint", "save_checkpoint"]
