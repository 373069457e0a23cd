"""The learned speed controller: an MLP in plain numpy that maps the encoder history to a voltage.

The policy is trained with Stable-Baselines3 on ``LidarPitchTracking-v0``
(:mod:`lidar_pitch_env.speed_tracking`, ``python train.py controller``) and shipped as an
``.npz`` of plain arrays (``models/speed_controller.npz``, loaded with
``np.load(allow_pickle=False)``): the layers' weights, the activation, the observation's scales
and normalisation. This module needs numpy only (no torch, no PyBullet), like the rest of the
onboard controller.

The observation (:class:`TrackingObservation`, one vector of ``float32``), built the same way by
the training env and by the MCU at every PID tick (``ObservationSpec`` gives the sizes):

| part | size | value |
|---|---|---|
| encoder history | ``history_ms - 1`` | the last ``history_ms`` 1 ms encoder readings, each minus the newest, / (``speed_scale_rad_s`` x ``history_ms`` ms) |
| angle | 1 | the newest encoder reading / (pi/2) (gravity's lever depends on it) |
| previous voltages | ``previous_voltages`` | the voltages of the last PID periods, newest first, / ``voltage_scale_v`` |
| speed references | 2 | ``w_ref`` now and at the next tick (``w_ref + dw_ref h``, held at the commanded speed), / ``speed_scale_rad_s`` |
| range | 2 | the sweep's low and high end minus the encoder angle, / ``range_scale_rad``, clipped to +/-1 (speed mode: -1, +1) |

The MCU knows nothing else: the same references as the PID (``w_ref``, ``dw_ref``), no true
speed, no unit parameters. The action ``a`` in ``[-1, 1]`` sets the voltage
(:func:`action_to_voltage`): ``incremental`` (default) ``u = u_prev + a voltage_step_scale_v``, so
that holding the voltage is ``a = 0`` and a steady error is integrated away by a policy that only
maps error to correction; ``absolute`` ``u = a voltage_scale_v``. Either way ``|u|`` stays within
``voltage_scale_v`` and the supply.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lidar_pitch_device import validate as v

#: The shipped controller (``python train.py controller --ship``; models/README.md).
DEFAULT_MODEL = Path(__file__).resolve().parents[2] / "models" / "speed_controller.npz"
ACTIVATIONS = ("relu", "tanh")
ACTION_MODES = ("incremental", "absolute")
OUTPUTS = ("tanh", "clip")  # SAC squashes its mean with tanh; PPO's mean is clipped to the box


@dataclass(frozen=True)
class ObservationSpec:
    """Sizes and scales of the learned controller's observation (see the module docstring).

    :param history_ms: 1 ms encoder samples in the observation (the newest included).
    :param previous_voltages: voltages of the last PID periods in the observation.
    :param voltage_scale_v: the learned controller's voltage range +/- this (the sweeps need at
        most about 4 V); the voltage observations are divided by it; ``absolute``: action 1.0.
    :param action_mode: ``incremental`` or ``absolute`` (:func:`action_to_voltage`).
    :param voltage_step_scale_v: ``incremental``: action 1.0 changes the voltage by this.
    :param speed_scale_rad_s: speeds and the encoder history are divided by this (60 deg/s).
    :param range_scale_rad: the range ends relative to the encoder (45 deg).
    :param decision_rate_hz: the PID rate the controller was trained at (its voltages hold one
        period, its history counts periods): the MCU and the env refuse another rate.
    """

    history_ms: int = 100
    previous_voltages: int = 2
    voltage_scale_v: float = 6.0
    action_mode: str = "incremental"
    voltage_step_scale_v: float = 4.0
    speed_scale_rad_s: float = math.radians(60.0)
    range_scale_rad: float = math.radians(45.0)
    decision_rate_hz: float = 20.0

    def __post_init__(self) -> None:
        v.require(isinstance(self.history_ms, int) and self.history_ms >= 2, "history_ms",
                  f"must be an integer >= 2, got {self.history_ms!r}")
        v.require(isinstance(self.previous_voltages, int) and self.previous_voltages >= 1, "previous_voltages",
                  f"must be an integer >= 1, got {self.previous_voltages!r}")
        v.one_of(self.action_mode, ACTION_MODES, "action_mode")
        for name in ("voltage_scale_v", "voltage_step_scale_v", "speed_scale_rad_s", "range_scale_rad",
                     "decision_rate_hz"):
            v.positive(getattr(self, name), name)

    @property
    def size(self) -> int:
        """Length of the observation vector."""
        return self.history_ms - 1 + 1 + self.previous_voltages + 2 + 2


class TrackingObservation:
    """The rolling state behind the observation: encoder samples (1 ms) and past voltages.

    The samples sit in a buffer of twice the history, each written twice, so that the last
    ``history_ms`` readings are always one contiguous view (no copy a sample).

    >>> obs = TrackingObservation(ObservationSpec(history_ms=3, previous_voltages=1))
    >>> obs.reset(0.0)
    >>> for reading in (0.001, 0.002):
    ...     obs.add_sample(reading)
    >>> obs.set_voltage(1.5)
    >>> # -2 mrad / (60 deg/s x 3 ms); 2 mrad / (pi/2); 1.5 V / 6 V
    >>> [round(float(x), 4) for x in obs.vector(0.0, 0.0, None)]
    [-0.6366, -0.3183, 0.0013, 0.25, 0.0, 0.0, -1.0, 1.0]
    """

    def __init__(self, spec: ObservationSpec) -> None:
        self.spec = spec
        h, p = spec.history_ms, spec.previous_voltages
        self._h = h
        self._buf = np.zeros(2 * h)
        self._pos = h - 1  # where the newest sample was written (also at pos + h)
        self._volts = np.zeros(p)
        self._raw = np.zeros(h + p + 4)
        self._enc_norm = 1.0 / (spec.speed_scale_rad_s * h * 1e-3)
        self.reset(0.0)

    def reset(self, encoder_rad: float) -> None:
        """At rest: the history filled with this reading, every past voltage 0."""
        self._buf[:] = encoder_rad
        self._volts[:] = 0.0

    def add_sample(self, encoder_rad: float) -> None:
        """One 1 ms encoder reading."""
        p = self._pos + 1
        if p == self._h:
            p = 0
        self._buf[p] = self._buf[p + self._h] = encoder_rad
        self._pos = p

    def add_samples(self, encoder_rad: np.ndarray) -> None:
        """Several 1 ms readings, oldest first."""
        for x in np.asarray(encoder_rad, dtype=float).tolist():
            self.add_sample(x)

    def set_voltage(self, volts: float) -> None:
        """The voltage applied from this PID tick on (the newest past voltage at the next tick)."""
        self._volts[1:] = self._volts[:-1]
        self._volts[0] = volts

    @property
    def window(self) -> np.ndarray:
        """The last ``history_ms`` readings, oldest first (a view)."""
        p = self._pos
        return self._buf[p + 1: p + 1 + self._h]

    @property
    def encoder_rad(self) -> float:
        return float(self._buf[self._pos])

    def _ends(self, ends: tuple[float, float] | None) -> tuple[float, float]:
        if ends is None:
            return -1.0, 1.0
        newest, scale = float(self._buf[self._pos]), self.spec.range_scale_rad  # Python floats: no numpy scalars
        low, high = (ends[0] - newest) / scale, (ends[1] - newest) / scale
        return (-1.0 if low < -1.0 else 1.0 if low > 1.0 else low, -1.0 if high < -1.0 else 1.0 if high > 1.0 else high)

    def vector(self, speed_ref: float, speed_next: float, ends: tuple[float, float] | None) -> np.ndarray:
        """The observation at a PID tick: references (rad/s), the sweep's ``(low, high)`` or ``None``."""
        s = self.spec
        window = self.window
        newest = window[-1]
        low, high = self._ends(ends)
        return np.concatenate((
            (window[:-1] - newest) * self._enc_norm,
            [newest / (0.5 * math.pi)],
            self._volts / s.voltage_scale_v,
            [speed_ref / s.speed_scale_rad_s, speed_next / s.speed_scale_rad_s, low, high],
        )).astype(np.float32)

    def raw(self, speed_ref: float, speed_next: float, ends: tuple[float, float] | None) -> np.ndarray:
        """The unscaled inputs ``[readings, past voltages, w_ref, w_next, low, high]`` (a reused array).

        ``vector() = raw_matrix(spec) @ raw()`` (before the float32 cast).
        """
        h, p, out = self._h, len(self._volts), self._raw
        out[:h] = self.window
        out[h:h + p] = self._volts
        out[h + p:] = (speed_ref, speed_next, *self._ends(ends))
        return out


