"""The paper's control experiments (section 5.2.1, Figs. 17-19), reproduced on the simulated head.

    python evaluate.py control --out reports/control [--seeds 5] [--seed-start 1000] [--seconds S]
                                [--learned PATH | --no-learned] [--robustness]

Every run drives the simulated device (:class:`~lidar_pitch_env.device.PitchDevice`: PyBullet
head, geared motor with backlash, dead zone, current limit and Coulomb friction, 4096-count
encoder with a zero offset) at the 1 kHz physics rate with the environment's own onboard
controller (:class:`~lidar_pitch_device.control.OnboardController`), exactly as ``LidarPitch-v0``
does with ``action_type="sweep"``: the MCU reads the encoder every millisecond and returns the
voltage. Three experiments, each on every seed (a seed draws the unit: the motor's parameter
spread, hence its gains and friction, and the encoder's zero offset, hence where the counts fall):

1. Square wave (Figs. 17-18): the MCU in speed mode
   (:meth:`~lidar_pitch_device.control.OnboardController.set_speed_reference`) tracks +/-20 deg/s
   alternating every second, so the head swings between about -10 and +10 deg. Plain PID
   against integral-separation PID (and the Kalman variant), one set of gains.
2. Speed and range varying together (Fig. 19): the MCU on its sweep, with a new range and speed
   every few seconds.
3. Observers: on the square-wave runs of the paper's controller (ESO + IS-PID), the Kalman filter
   and the raw encoder difference listen to the same encoder samples as the ESO.

With the learned speed controller (``models/speed_controller.npz``, ``controller="learned"``;
``--learned PATH`` for another, ``--no-learned`` without) it runs beside them on the same units,
and the report gives its paired 95 % CIs against the IS-PID
(:mod:`experiments.control_learned`); ``--robustness`` adds the four device changes (backlash
x2, friction x0.5, head mass x1.5, a 20 % weaker motor) for both, neither adapted. Seeds start at
``--seed-start`` (1000: the evaluation seeds; the gains were tuned on 100-101 and the learned
controller trained on units of its own env's generator).

Definitions (also in the report). The reference ``w_ref(t)`` is the ideal curve: the speed mode's
steps, or the sweep's trapezoidal profile (reconstructed exactly between the PID ticks). A
*plateau* is a stretch of at least ``PLATEAU_MIN_S`` where ``w_ref`` is constant; a *transition*
goes from one plateau's end (departure) to the next one's start (arrival) with the change
``dw = w_new - w_old``. With ``w`` the simulator's true pitch speed (1 ms samples):

- mean |speed error|: the mean of ``|w - w_ref|`` from the first transition's departure to the end
  (the start from rest is left out);
- overshoot: ``max((w - w_new) sign(dw)) / |dw|`` in percent, from the departure to the next
  plateau's end, 0 if ``w`` never passes ``w_new``; averaged over the transitions;
- response time: from the arrival until ``|w - w_new|`` stays within ``SETTLE_FRACTION |dw|``
  (5 %) to the plateau's end (the plateau's length if it never does); the worst transition;
- turn-around angle error (sweep): ``|theta_turn - end|`` between the head's extreme angle at each
  reversal of the reference at an end and that commanded end;
- observer error: the RMS of ``z2 - w`` after the warm-up, every estimate held from its encoder
  sample to the next (what the MCU has at hand), against ``w`` at every 1 ms sample.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from experiments import control_learned
from experiments.io import atomic_dir, write_json
from lidar_pitch_device.config import DeviceConfig
from lidar_pitch_device.control import ControlConfig, OnboardController, SweepEvent, make_observer
from lidar_pitch_env.device import PitchDevice

PHYSICS_DT_S = 0.001  # the env's physics step (EnvConfig.physics_hz = 1 kHz)
SETTLE_FRACTION = 0.05  # response time: within 5 % of the step
PLATEAU_MIN_S = 0.1  # a constant reference this long is a plateau
WARMUP_S = 0.5  # observers: samples before this are left out (start from rest)
MIN_STEP_RAD_S = math.radians(2.0)  # smaller reference changes are not transitions
TURN_WINDOW_S = 0.3  # the head's extreme angle is looked for this close to a reversal
TRANSIENT_S = 0.1  # the mean |speed error| is split into the first 0.1 s after each departure and the rest

#: The paper's figures (section 5.2.1).
PAPER = {
    "pid_mean_abs_speed_error_deg_s": 0.6439,
    "is_pid_mean_abs_speed_error_deg_s": 0.4239,
    "worst_response_time_s": 0.13,
    "pid_period_s": 0.05,
}

#: results.json key -> controller kind (:data:`~lidar_pitch_device.control.CONTROLLER_KINDS`).
CONTROLLERS = {"pid": "pid", "is_pid": "eso_is_pid", "kalman_is_pid": "kalman_is_pid"}
#: The observers compared; the last is the raw difference over a PID period, for context.
OBSERVERS = ("eso", "kalman", "finite_difference", "finite_difference_pid_rate")
METRICS = ("mean_abs_speed_error_deg_s", "overshoot_pct", "response_time_s")


@dataclass(frozen=True)
class SquareWave:
    """Speed reference ``+/-amplitude`` alternating every ``half_period_s``, the first half as long.

    Starting at +amplitude for half a half-period, the angle swings between about
    ``-/+ amplitude half_period / 2`` around the start: its integral is bounded.
    """

    amplitude_deg_s: float = 20.0
    half_period_s: float = 1.0
    seconds: float = 12.0

    def speed_rad_s(self, t_s: float) -> float:
        k = 0 if t_s < 0.5 * self.half_period_s else 1 + int((t_s - 0.5 * self.half_period_s) // self.half_period_s)
        return math.radians(self.amplitude_deg_s) * (1.0 if k % 2 == 0 else -1.0)


@dataclass(frozen=True)
class SweepCommand:
    """From ``t_s`` on, sweep between ``low_deg`` and ``high_deg`` at ``speed_deg_s``."""

    t_s: float
    low_deg: float
    high_deg: float
    speed_deg_s: float


#: Fig. 19: the range and the speed change together.
VARYING_SCHEDULE = (
    SweepCommand(0.0, -10.0, 20.0, 15.0),
    SweepCommand(4.0, -5.0, 10.0, 30.0),
    SweepCommand(7.0, -20.0, 25.0, 45.0),
    SweepCommand(11.0, 0.0, 15.0, 10.0),
    SweepCommand(15.0, -15.0, 5.0, 25.0),
)
VARYING_SECONDS = 19.0


@dataclass
class Run:
    """The 1 ms record of one closed-loop run (radians and seconds).

    ``estimates[name]`` holds ``(t_s, z2)`` of the listening observers at their samples.
    """

    kind: str
    seed: int
    t_s: np.ndarray
    speed: np.ndarray
    angle: np.ndarray
    encoder: np.ndarray
    volts: np.ndarray
    reference: np.ndarray
    events: list[SweepEvent] = field(default_factory=list)
    commands: list[SweepCommand] = field(default_factory=list)
    estimates: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)


@dataclass(frozen=True)
class Transition:
    """A change of the reference between two plateaus (sample indices into a :class:`Run`)."""

    depart: int
    arrive: int
    end: int
    w_old: float
    w_new: float


# --- simulation ------------------------------------------------------------------------------


def _ticks_per(period_s: float) -> int:
    """Physics steps in a controller period; it must be a whole number of them."""
    n = round(period_s / PHYSICS_DT_S)
    if n < 1 or abs(n * PHYSICS_DT_S - period_s) > 1e-9:
        raise ValueError(f"period {period_s!r} s is not a multiple of the {PHYSICS_DT_S} s physics step")
    return n


def simulate(
    kind: str,
    seed: int,
    seconds: float,
    *,
    square: SquareWave | None = None,
    schedule: Sequence[SweepCommand] = (),
    config: ControlConfig | None = None,
    device: DeviceConfig | None = None,
    listen: bool = False,
) -> Run:
    """Run the device under the onboard controller ``kind`` for ``seconds`` from rest at 0 deg.

    With ``square`` the MCU is in speed mode on that square wave; otherwise it sweeps the
    ``schedule``. ``listen`` runs the other observers beside the MCU on its encoder samples.
    """
    dev_cfg = device or DeviceConfig()
    # as the env does: the MCU's Kalman noise model uses the device's encoder resolution
    cfg = replace(config or ControlConfig(), encoder_counts_per_turn=dev_cfg.encoder.counts_per_turn)
    if square is None and not schedule:
        raise ValueError("simulate: give a square wave or a sweep schedule")
    dev = PitchDevice(dev_cfg, PHYSICS_DT_S)
    try:
        dev.reset(np.random.default_rng(seed), 0.0)
        mcu = OnboardController(cfg, kind)
        mcu.reset(dev.encoder_rad)
        return _loop(dev, mcu, seed, seconds, square, list(schedule), cfg, listen)
    finally:
        dev.close()


def _loop(
    dev: PitchDevice,
    mcu: OnboardController,
    seed: int,
    seconds: float,
    square: SquareWave | None,
    schedule: list[SweepCommand],
    cfg: ControlConfig,
    listen: bool,
) -> Run:
    """The 1 ms loop: reference, listeners, MCU, record, physics step (in that order, as the env)."""
    n = int(round(seconds / PHYSICS_DT_S))
    n_pid, n_obs = _ticks_per(cfg.pid_period_s), _ticks_per(cfg.observer_period_s)
    rec = np.zeros((5, n))  # t, speed, angle, encoder, volts
    tick_t, tick_w, tick_a = [0.0], [0.0], [0.0]
    listeners = {name: make_observer(cfg, name) for name in ("eso", "kalman", "finite_difference")} if listen else {}
    slow_fd = make_observer(cfg, "finite_difference") if listen else None
    for obs in [*listeners.values(), slow_fd]:
        if obs is not None:
            obs.reset(dev.encoder_rad, 0.0)
    est: dict[str, list[tuple[float, float]]] = {name: [] for name in OBSERVERS} if listen else {}
    events: list[SweepEvent] = []
    pending = sorted(schedule, key=lambda c: c.t_s)
    applied: list[SweepCommand] = []
    volts = 0.0
    for j in range(n):
        t = j * PHYSICS_DT_S
        enc = dev.encoder_rad
        if square is not None:
            mcu.set_speed_reference(square.speed_rad_s(t))
        while pending and pending[0].t_s <= t + 1e-9:
            c = pending.pop(0)
            mcu.set_command(math.radians(c.low_deg), math.radians(c.high_deg), math.radians(c.speed_deg_s))
            applied.append(c)
        if listen and j > 0 and j % n_obs == 0:
            for name, obs in listeners.items():
                est[name].append((t, obs.update(enc, cfg.observer_period_s, volts)))
        if listen and j > 0 and j % n_pid == 0 and slow_fd is not None:
            est["finite_difference_pid_rate"].append((t, slow_fd.update(enc, cfg.pid_period_s, volts)))
        volts = mcu.update(enc, t)
        if j > 0 and j % n_pid == 0:
            tick_t.append(t)
            tick_w.append(mcu.reference_speed)
            tick_a.append(mcu.reference_accel)
            events.extend(mcu.sweep_events())
        rec[:, j] = (t, dev.pitch_rate_rad_s, dev.pitch_rad, enc, volts)
        dev.step(volts)
    reference = ideal_reference(
        rec[0], np.array(tick_t), np.array(tick_w), np.array(tick_a), cfg.sweep_accel_rad_s2, stepped=square is not None
    )
    estimates = {k: (np.array([p[0] for p in v]), np.array([p[1] for p in v])) for k, v in est.items()}
    return Run(mcu.kind, seed, rec[0], rec[1], rec[2], rec[3], rec[4], reference, events, applied, estimates)


def ideal_reference(
    t_s: np.ndarray,
    tick_t: np.ndarray,
    tick_w: np.ndarray,
    tick_a: np.ndarray,
    accel_max: float,
    stepped: bool,
) -> np.ndarray:
    """The ideal ``w_ref(t)`` from the PID ticks' ``(t_k, w_k, dw_ref_k)``.

    ``stepped``: the reference steps at the ticks and holds (speed mode). Otherwise it is the sweep's
    trapezoid, whose slope is 0 or +/-``accel_max``: between two ticks it leaves ``w_k`` with
    slope ``dw_ref_k`` and holds once at ``w_(k+1)`` (arrival), or, when ``dw_ref_k = 0``, holds
    ``w_k`` and ramps at ``accel_max`` so as to reach ``w_(k+1)`` at the next tick (departure).
    """
    k = np.clip(np.searchsorted(tick_t, t_s, side="right") - 1, 0, len(tick_t) - 1)
    w0 = tick_w[k]
    if stepped:
        return w0
    k1 = np.minimum(k + 1, len(tick_t) - 1)
    w1, a0, tau = tick_w[k1], tick_a[k], t_s - tick_t[k]
    dw = w1 - w0
    ramp_from_start = w0 + a0 * tau  # arrival: slope a0 from w0, then hold at w1
    low, high = np.minimum(w0, w1), np.maximum(w0, w1)
    arrival = np.clip(ramp_from_start, low, high)
    h = tick_t[k1] - tick_t[k]
    remaining = np.where(h > 0, h - tau, 0.0)
    departure = w1 - np.sign(dw) * np.minimum(np.abs(dw), accel_max * remaining)  # hold, then ramp into w1
    return np.where(k1 == k, w0, np.where(a0 != 0.0, arrival, departure))


# --- metrics ---------------------------------------------------------------------------------


def transitions(reference: np.ndarray) -> list[Transition]:
    """The reference's changes between plateaus (constant for at least ``PLATEAU_MIN_S``)."""
    flat = np.abs(np.diff(reference)) < 1e-9
    plateaus: list[tuple[int, int]] = []
    start = 0
    for j in range(1, len(reference) + 1):
        if j == len(reference) or not flat[j - 1]:
            if (j - start) * PHYSICS_DT_S >= PLATEAU_MIN_S:
                plateaus.append((start, j))
            start = j
    out = []
    for (_, d), (a, e) in zip(plateaus, plateaus[1:], strict=False):
        w_old, w_new = float(reference[d - 1]), float(reference[a])
        if abs(w_new - w_old) >= MIN_STEP_RAD_S:
            out.append(Transition(d - 1, a, e, w_old, w_new))
    return out


