"""The comparison report as one self-contained, interactive HTML page (``report.html``).

Beside ``report.md``: the same text and tables (rendered from the Markdown), the score figure
redrawn as interactive Plotly charts (each score per scenario and policy, 95 % CIs as error
bars), and per policy a 3D view of one episode's cloud coloured by firing time with the people's
true boxes at every second. plotly.js is inlined: the page needs no network (users open it
offline). Clouds are subsampled (all people's points up to a share, the rest at random) so the
page stays a few MB.

The comparison's workers call :func:`save_cloud_sample` for the episode whose cloud they draw;
``compare.run`` then calls :func:`write_html` with the report's Markdown and summary.
"""

from __future__ import annotations

import base64
import html
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

MAX_POINTS = 12000  # per cloud on the page
PEOPLE_SHARE = 0.5  # at most this share of those for people's points (the interesting few)
BOX_PERIOD_S = 1.0  # the people's true boxes every this many seconds
_IMAGE = re.compile(r"^!\[(?P<alt>[^\]]*)\]\((?P<src>[^)]+)\)\s*$")
# the 12 edges of a box, as corner indices (corner bit 0: x, 1: y, 2: z)
_EDGES = [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7)]


# --- the clouds (saved by the comparison's workers) ---------------------------------------------


def save_cloud_sample(env, path: str | Path, max_points: int = MAX_POINTS, seed: int = 0) -> Path:
    """Save a subsample of an env's episode cloud and its people's true boxes as ``.npz``.

    Keys: ``xyz`` (K, 3) float32, ``time_s`` (K,) float32, ``owner`` (K,) int8, ``box_times_s``
    (T,), ``boxes`` (P, T, 2, 3) float32: each person's axis-aligned body box (min, max corner)
    at those times (ground truth, for the picture only), and ``points_total``.
    """
    base = env.unwrapped
    cloud = base.cloud
    n = len(cloud)
    rng = np.random.default_rng(seed)
    owner = cloud.owner if n else np.zeros(0, dtype=np.int64)
    people = np.flatnonzero(owner >= 0)
    others = np.flatnonzero(owner < 0)
    k_people = min(len(people), int(max_points * PEOPLE_SHARE))
    k_others = min(len(others), max_points - k_people)
    keep = np.sort(np.concatenate([rng.choice(people, k_people, replace=False),
                                   rng.choice(others, k_others, replace=False)])).astype(np.int64)
    end = float(base.time_s)
    times = np.arange(0.0, end + 1e-9, BOX_PERIOD_S)
    boxes = np.zeros((len(base.world.people), len(times), 2, 3), dtype=np.float32)
    for p, person in enumerate(base.world.people):
        for j, t in enumerate(times.tolist()):
            lo, hi = person.pose(t).aabb
            boxes[p, j, 0], boxes[p, j, 1] = lo, hi
    path = Path(path)
    np.savez_compressed(path, xyz=(cloud.xyz[keep] if n else np.zeros((0, 3))).astype(np.float32),
                        time_s=(cloud.time_s[keep] if n else np.zeros(0)).astype(np.float32),
                        owner=owner[keep].astype(np.int8), box_times_s=times, boxes=boxes, points_total=n)
    return path


