"""The assembled cloud: returns land on a static person near its true surface, and the PLY export."""

from __future__ import annotations

import numpy as np

from lidar_pitch_device.actions import encode_sweep
from lidar_pitch_env.cloud import read_ply
from lidar_pitch_env.config import EnvConfig, PersonConfig, ScenarioConfig


def test_points_land_on_a_static_person_and_cloud_saves(tmp_path, make_env):
    sc = ScenarioConfig("one", "empty", (PersonConfig(motion="static", speed_m_s=0.0, start_xy_m=(5.0, 0.0)),))
    e = make_env(scenario=sc, config=EnvConfig(episode_s=3.0))
    e.reset(seed=1)
    action = encode_sweep(-10.0, 20.0, 20.0, EnvConfig().sweep)
    info = {}
    for _ in range(60):
        _, _, _, _, info = e.step(action)
    cloud = e.unwrapped.cloud
    on_person = cloud.owner == 0
    assert on_person.sum() > 100
    # assembled points on the person lie near its true surface (noise, encoder, backlash)
    err = np.linalg.norm(cloud.xyz[on_person] - cloud.true_xyz[on_person], axis=1)
    assert np.median(err) < 0.05
    # every finished sweep caught the person; the tail (scored at truncation) may end before the
    # plane reaches it again, so the time-weighted TAP may fall short of 1 by the tail's share
    sweeps = e.unwrapped.scorer.sweeps
    assert len(sweeps) >= 2 and all(s.acquired[0] for s in sweeps[:-1])
    assert info["tap"] >= 1.0 - (sweeps[-1].end_s - sweeps[-1].start_s) / 3.0 - 1e-9
    path = e.unwrapped.save_cloud(tmp_path / "c.ply")
    ply = read_ply(path)
    assert len(ply) == len(cloud)
    assert np.allclose(ply["x"], cloud.xyz[:, 0], atol=1e-5)
    e.close()