def transition_metrics(run: Run, tr: Transition) -> tuple[float, float, bool]:
    """``(overshoot_pct, response_time_s, settled)`` of one transition."""
    dw = tr.w_new - tr.w_old
    sign = math.copysign(1.0, dw)
    past = (run.speed[tr.depart : tr.end] - tr.w_new) * sign
    overshoot = max(0.0, float(past.max())) / abs(dw) * 100.0
    outside = np.nonzero(np.abs(run.speed[tr.arrive : tr.end] - tr.w_new) > SETTLE_FRACTION * abs(dw))[0]
    if len(outside) == 0:
        return overshoot, 0.0, True
    last = int(outside[-1]) + 1  # first sample inside for good
    settled = tr.arrive + last < tr.end
    return overshoot, last * PHYSICS_DT_S, settled


def turnaround_errors(run: Run) -> tuple[list[float], list[float]]:
    """``|theta - end|`` at each reversal at a commanded end: on the true angle and on the encoder (rad)."""
    true_err, enc_err = [], []
    window = int(round(TURN_WINDOW_S / PHYSICS_DT_S))
    for ev in run.events:
        active = [c for c in run.commands if c.t_s <= ev.time_s + 1e-9]
        if not active:
            continue
        c = active[-1]
        end = math.radians(c.high_deg if ev.direction < 0 else c.low_deg)
        if abs(ev.angle_rad - end) > 1e-6:
            continue  # turned by a new command, not at an end
        j = int(round(ev.time_s / PHYSICS_DT_S))
        lo, hi = max(0, j - window), min(len(run.t_s), j + window)
        if hi - lo < window:
            continue  # too close to the end of the run
        pick = np.max if ev.direction < 0 else np.min
        true_err.append(abs(float(pick(run.angle[lo:hi])) - end))
        enc_err.append(abs(float(pick(run.encoder[lo:hi])) - end))
    return true_err, enc_err