def load_cloud_sample(path: str | Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


# --- the figures ---------------------------------------------------------------------------------


def _plotly():
    try:
        import plotly.graph_objects as go
        from plotly.offline import get_plotlyjs
    except ImportError as exc:  # pragma: no cover - the optional extra
        raise ImportError("the HTML report needs plotly: pip install 'lidar-pitch[formats]'") from exc
    return go, get_plotlyjs


def _finite(x) -> float | None:
    return float(x) if x is not None and math.isfinite(float(x)) else None


def score_figures(summary: Mapping[str, Any], policies: Sequence[str], scenarios: Sequence[str],
                  labels: Mapping[str, str] | None = None) -> list[tuple[str, Any]]:
    """One grouped bar chart per score in the summary: x scenarios, a bar per policy, 95 % CI bars."""
    go, _ = _plotly()
    labels = dict(labels or {})
    scores = summary["scores"]
    keys = list(next(iter(scores[scenarios[0]].values())).keys()) if scenarios and scores.get(scenarios[0]) else []
    figures = []
    for key in keys:
        fig = go.Figure()
        for p in policies:
            stats = [scores[sc][p][key] for sc in scenarios]
            mean = [_finite(s.get("mean")) for s in stats]
            plus = [None if m is None or _finite(s.get("ci95_high")) is None else _finite(s["ci95_high"]) - m
                    for m, s in zip(mean, stats)]
            minus = [None if m is None or _finite(s.get("ci95_low")) is None else m - _finite(s["ci95_low"])
                     for m, s in zip(mean, stats)]
            fig.add_trace(go.Bar(name=p, x=list(scenarios), y=mean,
                                 error_y=dict(type="data", array=plus, arrayminus=minus, visible=True),
                                 hovertemplate=f"{p}<br>%{{x}}: %{{y:.4g}}<extra></extra>"))
        title = labels.get(key, key)
        fig.update_layout(barmode="group", title=title, height=380, margin=dict(l=50, r=20, t=50, b=40),
                          template="plotly_white", legend=dict(orientation="h", y=-0.15))
        figures.append((key, fig))
    return figures


def cloud_figure(sample: Mapping[str, np.ndarray], title: str):
    """A 3D scatter of a cloud sample coloured by firing time, with the people's true boxes as wireframes."""
    go, _ = _plotly()
    xyz, t = sample["xyz"], sample["time_s"]
    tmax = float(max(t.max() if len(t) else 0.0, sample["box_times_s"].max() if len(sample["box_times_s"]) else 0.0,
                     1e-3))
    fig = go.Figure()
    fig.add_trace(go.Scatter3d(
        x=xyz[:, 0], y=xyz[:, 1], z=xyz[:, 2], mode="markers", name="returns",
        marker=dict(size=1.6, color=t, colorscale="Viridis", cmin=0.0, cmax=tmax,
                    colorbar=dict(title="time (s)", thickness=14)),
        hovertemplate="x %{x:.2f} y %{y:.2f} z %{z:.2f}<br>t %{marker.color:.3f} s<extra></extra>"))
    from plotly.colors import sample_colorscale

    boxes, times = sample["boxes"], sample["box_times_s"]
    for p in range(boxes.shape[0]):
        for j, tb in enumerate(times.tolist()):  # a trace a box: one colour each (the legend needs one)
            lo, hi = boxes[p, j]
            corner = [[float((hi if b >> axis & 1 else lo)[axis]) for axis in range(3)] for b in range(8)]
            xs, ys, zs = [], [], []
            for a, b in _EDGES:
                for axis, out in enumerate((xs, ys, zs)):
                    out += [corner[a][axis], corner[b][axis], None]
            fig.add_trace(go.Scatter3d(x=xs, y=ys, z=zs, mode="lines", connectgaps=False,
                                       name=f"person {p}: true box every {BOX_PERIOD_S:g} s",
                                       legendgroup=f"person {p}", showlegend=j == 0, hoverinfo="skip",
                                       line=dict(width=3, color=sample_colorscale("Viridis", [tb / tmax])[0])))
    fig.update_layout(title=title, height=620, margin=dict(l=0, r=0, t=40, b=0), template="plotly_white",
                      legend=dict(orientation="h", y=0.02),
                      scene=dict(aspectmode="data", xaxis_title="x (m)", yaxis_title="y (m)", zaxis_title="z (m)",
                                 camera=dict(eye=dict(x=-1.1, y=-1.3, z=0.7))))
    return fig


# --- the page -------------------------------------------------------------------------------------


_CSS = """
body { font-family: system-ui, -apple-system, 'Segoe UI', sans-serif; max-width: 1200px; margin: 2em auto;
       padding: 0 1em; color: #222; line-height: 1.45; }
table { border-collapse: collapse; margin: 0.6em 0 1.2em; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: left; }
th { background: #f3f3f3; }
code { background: #f4f4f4; padding: 0 3px; }
img { max-width: 100%; }
.plot { width: 100%; }
.note { color: #666; font-size: 0.9em; }
"""


def _div(fig, div_id: str) -> str:
    return fig.to_html(full_html=False, include_plotlyjs=False, div_id=div_id,
                       config={"responsive": True, "displaylogo": False})


def _data_uri(path: Path) -> str | None:
    if not path.is_file():
        return None
    kind = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".svg": "image/svg+xml"}.get(
        path.suffix.lower(), "application/octet-stream")
    return f"data:{kind};base64,{base64.b64encode(path.read_bytes()).decode('ascii')}"


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


