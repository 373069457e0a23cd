"""A recorded episode as a video (MP4 through ``imageio-ffmpeg``, or GIF): one frame a step.

Each frame shows the side view (the cloud gathered so far, the head and its scan plane, the
people), the head camera's latest frame with the detector's boxes when the recording carries
them (``recorder.annotate(detections=...)``, as ``evaluate.py demo`` does for the cascade) or
else the ground-truth boxes, labelled as such, and the running scores.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lidar_pitch_env.render import _COLOURS, _line, _to_px, side_view
from lidar_pitch_env.render import HEIGHT_PX as SIDE_H
from lidar_pitch_env.render import WIDTH_PX as SIDE_W

if TYPE_CHECKING:
    from lidar_pitch_env.recorder import EpisodeRecorder

FRAME_W, FRAME_H = 1072, 400  # multiples of 16: no resizing by the H.264 encoder
_CAMERA_W, _CAMERA_H = 427, 320
_BAR_Y = 328
_DETECTION = (255, 200, 0)
_TRUTH = (40, 220, 90)


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: a fixed-size bitmap font
        return ImageFont.load_default()


def _fmt(value, spec: str, scale: float = 1.0) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return format(float(value) * scale, spec)


class _Stamps:
    """Text rendered once per (text, size, colour) and pasted after: FreeType costs ms a call."""

    def __init__(self) -> None:
        self._fonts: dict[int, object] = {}
        self._cache: dict[tuple[str, int, tuple[int, int, int]], object] = {}

    def __call__(self, canvas, xy, text: str, size: int, colour) -> None:
        from PIL import Image, ImageDraw

        key = (text, size, tuple(colour))
        stamp = self._cache.get(key)
        if stamp is None:
            font = self._fonts.setdefault(size, _font(size))
            left, top, right, bottom = font.getbbox(text)
            stamp = Image.new("RGBA", (max(right, 1), max(bottom, 1)), (0, 0, 0, 0))
            ImageDraw.Draw(stamp).text((0, 0), text, fill=(*colour, 255), font=font)
            if len(self._cache) > 4096:
                self._cache.clear()
            self._cache[key] = stamp
        x = min(int(xy[0]), canvas.width - stamp.width)  # a label near the right edge stays whole
        canvas.paste(stamp, (max(x, 0), int(xy[1])), stamp)


class _CloudLayer:
    """The side view's points, drawn once each as they arrive (not the whole cloud every frame)."""

    def __init__(self) -> None:
        self.colour = np.zeros((SIDE_H, SIDE_W, 3), dtype=np.uint8)
        self.mask = np.zeros((SIDE_H, SIDE_W), dtype=bool)

    def add(self, xyz: np.ndarray, owner: np.ndarray) -> None:
        u, v = _to_px(xyz[:, 0], xyz[:, 2])
        ok = (u >= 0) & (u < SIDE_W) & (v >= 0) & (v < SIDE_H)
        for name, sel in (("ground", owner == -2), ("static", owner == -1), ("person", owner >= 0)):
            sel = sel & ok
            self.colour[v[sel], u[sel]] = _COLOURS[name]
            self.mask[v[sel], u[sel]] = True


