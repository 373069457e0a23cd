"""Figures shared by the studies (matplotlib, Agg backend, PNG)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

_OWNER_STYLE = {-2: ("ground", "#b59b6d", 0.5), -1: ("static", "#6f83a6", 0.8)}


def cloud_figure(xyz: np.ndarray, owner: np.ndarray, path: Path, title: str, max_points: int = 60000) -> Path:
    """Top view, side view and a close 3D look at the people's points of one episode's cloud."""
    rng = np.random.default_rng(0)
    if len(xyz) > max_points:
        keep = rng.choice(len(xyz), max_points, replace=False)
        xyz, owner = xyz[keep], owner[keep]
    fig = plt.figure(figsize=(15, 4.8))
    ax_top = fig.add_subplot(1, 3, 1)
    ax_side = fig.add_subplot(1, 3, 2)
    ax_3d = fig.add_subplot(1, 3, 3, projection="3d")
    for code, (label, colour, size) in _OWNER_STYLE.items():
        sel = owner == code
        ax_top.scatter(xyz[sel, 0], xyz[sel, 1], s=size, c=colour, label=label, linewidths=0)
        ax_side.scatter(xyz[sel, 0], xyz[sel, 2], s=size, c=colour, linewidths=0)
    people = owner >= 0
    if people.any():
        sc = ax_top.scatter(xyz[people, 0], xyz[people, 1], s=2, c=owner[people], cmap="autumn", label="people",
                            linewidths=0)
        ax_side.scatter(xyz[people, 0], xyz[people, 2], s=2, c=owner[people], cmap="autumn", linewidths=0)
        p = xyz[people]
        ax_3d.scatter(p[:, 0], p[:, 1], p[:, 2], s=1.5, c=p[:, 2], cmap="viridis", linewidths=0)
        del sc
    ax_top.scatter([0], [0], marker="^", c="k", s=40, label="scanner")
    ax_top.set(xlabel="x (m)", ylabel="y (m)", title="top view", xlim=(-2, 21), ylim=(-15, 15), aspect="equal")
    ax_side.set(xlabel="x (m)", ylabel="z (m)", title="side view", xlim=(-1, 21), ylim=(-0.5, 4))
    ax_3d.set(xlabel="x", ylabel="y", zlabel="z", title="people's points (assembled)")
    ax_top.legend(loc="upper left", fontsize=7, markerscale=4)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
