"""Write ``docs/dataflow.svg``: the data flow of one step, scene -> device -> sensor -> scores -> env -> policy.

    python docs/make_dataflow_svg.py

The picture is the diagram of ``docs/architecture.md`` §1, drawn as plain SVG (no dependencies).
Edit the boxes and arrows here, not the SVG.
"""

from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import escape

OUT = Path(__file__).resolve().parent / "dataflow.svg"
WIDTH, HEIGHT = 990, 980
LINE_PX = 18  # text line height

# fill colours by package
SIM = "#e8f0fb"  # lidar_pitch_env (PyBullet simulator)
DEVICE = "#e9f6e6"  # lidar_pitch_device (the device model, no PyBullet)
POLICY = "#fdf0dc"  # policies

# name: (x, y, width, fill, title, lines)
BOXES: dict[str, tuple[int, int, int, str, str, tuple[str, ...]]] = {
    "scene": (20, 80, 270, SIM, "SCENE", ("world.py · scene.py · people/", "scenery, and people posed", "as functions of time")),
    "head": (350, 80, 270, SIM, "DEVICE: the head", (
        "device.py · motor.py (PyBullet)", "DC motor, gear backlash,", "gravity, end stops; 1 kHz")),
    "mcu": (690, 80, 270, DEVICE, "DEVICE: the MCU", (
        "lidar_pitch_device/control/", "sweep reference, ESO at 500 Hz,", "speed PID (Eq. 21) at 20 Hz")),
    "sensor": (230, 300, 520, SIM, "SENSOR", (
        "lidar.py · raycast.py · camera.py",
        "ray i fired at t_i, cast at θ(t_i) against the bodies at t_i;",
        "range bias and noise; camera frame")),
    "scores": (230, 480, 520, SIM, "SCORES", (
        "scores.py · cloud.py",
        "sweeps of the encoder pitch, pairs (s, j), in-reach time T_sj,",
        "TAP, integrity, density, deformation, Q")),
    "env": (230, 660, 520, SIM, "ENV", (
        "env.py · LidarPitchEnv.step()",
        "obs, reward, info {scores, ground_truth}")),
    "policy": (230, 840, 420, POLICY, "POLICY", ("policies/ · predict(obs) → action",)),
}


def box_height(name: str) -> int:
    return 34 + LINE_PX * len(BOXES[name][5])


def anchor(name: str, side: str, frac: float = 0.5) -> tuple[float, float]:
    """A point on a box's side: ``top``, ``bottom``, ``left`` or ``right``, ``frac`` along it."""
    x, y, w, *_ = BOXES[name]
    h = box_height(name)
    return {"top": (x + frac * w, y), "bottom": (x + frac * w, y + h),
            "left": (x, y + frac * h), "right": (x + w, y + frac * h)}[side]


def draw_box(name: str) -> list[str]:
    x, y, w, fill, title, lines = BOXES[name]
    h = box_height(name)
    out = [f'<rect x="{x}" y="{y}" width="{w}" height="{h}" rx="8" fill="{fill}" stroke="#445" stroke-width="1.5"/>',
           f'<text x="{x + 12}" y="{y + 22}" class="title">{escape(title)}</text>']
    for k, line in enumerate(lines):
        out.append(f'<text x="{x + 12}" y="{y + 22 + LINE_PX * (k + 1)}">{escape(line)}</text>')
    return out


def arrow(points: list[tuple[float, float]], label: str = "", label_at: tuple[float, float] | None = None,
          anchor_text: str = "start") -> list[str]:
    path = " ".join(f"{x:.0f},{y:.0f}" for x, y in points)
    out = [f'<polyline points="{path}" fill="none" stroke="#334" stroke-width="1.6" marker-end="url(#head)"/>']
    if label:
        lx, ly = label_at if label_at is not None else points[0]
        for k, part in enumerate(label.split("\n")):
            out.append(f'<text x="{lx:.0f}" y="{ly + LINE_PX * k:.0f}" class="label" text-anchor="{anchor_text}">'
                       f'{escape(part)}</text>')
    return out


