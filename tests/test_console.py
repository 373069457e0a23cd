"""A quiet console: no PyBullet banner or ``argv[0]=`` lines, while real warnings still show."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_NOISE = ("pybullet build time", "argv[0]=")

_SCRIPT = """
import os
import gymnasium as gym
import lidar_pitch_env
from lidar_pitch_env.bullet import quiet_c_output

for camera in (False, True):
    env = gym.make("LidarPitch-v0", camera=camera)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()
with quiet_c_output():  # what is not PyBullet's chatter passes through, to the stream it was for
    os.write(1, b"argv[0]=\\nkept on stdout\\n")
    os.write(2, b"a real warning on stderr\\n")
print("done")
"""


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=300)


def test_env_and_its_clients_print_no_banner():
    proc = _run(["-c", _SCRIPT], ROOT)
    assert proc.returncode == 0, proc.stderr
    for noise in _NOISE:
        assert noise not in proc.stdout and noise not in proc.stderr, (proc.stdout, proc.stderr)
    assert proc.stdout.splitlines() == ["kept on stdout", "done"]
    assert "a real warning on stderr" in proc.stderr


def test_evaluate_demo_prints_no_banner_and_writes_every_format(tmp_path):
    demo = [str(ROOT / "evaluate.py"), "demo", "--episode-seconds", "0.5", "--out", str(tmp_path / "demo")]
    proc = _run([*demo, "--bag", str(tmp_path / "ep.mcap"), "--video", str(tmp_path / "ep.gif"), "--las"], ROOT)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout + proc.stderr
    for noise in _NOISE:
        assert noise not in out, out
    for name in ("demo/scores.json", "demo/cloud.ply", "demo/cloud.las", "demo/cloud.png", "ep.mcap", "ep.gif"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert f"wrote {tmp_path / 'ep.mcap'}" in proc.stdout
    bad = _run([*demo, "--video", str(tmp_path / "ep.avi")], ROOT)  # bad input: one line, before the episode
    assert bad.returncode == 1 and bad.stderr.strip().splitlines() == [
        f"evaluate.py demo: error: --video: must end in .mp4 or .gif, got '{tmp_path / 'ep.avi'}'"]