def raw_matrix(spec: ObservationSpec) -> np.ndarray:
    """``M`` with ``observation = M @ raw`` (:meth:`TrackingObservation.raw`): the scales as one linear map."""
    h, p = spec.history_ms, spec.previous_voltages
    m = np.zeros((spec.size, h + p + 4))
    norm = 1.0 / (spec.speed_scale_rad_s * h * 1e-3)
    idx = np.arange(h - 1)
    m[idx, idx] = norm
    m[idx, h - 1] = -norm
    m[h - 1, h - 1] = 1.0 / (0.5 * math.pi)
    for j in range(p):
        m[h + j, h + j] = 1.0 / spec.voltage_scale_v
    m[h + p, h + p] = m[h + p + 1, h + p + 1] = 1.0 / spec.speed_scale_rad_s
    m[h + p + 2, h + p + 2] = m[h + p + 3, h + p + 3] = 1.0
    return m


class MLPPolicy:
    """A deterministic actor in numpy: ``x -> (x - mean) / std -> hidden layers -> output``.

    :param weights: ``[(W, b), ...]`` with ``W`` of shape ``(in, out)``; the last pair is the output.
    :param activation: of the hidden layers, ``relu`` or ``tanh``.
    :param output: ``tanh`` (SAC's squashed mean) or ``clip`` (a Gaussian mean clipped to [-1, 1]).
    :param obs_mean: subtracted from the observation (zeros: none).
    :param obs_std: divides it (ones: none).
    """

    def __init__(self, weights: list[tuple[np.ndarray, np.ndarray]], activation: str = "relu", output: str = "tanh",
                 obs_mean: np.ndarray | None = None, obs_std: np.ndarray | None = None) -> None:
        v.require(len(weights) >= 1, "weights", "needs at least the output layer")
        v.one_of(activation, ACTIVATIONS, "activation")
        v.one_of(output, OUTPUTS, "output")
        self.weights = [(np.asarray(w, dtype=np.float64), np.asarray(b, dtype=np.float64)) for w, b in weights]
        for i, ((w, b), nxt) in enumerate(zip(self.weights, [*self.weights[1:], None], strict=True)):
            v.require(w.ndim == 2 and b.shape == (w.shape[1],), "weights", f"layer {i}: W {w.shape}, b {b.shape}")
            if nxt is not None:
                v.require(nxt[0].shape[0] == w.shape[1], "weights", f"layer {i + 1} does not take layer {i}'s output")
        self.input_size = self.weights[0][0].shape[0]
        self.action_size = self.weights[-1][0].shape[1]
        self.activation, self.output = activation, output
        self.obs_mean = np.zeros(self.input_size) if obs_mean is None else np.asarray(obs_mean, dtype=np.float64)
        self.obs_std = np.ones(self.input_size) if obs_std is None else np.asarray(obs_std, dtype=np.float64)
        v.require(self.obs_mean.shape == (self.input_size,) and self.obs_std.shape == (self.input_size,),
                  "obs_mean/obs_std", f"need shape ({self.input_size},)")
        v.require(bool(np.all(self.obs_std > 0)), "obs_std", "must be > 0")
        self._inv_std = 1.0 / self.obs_std

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """The action in ``[-1, 1]`` for one observation (or a batch, rows)."""
        x = (np.asarray(observation, dtype=np.float64) - self.obs_mean) * self._inv_std
        act = np.tanh if self.activation == "tanh" else _relu
        for w, b in self.weights[:-1]:
            x = act(x @ w + b)
        w, b = self.weights[-1]
        y = x @ w + b
        return np.tanh(y) if self.output == "tanh" else np.clip(y, -1.0, 1.0)