def run_metrics(run: Run) -> dict[str, float]:
    """Mean |speed error|, overshoot, response time (and more) of one run (degrees at the edge)."""
    trs = transitions(run.reference)
    out: dict[str, float] = {"transitions": float(len(trs))}
    if not trs:
        nan = math.nan
        out.update(mean_abs_speed_error_deg_s=nan, error_transient_deg_s=nan, error_steady_deg_s=nan,
                   overshoot_pct=nan, overshoot_max_pct=nan, response_time_s=nan, response_time_mean_s=nan, response_time_worst_step_deg_s=nan, unsettled=nan)
    else:
        err = np.abs(run.speed - run.reference)[trs[0].depart :]
        near = np.zeros(len(run.speed), dtype=bool)  # within TRANSIENT_S after a departure
        for tr in trs:
            near[tr.depart : tr.depart + int(round(TRANSIENT_S / PHYSICS_DT_S))] = True
        near = near[trs[0].depart :]
        per = [transition_metrics(run, tr) for tr in trs]
        overshoot = [p[0] for p in per]
        response = [p[1] for p in per]
        out.update(
            mean_abs_speed_error_deg_s=math.degrees(float(err.mean())),
            error_transient_deg_s=math.degrees(float(err[near].sum() / len(err))),
            error_steady_deg_s=math.degrees(float(err[~near].sum() / len(err))),
            overshoot_pct=float(np.mean(overshoot)),
            overshoot_max_pct=float(np.max(overshoot)),
            response_time_s=float(np.max(response)),
            response_time_mean_s=float(np.mean(response)),
            response_time_worst_step_deg_s=math.degrees(abs(trs[int(np.argmax(response))].w_new
                                                             - trs[int(np.argmax(response))].w_old)),
            unsettled=float(sum(not p[2] for p in per)),
        )
    if run.commands:
        true_err, enc_err = turnaround_errors(run)
        out["turnarounds"] = float(len(true_err))
        out["turnaround_angle_error_deg"] = math.degrees(float(np.mean(true_err))) if true_err else math.nan
        out["turnaround_angle_error_encoder_deg"] = math.degrees(float(np.mean(enc_err))) if enc_err else math.nan
    return out


