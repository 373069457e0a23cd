"""Print the numbers that ``docs/models.md`` quotes, computed from the code; ``--check`` finds stale ones.

    python docs/quoted_numbers.py            # every number, with where it comes from
    python docs/quoted_numbers.py --check    # exit 1 if one of them no longer appears in docs/models.md

Each entry is a label and the text(s) the page must contain for it. The check is textual: it
catches a changed default or a changed result, not a wrong sentence around a right number.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

PAGE = ROOT / "docs" / "models.md"


def _deg(rad: float, digits: int = 2) -> str:
    return f"{math.degrees(rad):.{digits}f}"


def _device_numbers() -> list[tuple[str, list[str]]]:
    from lidar_pitch_device.config import DeviceConfig, LidarConfig, SweepLimits
    from lidar_pitch_env.config import EnvConfig
    from lidar_pitch_env.lidar import LidarModel

    dev, env = DeviceConfig(), EnvConfig()
    head, lidar, enc = dev.head, dev.lidar, dev.encoder
    out: list[tuple[str, list[str]]] = [("pivot height h_p", [f"{head.pivot_height_m:g} m"])]
    for res in (0.5, 0.25):
        model = LidarModel(LidarConfig(resolution_deg=res), head)
        out.append((f"{res} deg mode: T, N, field time, ray gap", [
            f"{model.scan_period_s * 1e3:g} ms", f"| {model.num_beams} |",
            f"{model.fire_offsets_s[-1] * 1e3:g} ms", f"{model.fire_offsets_s[1] * 1e6:.1f} µs"]))
    out += [
        ("sweep fraction", [f"{lidar.sweep_fraction:g} T"]),
        ("pose period and its half", [f"({env.pose_period_s * 1e3:g} ms)", f"{env.pose_period_s * 0.5e3:g} ms old"]),
        ("range noise sigma, systematic bound", [f"σ = {lidar.noise_sigma_m * 1e3:g} mm",
                                                 f"±{lidar.systematic_error_max_m * 1e3:g} mm"]),
        ("range limits", [f"{lidar.range_min_m:g}–{lidar.range_max_m:g} m"]),
        ("encoder counts, one count, zero offset", [f"{enc.counts_per_turn} counts",
                                                    f"{360 / enc.counts_per_turn:.3f}°",
                                                    f"±{enc.zero_offset_max_deg:g}°"]),
        ("encoder samples a step", [f"({env.substeps} values)"]),
        ("pitch limits", [f"{head.pitch_limits_deg[0]:g}° to {head.pitch_limits_deg[1]:g}°".replace("-", "−")]),
        ("sweep action range", [f"{SweepLimits().pitch_range_deg[0]:g}° to {SweepLimits().pitch_range_deg[1]:g}°"
                                .replace("-", "−")]),
        ("longest sweep", [f"({env.max_sweep_s:g} s)"]),
    ]
    return out


def _lmcs_numbers() -> list[tuple[str, list[str]]]:
    from lidar_pitch_device.config import DeviceConfig, SweepLimits
    from policies.lmcs import (
        EYE_FIELD_RAD,
        RangeModel,
        SpeedModel,
        bionic_range,
        brute_force_speed,
        matching_speed,
        target_band,
    )

    head = DeviceConfig().head
    rm, sm = RangeModel(), SpeedModel()
    h = head.pivot_height_m + head.lidar_offset_m[2]
    limits = tuple(math.radians(a) for a in head.pitch_limits_deg)
    full = tuple(math.radians(a) for a in SweepLimits().pitch_range_deg)
    out: list[tuple[str, list[str]]] = [
        ("eye field", [f"{math.degrees(EYE_FIELD_RAD):g}°"]),
        ("H_max, margin", [f"{rm.person_height_max_m:g} m", f"{math.degrees(rm.margin_rad):g}°"]),
        ("k, delta_max, omega_min, omega_max", [f"k = {sm.k:g}", f"δ_max = {sm.delta_max_m:g} m",
                                                f"ω_min = {math.degrees(sm.speed_min_rad_s):g}°/s",
                                                f"ω_max = {math.degrees(sm.speed_max_rad_s):g}°/s"]),
    ]
    for d in (3.0, 8.0, 15.0):
        band = target_band(d, h, rm.person_height_max_m)
        rng = bionic_range(d, h, limits, full, rm)
        out.append((f"range at d_lo = {d:g} m", [f"[{_deg(band[0])}°, {_deg(band[1])}°]".replace("-", "−"),
                                                  f"[{_deg(rng[0])}°, {_deg(rng[1])}°]".replace("-", "−")]))
    for d, v in ((3.0, 2.0), (5.0, 3.0), (15.0, 6.0)):
        rng = bionic_range(d, h, limits, full, rm)
        closed = matching_speed(rng, v, d, h, rm.person_height_max_m, sm)
        brute = brute_force_speed(rng, v, d, h, rm.person_height_max_m, sm)
        out.append((f"omega* closed form and brute force, d = {d:g} m, v = {v:g} m/s",
                     [f"| {_deg(closed)}°/s | {_deg(brute)}°/s |"]))
    return out


def _control_numbers() -> list[tuple[str, list[str]]]:
    from lidar_pitch_device.control.config import ControlConfig
    from lidar_pitch_device.control.eso import eso_spectral_radius

    c = ControlConfig()
    b = c.eso_betas
    w = c.eso_bandwidth_rad_s
    han_h = 0.05
    han = (1 / han_h, 1 / (3 * han_h**2), 2 / (8**2 * han_h**3))
    return [
        ("observer rate, longest step, delta, omega_o", [f"{c.observer_rate_hz:g} Hz", f"{c.eso_max_step_s * 1e3:g} ms",
                                                          f"`eso_delta_rad` = {c.eso_delta_rad:g}",
                                                          f"`eso_bandwidth_rad_s` = {w:g}"]),
        ("delta in degrees and encoder counts", [f"({math.degrees(c.eso_delta_rad):.2f}°, about "
                                                 f"{c.eso_delta_rad / (2 * math.pi / c.encoder_counts_per_turn):.1f} counts)"]),
        ("ESO gains", [f"β = ({b[0]:g}, {b[1]:g}, {b[2]:.1f})"]),
        ("spectral radius, shipped at its step",
         [f"{eso_spectral_radius(b, c.eso_delta_rad, c.eso_max_step_s):.3f} (stable)"]),
        ("spectral radius, shipped at the PID period",
         [f"{eso_spectral_radius(b, c.eso_delta_rad, c.pid_period_s):.3f} (unstable)"]),
        ("spectral radius, uncorrected gains",
         [f"{eso_spectral_radius((3 * w, 3 * w**2, w**3), c.eso_delta_rad, c.eso_max_step_s):.3f}"]),
        ("spectral radius, Han's classic set at h = delta = 50 ms", [f"{eso_spectral_radius(han, han_h, han_h):.3f}"]),
        ("PID period", [f"1 / `pid_rate_hz` = {c.pid_period_s:g}"]),
        ("kp, ki, kd, kf, kc", [f"`kp_v_s_rad` = {c.kp_v_s_rad:g}", f"`ki_v_rad` = {c.ki_v_rad:g}",
                                f"`kd_v_s2_rad` = {c.kd_v_s2_rad:g}", f"`kf_v_s_rad` = {c.kf_v_s_rad:.1f}",
                                f"`friction_feedforward_v` = {c.friction_feedforward_v:g}"]),
        ("epsilon", [f"`separation_threshold_rad_s` = {c.separation_threshold_rad_s:g} "
                     f"({math.degrees(c.separation_threshold_rad_s):.0f}°/s)"]),
        ("voltage limit", [f"`voltage_limit_v` = {c.voltage_limit_v:g}"]),
    ]


def _perception_numbers() -> list[tuple[str, list[str]]]:
    import torch

    from lidar_pitch_device.config import DeviceConfig
    from lidar_pitch_env.camera import HeadCamera
    from training.detector import DetectorOptions
    from training.detector_loss import YoloLossConfig

    y, d = YoloLossConfig(), DetectorOptions()
    sdsn = torch.load(ROOT / "models" / "sdsn.pt", weights_only=True)
    meta, cfg = sdsn["meta"], sdsn["config"]
    dev = DeviceConfig()
    cam = HeadCamera(dev.camera, dev.head)
    dist, speed = cfg["distance_classes"], cfg["speed_classes"]
    return [
        ("lambda_coord, lambda_noobj, ignore IoU", [f"{y.lambda_coord:g} and {y.lambda_noobj:g}",
                                                    f"IoU above {y.ignore_iou:g}"]),
        ("detector tau, stage epochs", [f"{d.tau:g} in stage 2", f"({d.stage1_epochs} epochs by default)",
                                        f"FBCE ({d.stage2_epochs} epochs)"]),
        ("SDSN classes (shipped)", [f"{len(dist) - 1} distance classes (edges {', '.join(f'{e:g}' for e in dist)} m)",
                                    f"{len(speed) - 1} speed classes (edges {', '.join(f'{e:g}' for e in speed)} m/s)"]),
        ("SDSN mu, tau (shipped)", [f"| μ | uniform-mixing coefficient | {meta['options']['mu']:g} |",
                                    f"| τ | focal coefficient | {meta['options']['tau']:g} |"]),
        ("SDSN window t and u_d (shipped)", [f"t = {cfg['sequence_steps']} steps",
                                             f"u_d = {meta['deflation_px']:g} px"]),
        ("camera size, field, focal length", [f"({dev.camera.width_px}×{dev.camera.height_px}, "
                                              f"{dev.camera.horizontal_fov_deg:g}° horizontal field)",
                                              f"{cam.focal_px:.1f} px"]),
    ]


def _score_numbers() -> list[tuple[str, list[str]]]:
    import numpy as np

    from lidar_pitch_env.config import PersonConfig
    from lidar_pitch_env.env import _REVERSAL_COUNTS
    from lidar_pitch_env.people import Person
    from lidar_pitch_env.people.person import AABB_MARGIN_M
    from lidar_pitch_env.scores import ScanScorer

    person = Person(PersonConfig(motion="static", speed_m_s=0.0, start_xy_m=(5.0, 0.0), height_m=1.75),
                    np.random.default_rng(0))
    import inspect

    complete = inspect.signature(ScanScorer).parameters["complete_fraction"].default
    return [
        ("reversal", [f"{_REVERSAL_COUNTS} encoder counts ({_REVERSAL_COUNTS * 360 / 4096:.2f}°)"]),
        ("complete fraction", [f"`complete_fraction` = {complete:g}"]),
        ("shoulder breadth / height, silhouette at 1.75 m",
         [f"({person.shoulder_width_m / person.height_m:.2f} of the height)",
          f"{person.silhouette_area_m2:.2f} m² at 1.75 m"]),
        ("bounds margin", [f"{AABB_MARGIN_M * 100:g} cm margin"]),
    ]


def entries() -> list[tuple[str, list[str]]]:
    return [*_device_numbers(), *_lmcs_numbers(), *_control_numbers(), *_perception_numbers(), *_score_numbers()]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="fail if a number is missing from docs/models.md")
    args = parser.parse_args()
    page = PAGE.read_text(encoding="utf-8")
    missing = 0
    for label, texts in entries():
        for text in texts:
            ok = text in page
            missing += not ok
            if not args.check or not ok:
                print(f"{'ok     ' if ok else 'MISSING'}  {label}: {text}")
    if args.check:
        print(f"{missing} missing" if missing else "docs/models.md: every number found")
    return 1 if args.check and missing else 0


if __name__ == "__main__":
    raise SystemExit(main())