def _relu(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0)


@dataclass
class LearnedModel:
    """A loaded controller file: the actor, the observation it expects and how it was made."""

    policy: MLPPolicy
    spec: ObservationSpec
    meta: dict[str, Any]


def save_model(path: str | Path, policy: MLPPolicy, spec: ObservationSpec, meta: dict[str, Any]) -> Path:
    """Write a controller file: plain arrays only (float32 weights), ``meta`` as a JSON string."""
    v.require(policy.input_size == spec.size, "policy", f"takes {policy.input_size} inputs, the spec gives {spec.size}")
    arrays: dict[str, np.ndarray] = {"n_layers": np.array(len(policy.weights))}
    for i, (w, b) in enumerate(policy.weights):
        arrays[f"w{i}"], arrays[f"b{i}"] = w.astype(np.float32), b.astype(np.float32)
    arrays.update(
        activation=np.array(policy.activation), output=np.array(policy.output),
        obs_mean=policy.obs_mean.astype(np.float32), obs_std=policy.obs_std.astype(np.float32),
        spec=np.array(json.dumps(asdict(spec))), meta=np.array(json.dumps(meta)),
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        np.savez_compressed(f, **arrays)
    return path


def load_model(path: str | Path | None = None) -> LearnedModel:
    """Read a controller file (default :data:`DEFAULT_MODEL`) with ``np.load(allow_pickle=False)``."""
    p = DEFAULT_MODEL if path is None or str(path) == "" else Path(path)
    v.require(p.is_file(), "path", f"{p} does not exist (train it: python train.py controller --ship models)")
    return _load(str(p.resolve()), p.stat().st_mtime_ns)


@functools.lru_cache(maxsize=8)
def _load(path: str, _mtime_ns: int) -> LearnedModel:
    with np.load(path, allow_pickle=False) as z:
        n = int(z["n_layers"])
        weights = [(z[f"w{i}"], z[f"b{i}"]) for i in range(n)]
        policy = MLPPolicy(weights, str(z["activation"]), str(z["output"]), z["obs_mean"], z["obs_std"])
        spec = ObservationSpec(**json.loads(str(z["spec"])))
        meta = json.loads(str(z["meta"]))
    v.require(policy.input_size == spec.size, "path", f"{path}: the actor takes {policy.input_size} inputs, "
              f"its spec gives {spec.size}")
    return LearnedModel(policy, spec, meta)


def check_rate(spec: ObservationSpec, rate_hz: float) -> None:
    """Raise ``ValueError`` unless ``rate_hz`` is the rate the controller was trained at."""
    v.require(abs(rate_hz - spec.decision_rate_hz) < 1e-9, "pid_rate_hz",
              f"the learned controller decides at {spec.decision_rate_hz:g} Hz (its training rate), got {rate_hz:g} Hz")


def action_to_voltage(spec: ObservationSpec, action: float, previous_v: float, limit_v: float) -> float:
    """The voltage (V) for an action in ``[-1, 1]`` (clipped), within ``voltage_scale_v`` and ``limit_v``.

    >>> spec = ObservationSpec()
    >>> action_to_voltage(spec, 0.5, 1.0, 24.0), action_to_voltage(spec, 1.0, 5.0, 24.0)  # incremental, 4 V a unit
    (3.0, 6.0)
    """
    a = min(max(float(action), -1.0), 1.0)
    u = previous_v + a * spec.voltage_step_scale_v if spec.action_mode == "incremental" else a * spec.voltage_scale_v
    bound = min(spec.voltage_scale_v, limit_v)
    return min(max(u, -bound), bound)


def next_reference(speed_ref: float, accel_ref: float, dt: float, command_speed: float | None) -> float:
    """``w_ref`` at the next tick as the MCU can predict it: ``w + dw h``, not past the commanded speed."""
    w = speed_ref + accel_ref * dt
    if command_speed is not None:
        w = min(max(w, -command_speed), command_speed)
    return w


class LearnedSpeedController:
    """The MCU's speed loop run by a learned actor, on the same ticks as the PID.

    Each 1 ms encoder reading goes to :meth:`add_sample`; at every PID tick :meth:`update` builds
    the observation and returns the voltage, clamped to ``+/- voltage_limit_v``.

    :param model: a :class:`LearnedModel` (:func:`load_model`).
    :param voltage_limit_v: the supply limit.
    :param rate_hz: the PID rate it is run at; it must be the model's ``decision_rate_hz``.

    The actor runs on :meth:`TrackingObservation.raw` with the observation's scales and
    normalisation folded into its first layer (``W0' = M^T diag(1/std) W0``, ``b0' = b0 - (mean /
    std) W0``): the same function as ``policy(observation.vector(...))`` to float64 rounding, in a
    few numpy calls (``benchmarks/bench_learned_controller.py`` times it).
    """

    def __init__(self, model: LearnedModel, voltage_limit_v: float = 24.0, rate_hz: float | None = None) -> None:
        if rate_hz is not None:
            check_rate(model.spec, rate_hz)
        self.model = model
        self.observation = TrackingObservation(model.spec)
        self.voltage_limit_v = voltage_limit_v
        self._voltage = 0.0
        pol = model.policy
        (w0, b0), rest = pol.weights[0], pol.weights[1:]
        scaled = w0 / pol.obs_std[:, None]
        self._layers = [(raw_matrix(model.spec).T @ scaled, b0 - (pol.obs_mean / pol.obs_std) @ w0), *rest]
        self._relu = pol.activation == "relu"
        self._squash = pol.output == "tanh"

    def reset(self, encoder_rad: float) -> None:
        self.observation.reset(encoder_rad)
        self._voltage = 0.0

    def add_sample(self, encoder_rad: float) -> None:
        self.observation.add_sample(encoder_rad)

    def update(self, speed_ref: float, speed_next: float, ends: tuple[float, float] | None) -> float:
        """One PID tick: the voltage to hold until the next (V)."""
        x = self.observation.raw(speed_ref, speed_next, ends)
        layers = self._layers
        for w, b in layers[:-1]:
            x = x @ w
            x += b
            if self._relu:
                np.maximum(x, 0.0, out=x)
            else:
                np.tanh(x, out=x)
        w, b = layers[-1]
        y = float(x @ w[:, 0]) + float(b[0])
        a = math.tanh(y) if self._squash else y
        volts = action_to_voltage(self.model.spec, a, self._voltage, self.voltage_limit_v)
        self.observation.set_voltage(volts)
        self._voltage = volts
        return volts


__all__ = [
    "DEFAULT_MODEL",
    "LearnedModel",
    "LearnedSpeedController",
    "MLPPolicy",
    "ObservationSpec",
    "TrackingObservation",
    "action_to_voltage",
    "load_model",
    "next_reference",
    "raw_matrix",
    "save_model",
]