def observer_rms(run: Run) -> dict[str, float]:
    """RMS speed-estimate error (deg/s) of each listening observer, after ``WARMUP_S``.

    Each estimate is held from its sample to the next (what the MCU has at hand at any moment) and
    compared with the true speed at every 1 ms sample: observers at different rates compare fairly.
    """
    out = {}
    keep = run.t_s >= WARMUP_S
    for name, (t, z2) in run.estimates.items():
        k = np.searchsorted(t, run.t_s[keep] + 1e-9, side="right") - 1
        ok = k >= 0
        err = z2[k[ok]] - run.speed[keep][ok]
        out[name] = math.degrees(float(np.sqrt(np.mean(err**2))))
    return out


# --- the experiments -------------------------------------------------------------------------


@dataclass
class Experiments:
    """Every run's metrics, by experiment and controller, and seed 0's runs for the figures."""

    seeds: list[int]
    square: SquareWave
    varying_seconds: float
    metrics: dict[str, dict[str, list[dict[str, float]]]] = field(default_factory=dict)
    observers: list[dict[str, float]] = field(default_factory=list)
    observers_varying: list[dict[str, float]] = field(default_factory=list)
    examples: dict[str, dict[str, Run]] = field(default_factory=dict)


def run_experiments(
    seeds: Sequence[int],
    seconds: float | None = None,
    config: ControlConfig | None = None,
    progress: bool = True,
    controllers: dict[str, str] | None = None,
    keep_examples: bool = True,
) -> Experiments:
    """All runs: every seed x experiment x controller. ``seconds`` shortens every run."""
    controllers = controllers or CONTROLLERS
    square = SquareWave() if seconds is None else SquareWave(seconds=float(seconds))
    varying_s = VARYING_SECONDS if seconds is None else float(seconds)
    ex = Experiments(list(seeds), square, varying_s)
    jobs: list[tuple[str, str, int]] = [
        (exp, key, seed) for seed in seeds for exp in ("square_wave", "varying") for key in controllers
    ]
    for exp in ("square_wave", "varying"):
        ex.metrics[exp] = {key: [] for key in controllers}
        ex.examples[exp] = {}
    for exp, key, seed in tqdm(jobs, desc="control runs", unit="run", disable=not progress):
        kind = controllers[key]
        listen = kind == "eso_is_pid"
        if exp == "square_wave":
            run = simulate(kind, seed, square.seconds, square=square, config=config, listen=listen)
        else:
            run = simulate(kind, seed, varying_s, schedule=VARYING_SCHEDULE, config=config, listen=listen)
        ex.metrics[exp][key].append(run_metrics(run))
        if listen:
            (ex.observers if exp == "square_wave" else ex.observers_varying).append(observer_rms(run))
        if keep_examples and seed == seeds[0]:
            ex.examples[exp][key] = run
    return ex


def _stats(values: Sequence[float]) -> tuple[float, float]:
    a = np.asarray(values, dtype=float)
    return float(np.mean(a)), float(np.std(a))


def summarise(ex: Experiments, config: ControlConfig) -> dict[str, Any]:
    """results.json: the layout of the issue, plus spreads, per-seed values and the goals."""
    results: dict[str, Any] = {
        "setup": {
            "seeds": ex.seeds,
            "physics_dt_s": PHYSICS_DT_S,
            "square_wave": asdict(ex.square),
            "varying_schedule": [asdict(c) for c in VARYING_SCHEDULE],
            "varying_seconds": ex.varying_seconds,
            "settle_fraction": SETTLE_FRACTION,
            "plateau_min_s": PLATEAU_MIN_S,
            "controllers": CONTROLLERS,
        },
        "config": asdict(config),
        "paper": PAPER,
    }
    for exp, by_key in ex.metrics.items():
        results[exp] = {}
        for key, runs in by_key.items():
            names = list(runs[0])
            stats = {name: _stats([r[name] for r in runs]) for name in names}
            entry: dict[str, Any] = {name: mean for name, (mean, _) in stats.items()}
            entry["std"] = {name: std for name, (_, std) in stats.items()}
            entry["per_seed"] = {name: [r[name] for r in runs] for name in names}
            results[exp][key] = entry
    results["observers"] = {}
    for name in OBSERVERS:
        sq = [o[name] for o in ex.observers]
        vy = [o[name] for o in ex.observers_varying]
        mean, std = _stats(sq)
        results["observers"][name] = {
            "speed_estimate_rms_deg_s": mean,
            "std": std,
            "per_seed": sq,
            "varying_speed_estimate_rms_deg_s": _stats(vy)[0] if vy else math.nan,
        }
    results["goals"] = goals(results)
    return results