def svg() -> str:
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{HEIGHT}" viewBox="0 0 {WIDTH} {HEIGHT}" '
        'font-family="DejaVu Sans, Helvetica, Arial, sans-serif" font-size="13">',
        "<title>lidar-pitch: the data flow of one step</title>",
        '<defs><marker id="head" markerWidth="10" markerHeight="8" refX="9" refY="4" orient="auto">'
        '<path d="M0,0 L10,4 L0,8 z" fill="#334"/></marker>'
        "<style>.title{font-weight:bold;font-size:14px}.label{fill:#335;font-style:italic;font-size:12px}</style></defs>",
        f'<rect width="{WIDTH}" height="{HEIGHT}" fill="white"/>',
    ]
    for name in BOXES:
        parts += draw_box(name)
    scene_b, head_b = anchor("scene", "bottom"), anchor("head", "bottom")
    sensor_t = anchor("sensor", "top")
    merge_y = scene_b[1] + 45
    parts += arrow([(155, 30), (155, 80)], "ScenarioConfig + seed (reset)", (167, 52))
    parts += arrow([scene_b, (scene_b[0], merge_y), (sensor_t[0] - 120, merge_y), (sensor_t[0] - 120, sensor_t[1])],
                   "bodies at any time t", (scene_b[0] + 10, scene_b[1] + 22))
    parts += arrow([head_b, (head_b[0], sensor_t[1])], "true pitch θ(t),\nencoder counts", (head_b[0] + 10, head_b[1] + 22))
    mcu_l, head_r = anchor("mcu", "left", 0.35), anchor("head", "right", 0.35)
    parts += arrow([mcu_l, head_r], "volts", (head_r[0] + 35, head_r[1] - 8), "middle")
    head_r2, mcu_l2 = anchor("head", "right", 0.75), anchor("mcu", "left", 0.75)
    parts += arrow([head_r2, mcu_l2], "counts", (head_r2[0] + 35, head_r2[1] + 18), "middle")
    for a, b, label in (("sensor", "scores", "returns: range, beam, t_i, body hit, encoder pitch"),
                        ("scores", "env", "finished sweeps, running scores"),
                        ("env", "policy", "obs: scan, pitch, encoder, image (what the device measures)\n"
                                          "info[\"ground_truth\"]: only *-oracle policies and training/")):
        x = anchor(b, "top")[0]
        top, bottom = (x, anchor(a, "bottom")[1]), anchor(b, "top")
        parts += arrow([top, bottom], label, (top[0] + 12, top[1] + 20))
    pol_r, mcu_r = anchor("policy", "right"), anchor("mcu", "right", 0.5)
    loop_x = WIDTH - 6
    parts += arrow([pol_r, (loop_x, pol_r[1]), (loop_x, mcu_r[1]), mcu_r],
                   "action: a sweep (range ends, speed) to the MCU,", (loop_x - 8, pol_r[1] - 26), "end")
    parts.append(f'<text x="{loop_x - 8:.0f}" y="{pol_r[1] + 20:.0f}" class="label" text-anchor="end">'
                 "or volts, straight to the head</text>")
    legend = ((SIM, "lidar_pitch_env/: the PyBullet simulator"), (DEVICE, "lidar_pitch_device/: no PyBullet"),
              (POLICY, "policies/"))
    for k, (fill, text) in enumerate(legend):
        x = 20 + 330 * k
        parts.append(f'<rect x="{x}" y="{HEIGHT - 30}" width="16" height="14" fill="{fill}" stroke="#445"/>')
        parts.append(f'<text x="{x + 24}" y="{HEIGHT - 18}">{escape(text)}</text>')
    parts.append("</svg>")
    return "\n".join(parts) + "\n"


def main() -> None:
    OUT.write_text(svg(), encoding="utf-8")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