def frames(rec: EpisodeRecorder, title: str = "", every: int = 1, scale: float = 1.0):
    """Yield the video's frames (H, W, 3) uint8, one per ``every`` recorded steps."""
    from PIL import Image, ImageDraw

    f = rec.facts
    cloud = rec.cloud
    times = cloud.time_s
    xyz, owner = cloud.xyz, cloud.owner
    text = _Stamps()
    layer = _CloudLayer()
    drawn = 0
    camera = None  # the latest frame, resized
    reward = 0.0
    detector = any("detections" in r.annotations for r in rec.records)
    for r in rec.records:
        reward += r.reward
        if r.image is not None:
            camera = Image.fromarray(r.image).resize((_CAMERA_W, _CAMERA_H), Image.BILINEAR)
        n = int(np.searchsorted(times, r.time_s, side="right"))
        if n > drawn:
            layer.add(xyz[drawn:n], owner[drawn:n])
            drawn = n
        if r.step % every:
            continue
        pitch = float(r.encoder_rad[-1])
        people = [(float(p.position_m[0]), float(p.position_m[1]), p.height_m) for p in r.people]
        side = side_view(np.zeros((0, 3)), np.zeros(0, dtype=np.int64), f.pivot_height_m, pitch, people,
                         f.range_max_m)
        side[layer.mask] = layer.colour[layer.mask]
        c, s_ = math.cos(pitch), math.sin(pitch)  # the scan plane over the points
        _line(side, 0.0, f.pivot_height_m, f.range_max_m * c, f.pivot_height_m + f.range_max_m * s_,
              (30, 140, 60), 800)
        canvas = Image.new("RGB", (FRAME_W, FRAME_H), (255, 255, 255))
        canvas.paste(Image.fromarray(side), (0, 0))
        text(canvas, (8, 6), title, 15, (20, 20, 20))
        text(canvas, (8, SIDE_H - 18), "side view: x forward 0-20 m, z up; people red, static blue, ground brown",
             12, (90, 90, 90))
        draw = ImageDraw.Draw(canvas)
        x0 = SIDE_W + 4
        if camera is None:
            draw.rectangle([x0, 0, x0 + _CAMERA_W - 1, _CAMERA_H - 1], fill=(40, 40, 40))
            text(canvas, (x0 + 12, 12), "camera off", 15, (220, 220, 220))
        else:
            canvas.paste(camera, (x0, 0))
            sx, sy = _CAMERA_W / f.image_size_px[0], _CAMERA_H / f.image_size_px[1]
            if detector:
                boxes = [(b[:4], f"person {b[4]:.2f}") for b in np.asarray(r.annotations.get("detections", []))
                         .reshape(-1, 5)]
                label, colour = "head camera: the detector's boxes", _DETECTION
            else:
                boxes = [(p.bbox_px, f"truth {k}") for k, p in enumerate(r.people) if p.bbox_px is not None]
                label, colour = "head camera: GROUND-TRUTH boxes (the policy has no detector)", _TRUTH
            for (x1, y1, x2, y2), name in boxes:
                rect = [x0 + x1 * sx, y1 * sy, x0 + x2 * sx, y2 * sy]
                draw.rectangle(rect, outline=colour, width=2)
                text(canvas, (rect[0] + 2, max(rect[1] - 14, 0)), name, 12, colour)
            draw.rectangle([x0, _CAMERA_H - 18, x0 + _CAMERA_W - 1, _CAMERA_H - 1], fill=(0, 0, 0))
            text(canvas, (x0 + 6, _CAMERA_H - 16), label, 12, colour)
        s = r.scores
        line1 = (f"t {r.time_s:5.2f} s   pitch {math.degrees(pitch):6.1f} deg   sweeps {_fmt(s.get('sweeps'), '.0f')}"
                 f"   points {n}   reward {reward:.2f}   scan quality Q {_fmt(s.get('scan_quality'), '.1f')} pts/m^2")
        line2 = (f"TAP {_fmt(s.get('tap'), '.2f')}   integrity {_fmt(s.get('integrity'), '.2f')}   "
                 f"usable frames {_fmt(s.get('usable_frames_per_s'), '.2f')}/s   "
                 f"density {_fmt(s.get('density'), '.0f')} pts/m^2   "
                 f"deformation {_fmt(s.get('deformation'), '.0f', 1000.0)} mm   useful {_fmt(s.get('useful_ratio'), '.3f')}")
        text(canvas, (8, _BAR_Y), line1, 15, (20, 20, 20))
        text(canvas, (8, _BAR_Y + 24), line2, 15, (20, 20, 20))
        text(canvas, (8, _BAR_Y + 50), "scores so far (info), per sweep of the measured pitch", 12, (110, 110, 110))
        if scale != 1.0:
            canvas = canvas.resize((int(FRAME_W * scale) // 2 * 2, int(FRAME_H * scale) // 2 * 2), Image.BILINEAR)
        yield np.asarray(canvas)


def write_video(rec: EpisodeRecorder, path: str | os.PathLike, title: str = "", fps: float | None = None) -> Path:
    """Write the recording as ``.mp4`` (H.264, every step) or ``.gif`` (half size, every other step).

    :returns: the path written (atomically: a temporary beside it, then renamed).
    """
    try:
        import imageio.v2 as imageio
    except ImportError as exc:  # pragma: no cover - the optional extra
        raise ImportError("videos need imageio and imageio-ffmpeg: pip install 'lidar-pitch[formats]'") from exc
    if not rec.records:
        raise ValueError("recording: no episode recorded (call reset() and step() first)")
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise ValueError(f"path: a video must end in .mp4 or .gif, got {path.name!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{suffix}")
    step_fps = 1.0 / rec.facts.dt_s
    if suffix == ".mp4":
        rate = fps or step_fps
        with imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=rate, codec="libx264", pixelformat="yuv420p",
                                quality=7, macro_block_size=16, ffmpeg_log_level="error") as writer:
            for frame in frames(rec, title):
                writer.append_data(frame)
    else:
        rate = fps or step_fps / 2
        with imageio.get_writer(tmp, format="GIF", mode="I", duration=1000.0 / rate, loop=0) as writer:
            for frame in frames(rec, title, every=2, scale=0.5):
                writer.append_data(frame)
    os.replace(tmp, path)
    return path


__all__ = ["FRAME_H", "FRAME_W", "frames", "write_video"]