def _margin(better: Sequence[float], worse: Sequence[float]) -> dict[str, Any]:
    """``worse - better`` per seed: mean, std, wins."""
    m = np.asarray(worse, dtype=float) - np.asarray(better, dtype=float)
    wins = int(np.sum(m > 0))
    return {"margin_mean": float(m.mean()), "margin_std": float(m.std()), "per_seed": m.tolist(),
            "wins": wins, "seeds": len(m), "met": bool(wins == len(m))}


def goals(results: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The issue's goals, each with the margin measured over the seeds."""
    sq = results["square_wave"]
    out = {}
    for name, metric in (("is_pid_mean_error", "mean_abs_speed_error_deg_s"), ("is_pid_overshoot", "overshoot_pct")):
        out[name] = {"metric": metric, "unit": "deg/s" if "deg_s" in metric else "%",
                     **_margin(sq["is_pid"]["per_seed"][metric], sq["pid"]["per_seed"][metric])}
    obs = results["observers"]
    out["eso_vs_finite_difference"] = {"metric": "speed_estimate_rms_deg_s", "unit": "deg/s",
                                       **_margin(obs["eso"]["per_seed"], obs["finite_difference"]["per_seed"])}
    return out


# --- figures ---------------------------------------------------------------------------------


def _plt() -> Any:
    """matplotlib's pyplot on the Agg backend, imported only when a figure is drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


_COLOURS = {"reference": "k", "pid": "#d62728", "is_pid": "#1f77b4", "kalman_is_pid": "#2ca02c", "learned": "#9467bd"}
_LABELS = {"pid": "PID", "is_pid": "integral-separation PID (ESO)", "kalman_is_pid": "IS-PID (Kalman)",
           "learned": "learned (SAC)"}


def square_figure(runs: dict[str, Run], path: Path) -> Path:
    """Figs. 17-18: the square-wave speed responses of PID and IS-PID against the reference."""
    plt = _plt()
    keys = [k for k in ("pid", "is_pid", "learned") if k in runs]
    fig, axes = plt.subplots(len(keys) + 1, 1, figsize=(11, 3.0 * (len(keys) + 1)))
    for ax, key in zip(axes, keys, strict=False):
        r = runs[key]
        ax.plot(r.t_s, np.degrees(r.reference), color="k", lw=1.0, label="reference")
        ax.plot(r.t_s, np.degrees(r.speed), color=_COLOURS[key], lw=0.8, label=_LABELS[key] + " (true speed)")
        ax.set(ylabel="pitch speed (deg/s)", title=f"square wave: {_LABELS[key]}")
        ax.legend(loc="upper right", fontsize=8)
    first = runs[keys[0]]
    trs = transitions(first.reference)
    ax = axes[-1]
    if len(trs) > 1:
        tr = trs[1]
        sl = slice(max(0, tr.arrive - 100), min(len(first.t_s), tr.arrive + 600))
        ax.plot(first.t_s[sl], np.degrees(first.reference[sl]), color="k", lw=1.0, label="reference")
        for key in keys:
            ax.plot(runs[key].t_s[sl], np.degrees(runs[key].speed[sl]), color=_COLOURS[key], lw=1.0,
                    label=_LABELS[key])
        band = SETTLE_FRACTION * abs(tr.w_new - tr.w_old)
        for s in (-1, 1):
            ax.axhline(math.degrees(tr.w_new + s * band), color="grey", ls=":", lw=0.8)
        ax.set(title="one reversal, close up (dotted: the 5 % band)")
        ax.legend(loc="upper right", fontsize=8)
    ax.set(xlabel="time (s)", ylabel="pitch speed (deg/s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def varying_figure(runs: dict[str, Run], path: Path) -> Path:
    """Fig. 19: speed and range changing together; speeds and angles against the references."""
    plt = _plt()
    fig, (ax_w, ax_a) = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    keys = [k for k in ("pid", "is_pid", "learned") if k in runs]
    ref = runs[keys[0]]
    ax_w.plot(ref.t_s, np.degrees(ref.reference), color="k", lw=1.0, label="reference")
    for key in keys:
        r = runs[key]
        ax_w.plot(r.t_s, np.degrees(r.speed), color=_COLOURS[key], lw=0.7, label=_LABELS[key])
        ax_a.plot(r.t_s, np.degrees(r.angle), color=_COLOURS[key], lw=0.8, label=_LABELS[key])
    t_end = ref.t_s[-1]
    for c, nxt in zip(ref.commands, [*ref.commands[1:], None], strict=False):
        t1 = t_end if nxt is None else nxt.t_s
        ax_a.hlines([c.low_deg, c.high_deg], c.t_s, t1, colors="k", linestyles="--", lw=0.8)
    ax_w.set(ylabel="pitch speed (deg/s)", title="speed and range varying together (true speed)")
    ax_a.set(xlabel="time (s)", ylabel="pitch angle (deg)", title="pitch angle (dashed: commanded ends)")
    ax_w.legend(loc="upper right", fontsize=8)
    ax_a.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def observers_figure(run: Run, path: Path) -> Path:
    """The observers' speed estimates against the true speed: around a reversal and in cruise."""
    plt = _plt()
    trs = transitions(run.reference)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    styles = {"finite_difference": ("#bbbbbb", 0.6), "kalman": ("#2ca02c", 1.0), "eso": ("#1f77b4", 1.2),
              "finite_difference_pid_rate": ("#ff7f0e", 1.0)}
    if trs:
        tr = trs[min(1, len(trs) - 1)]
        windows = [(tr.arrive - 50, tr.arrive + 400, "around a reversal"), (tr.arrive + 500, tr.end, "cruise")]
    else:
        windows = [(0, len(run.t_s), "whole run"), (0, len(run.t_s), "whole run")]
    for ax, (a, b, title) in zip(axes, windows, strict=False):
        a, b = max(0, a), min(len(run.t_s), b)
        t0, t1 = run.t_s[a], run.t_s[b - 1]
        for name in ("finite_difference", "finite_difference_pid_rate", "kalman", "eso"):
            t, z2 = run.estimates[name]
            sel = (t >= t0) & (t <= t1)
            kw = {"drawstyle": "steps-post"} if name.startswith("finite") else {}
            ax.plot(t[sel], np.degrees(z2[sel]), color=styles[name][0], lw=styles[name][1], label=name, **kw)
        ax.plot(run.t_s[a:b], np.degrees(run.speed[a:b]), color="k", lw=1.0, label="true speed")
        ax.set(xlabel="time (s)", ylabel="pitch speed (deg/s)", title=title)
    lim = abs(math.degrees(float(np.max(np.abs(run.reference))))) * 2.5
    axes[1].set_ylim(-lim, lim)
    axes[0].legend(loc="best", fontsize=7)
    fig.suptitle(f"speed observers on the same encoder samples (ESO + IS-PID square wave, seed {run.seed})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --- the report ------------------------------------------------------------------------------


def _pm(entry: dict[str, Any], name: str, fmt: str) -> str:
    return f"{entry[name]:{fmt}} ± {entry['std'][name]:{fmt}}"


def report_markdown(results: dict[str, Any], config: ControlConfig, command: str) -> str:
    """report.md: ours beside the paper's, the definitions, the goals with their margins."""
    seeds = results["setup"]["seeds"]
    device = DeviceConfig()
    motor = device.motor
    sq, vy, obs = results["square_wave"], results["varying"], results["observers"]
    sqw = results["setup"]["square_wave"]
    lines = [
        "# Control experiments on the simulated head (paper section 5.2.1, Figs. 17-19)",
        "",
        f"`{command}`: {len(seeds)} seeds ({', '.join(map(str, seeds))}); each seed draws the unit (motor "
        f"parameter spread +/-{motor.parameter_spread:.0%}, encoder zero offset). Device: PyBullet head at 1 kHz, "
        f"geared DC motor with {motor.backlash_deg:g} deg backlash, {motor.dead_zone_v:g} V dead zone, "
        f"{motor.current_limit_a:g} A current limit, Coulomb friction, {device.encoder.counts_per_turn}-count "
        "encoder. The environment's onboard controller (`OnboardController`): observer at "
        f"{config.observer_rate_hz:g} Hz, PID at {config.pid_rate_hz:g} Hz ({config.pid_period_s:g} s, the paper's).",
        "Values are mean ± std over the seeds.",
        "",
        "## Square-wave speed reference (Figs. 17-18)",
        "",
        f"±{sqw['amplitude_deg_s']:g} deg/s alternating every {sqw['half_period_s']:g} s for {sqw['seconds']:g} s "
        "(the head swings between about -10 and +10 deg); the MCU in speed mode, same gains for all.",
        "",
        "| controller | mean abs speed error (deg/s) | overshoot (%) | worst response time (s) | mean response time (s) "
        "| paper mean error (deg/s) |",
        "|---|---|---|---|---|---|",
    ]
    paper_err = {"pid": PAPER["pid_mean_abs_speed_error_deg_s"], "is_pid": PAPER["is_pid_mean_abs_speed_error_deg_s"]}
    for key, entry in sq.items():
        paper = f"{paper_err[key]:.4f}" if key in paper_err else "-"
        lines.append(f"| {_LABELS[key]} | {_pm(entry, 'mean_abs_speed_error_deg_s', '.3f')} | "
                     f"{_pm(entry, 'overshoot_pct', '.1f')} | {_pm(entry, 'response_time_s', '.3f')} | "
                     f"{_pm(entry, 'response_time_mean_s', '.3f')} | {paper} |")
    lines += [
        "",
        "## Speed and range varying together (Fig. 19)",
        "",
        "The MCU on its sweep (reference acceleration "
        f"{math.degrees(config.sweep_accel_rad_s2):.0f} deg/s^2), a new command at each row:",
        "",
        "| from (s) | range (deg) | speed (deg/s) |",
        "|---|---|---|",
    ]
    for c in results["setup"]["varying_schedule"]:
        if c["t_s"] < results["setup"]["varying_seconds"]:
            lines.append(f"| {c['t_s']:g} | {c['low_deg']:g} .. {c['high_deg']:g} | {c['speed_deg_s']:g} |")
    lines += [
        "",
        "| controller | worst response time (s) | mean response time (s) | mean abs speed error (deg/s) | "
        "overshoot (%) | turn-around angle error, true (deg) | same, encoder (deg) |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, entry in vy.items():
        lines.append(
            f"| {_LABELS[key]} | {_pm(entry, 'response_time_s', '.3f')} | {_pm(entry, 'response_time_mean_s', '.3f')} | "
            f"{_pm(entry, 'mean_abs_speed_error_deg_s', '.3f')} | {_pm(entry, 'overshoot_pct', '.1f')} | "
            f"{_pm(entry, 'turnaround_angle_error_deg', '.3f')} | {_pm(entry, 'turnaround_angle_error_encoder_deg', '.3f')} |"
        )
    worst_steps = ", ".join(f"{_LABELS[k]} {np.mean(e['per_seed']['response_time_worst_step_deg_s']):.0f}"
                            for k, e in vy.items())
    lines += [
        "",
        f"Paper: worst response time {PAPER['worst_response_time_s']} s. The worst transition of a run is mostly a "
        "small speed change, whose 5 % band is narrow against the speed ripple (mean size of the worst transition's "
        f"step, deg/s: {worst_steps}); the mean response time is the typical one.",
        "",
        "## Observers (same runs)",
        "",
        "On the ESO + IS-PID runs the Kalman filter and the raw encoder difference listen to the MCU's encoder "
        f"samples ({config.observer_rate_hz:g} Hz). `finite_difference_pid_rate` is the raw difference over a PID "
        "period, for context.",
        "",
        "| observer | RMS speed-estimate error, square wave (deg/s) | same, varying run (deg/s) |",
        "|---|---|---|",
    ]
    for name, entry in obs.items():
        lines.append(f"| {name} | {entry['speed_estimate_rms_deg_s']:.3f} ± {entry['std']:.3f} | "
                     f"{entry['varying_speed_estimate_rms_deg_s']:.3f} |")
    lines += ["", "## Goals", ""]
    for name, g in results["goals"].items():
        per = ", ".join(f"{m:+.3g}" for m in g["per_seed"])
        verdict = "met" if g["met"] else "NOT met"
        what = {"is_pid_mean_error": "IS-PID beats PID on mean abs speed error (square wave)",
                "is_pid_overshoot": "IS-PID beats PID on overshoot (square wave)",
                "eso_vs_finite_difference": "ESO beats the raw encoder difference on RMS speed-estimate error"}[name]
        lines.append(f"- {what}: {verdict}; margin {g['margin_mean']:.3g} ± {g['margin_std']:.3g} {g['unit']}, "
                     f"wins {g['wins']}/{g['seeds']} seeds (per seed: {per}).")
    lines += ["", "## Notes", ""] + [f"- {n}" for n in _notes(results)]
    lines += ["", "## Definitions", ""] + [f"- {d}" for d in DEFINITIONS]
    lines += ["", "## Tuning", "", _tuning_method(), ""]
    lines += ["", "## Gains", "", "One `ControlConfig` for every controller kind; tuning method in its docstring.", "",
              "| field | value |", "|---|---|"]
    lines += [f"| `{k}` | {v} |" for k, v in asdict(config).items()]
    lines += ["", "Figures: `square_wave.png` (Figs. 17-18), `varying.png` (Fig. 19), `observers.png`.", ""]
    return "\n".join(lines)


def _notes(results: dict[str, Any]) -> list[str]:
    """What the numbers say beyond the tables (each sentence computed from ``results``)."""
    sq, vy, obs = results["square_wave"], results["varying"], results["observers"]
    err = "mean_abs_speed_error_deg_s"
    ratio = sq["is_pid"][err] / PAPER["is_pid_mean_abs_speed_error_deg_s"]
    rel = abs(vy["pid"][err] - vy["is_pid"][err]) / max(vy["pid"][err], 1e-9)
    sweep_alike = "within 10 % of each other" if rel < 0.1 else f"{rel:.0%} apart"
    notes = [
        f"Our square-wave errors are {ratio:.1f} times the paper's for the IS-PID: every second the reference steps "
        "by 40 deg/s at once and the transient that follows (observer lag, gear backlash) dominates the mean; the "
        "paper does not give its square wave's amplitude or period.",
        f"The IS-PID's remaining overshoot ({sq['is_pid']['overshoot_pct']:.0f} %) is the gear ringing across its "
        "backlash for 10-20 ms after the voltage step, a property of the drive; the plain PID's "
        f"({sq['pid']['overshoot_pct']:.0f} %) is its integral winding up over the first ticks after a step, which the "
        "separation prevents.",
        f"On the sweep the plain PID scores {vy['pid'][err]:.2f} and the IS-PID {vy['is_pid'][err]:.2f} deg/s "
        f"({sweep_alike}): the reference ramps its reversals, so the error mostly stays inside epsilon and the "
        "separation seldom triggers. At the turn-arounds the integral winds during the reference's ramp (the "
        "observer lags it), for both.",
    ]
    if "kalman_is_pid" in sq:
        better = sq["kalman_is_pid"][err] < sq["is_pid"][err]
        notes.append(
            f"The Kalman variant is {'better' if better else 'worse'} on the square wave "
            f"({sq['kalman_is_pid'][err]:.2f} deg/s) and "
            f"{'better' if vy['kalman_is_pid'][err] < vy['is_pid'][err] else 'worse'} on the sweep "
            f"({vy['kalman_is_pid'][err]:.2f} deg/s) than the ESO; its noise density was not retuned with the gains.")
    notes.append(
        f"The raw difference at the observer rate is one count in {1e3 / results['config']['observer_rate_hz']:g} ms "
        f"at best ({obs['finite_difference']['speed_estimate_rms_deg_s']:.1f} deg/s RMS); the observers' RMS on the "
        "square wave is mostly their lag over the steps.")
    return notes


def _tuning_method() -> str:
    """The "Tuning method:" paragraph of :class:`ControlConfig`'s docstring, on one line."""
    doc = ControlConfig.__doc__ or ""
    start = doc.find("Tuning method:")
    if start < 0:
        return "(ControlConfig states no tuning method)"
    para = doc[start:].split("\n\n", 1)[0]
    return " ".join(para.split())


DEFINITIONS = (
    "Reference: the ideal curve, the speed mode's steps or the sweep's trapezoid (exact between PID ticks). "
    f"A plateau: the reference constant for at least {PLATEAU_MIN_S:g} s; a transition goes from one plateau's end "
    "(departure) to the next one's start (arrival), step dw = w_new - w_old.",
    "Mean abs speed error: mean of |w - w_ref| over the 1 ms samples from the first transition's departure to the end, "
    "w the simulator's true pitch speed.",
    "Overshoot: max((w - w_new) sign(dw)) / |dw| in %, from the departure to the next plateau's end (0 if w never "
    "passes w_new); the mean over the transitions of a run.",
    f"Response time: from the arrival until |w - w_new| stays within {SETTLE_FRACTION:.0%} of |dw| to the plateau's "
    "end (the plateau's length if it never does); the worst transition of a run (the mean is listed too). For the "
    "sweep the reference's own ramp is not counted.",
    "Turn-around angle error: |extreme angle - commanded end| at each reversal of the sweep reference at an end; "
    "'true' is the head's angle (it includes the encoder's zero offset, up to 0.3 deg, which no controller sees), "
    "'encoder' is what the MCU reads.",
    f"Observer error: RMS of z2 - w after {WARMUP_S:g} s, each estimate held from its encoder sample to the next "
    "(what the MCU has at hand at any moment) against the true w at every 1 ms sample.",
)


# --- the command -----------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("reports/control"), help="report folder")
    parser.add_argument("--seeds", type=int, default=5, help="number of seeds (default 5)")
    parser.add_argument("--seed-start", type=int, default=1000,
                        help="first seed (default 1000: the evaluation seeds; nothing was tuned or trained on them)")
    parser.add_argument("--learned", type=Path, default=None,
                        help="the learned speed controller (default: models/speed_controller.npz when it exists)")
    parser.add_argument("--no-learned", action="store_true", help="leave the learned controller out")
    parser.add_argument("--robustness", action="store_true",
                        help="also run IS-PID and the learned controller under the four device changes")
    parser.add_argument("--seconds", type=float, default=None,
                        help="length of every run in s (default: 12 s square wave, 19 s varying); for smoke tests")


def run(args: argparse.Namespace) -> Path:
    """Run every experiment and write the report folder (atomically)."""
    if args.seeds < 1:
        raise ValueError(f"--seeds: must be >= 1, got {args.seeds}")
    if args.seconds is not None and not args.seconds >= 1.0:
        raise ValueError(f"--seconds: must be >= 1, got {args.seconds}")
    config = ControlConfig(encoder_counts_per_turn=DeviceConfig().encoder.counts_per_turn)
    controllers = dict(CONTROLLERS)
    learned_meta: dict[str, Any] = {}
    if not args.no_learned:
        from lidar_pitch_device.control.learned import DEFAULT_MODEL, load_model

        path = args.learned
        if path is not None or DEFAULT_MODEL.is_file():
            learned_meta = load_model(path).meta  # a missing --learned file raises here, with its name
            config = replace(config, learned_model_path="" if path is None else str(path))
            controllers["learned"] = "learned"
    seeds = list(range(args.seed_start, args.seed_start + args.seeds))
    ex = run_experiments(seeds, args.seconds, config, controllers=controllers)
    results = summarise(ex, config)
    results["setup"]["controllers"] = controllers
    robustness = None
    if "learned" in controllers:
        results["learned_vs_is_pid"] = control_learned.paired_table(ex.metrics)
        results["learned_meta"] = learned_meta
        if args.robustness:
            pair = {k: controllers[k] for k in ("is_pid", "learned")}
            runs = control_learned.run_robustness(seeds, config, args.seconds, pair)
            robustness = control_learned.robustness_summary(ex.metrics, runs)
            results["robustness"] = robustness
    command = (f"python evaluate.py control --out {args.out} --seeds {args.seeds} --seed-start {args.seed_start}"
               + (f" --learned {args.learned}" if args.learned is not None else "")
               + (" --no-learned" if args.no_learned else "") + (" --robustness" if args.robustness else ""))
    if args.seconds is not None:
        command += f" --seconds {args.seconds:g}"
    with atomic_dir(args.out) as out:
        write_json(out / "results.json", results)
        report = report_markdown(results, config, command)
        if "learned_vs_is_pid" in results:
            extra = control_learned.report_lines(results["learned_vs_is_pid"], robustness, learned_meta)
            report = report.replace("\n## Observers", "\n" + "\n".join(extra) + "\n## Observers", 1)
        (out / "report.md").write_text(report)
        square_figure(ex.examples["square_wave"], out / "square_wave.png")
        varying_figure(ex.examples["varying"], out / "varying.png")
        observers_figure(ex.examples["square_wave"]["is_pid"], out / "observers.png")
    sq = results["square_wave"]
    print(f"wrote {args.out}/report.md, results.json, square_wave.png, varying.png, observers.png")
    for key in [k for k in ("pid", "is_pid", "learned") if k in sq]:
        e = sq[key]
        print(f"  square {key:7s} mean |e| {e['mean_abs_speed_error_deg_s']:.3f} deg/s, overshoot "
              f"{e['overshoot_pct']:.1f} %, worst response {e['response_time_s']:.3f} s")
    for name, g in results["goals"].items():
        print(f"  goal {name}: {'met' if g['met'] else 'NOT met'} (margin {g['margin_mean']:.3g} ± "
              f"{g['margin_std']:.3g} {g['unit']}, {g['wins']}/{g['seeds']} seeds)")
    for exp, rows in results.get("learned_vs_is_pid", {}).items():
        for metric in ("mean_abs_speed_error_deg_s", "overshoot_pct"):
            r = rows[metric]
            print(f"  {exp} learned - IS-PID {metric}: {r['mean_diff']:+.3f} [{r['diff_ci95_low']:+.3f}, "
                  f"{r['diff_ci95_high']:+.3f}] ({r['losses']}/{r['n_pairs']} seeds lower)")
    return Path(args.out)