def write_html(path: str | Path, markdown_text: str, summary: Mapping[str, Any], policies: Sequence[str],
               scenarios: Sequence[str], clouds: Mapping[str, str | Path] | None = None,
               labels: Mapping[str, str] | None = None, title: str = "lidar-pitch comparison") -> Path:
    """Write ``report.html``: the Markdown report with its figures made interactive.

    :param markdown_text: the report (``report.md``); its images are replaced: ``![scores](...)``
        by the score charts, ``![policy](clouds/....png)`` by that policy's 3D cloud (when its
        sample is in ``clouds``); any other image is embedded as a data URI.
    :param summary: ``compare.summarise``'s result (``summary["scores"][scenario][policy][key]``
        holds ``mean``, ``ci95_low``, ``ci95_high``).
    :param clouds: policy -> a :func:`save_cloud_sample` file.
    :returns: the path written.
    """
    import markdown

    _, get_plotlyjs = _plotly()
    path = Path(path)
    base = path.parent
    clouds = {p: Path(c) for p, c in (clouds or {}).items() if Path(c).is_file()}
    blocks: dict[str, str] = {}
    lines = []
    scores_drawn = False
    for line in markdown_text.splitlines():
        m = _IMAGE.match(line.strip())
        if not m:
            lines.append(line)
            continue
        alt, src = m.group("alt"), m.group("src")
        key = f"BLOCK{len(blocks)}"
        if alt == "scores" and not scores_drawn:
            parts = [f'<div class="plot">{_div(fig, f"score-{_slug(k)}")}</div>'
                     for k, fig in score_figures(summary, policies, scenarios, labels)]
            blocks[key] = "\n".join(parts)
            scores_drawn = True
        elif src.startswith("clouds/") and alt in clouds:
            sample = load_cloud_sample(clouds[alt])
            shown, total = len(sample["xyz"]), int(sample["points_total"])
            fig = cloud_figure(sample, f"{alt}: {shown:,} of {total:,} returns, coloured by firing time")
            blocks[key] = f'<div class="plot" id="cloud-{_slug(alt)}">{_div(fig, f"cloud3d-{_slug(alt)}")}</div>'
        else:
            uri = _data_uri(base / src)
            blocks[key] = (f'<img alt="{html.escape(alt)}" src="{uri}">' if uri
                           else f'<p class="note">[{html.escape(alt)}: {html.escape(src)} not found]</p>')
        lines += ["", key, ""]
    body = markdown.markdown("\n".join(lines), extensions=["tables"], output_format="html")
    for key, block in blocks.items():
        body = body.replace(f"<p>{key}</p>", block)
    page = (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n<title>{html.escape(title)}</title>\n'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">\n<style>{_CSS}</style>\n'
            f'<script type="text/javascript">{get_plotlyjs()}</script>\n</head>\n<body>\n{body}\n'
            '<p class="note">The interactive version of report.md (plotly.js inlined: it works offline).</p>\n'
            "</body>\n</html>\n")
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(path)
    return path


__all__ = ["cloud_figure", "load_cloud_sample", "save_cloud_sample", "score_figures", "write_html"]
