"""People for the scanner to see: motion-captured gait on a solid body, kinematic in PyBullet.

* :mod:`.skeleton`: the DeepMimic humanoid's joints (life size, Z-up) and forward kinematics.
* :mod:`.clips`: the walk and run clips made into closed, drift-free gait loops.
* :mod:`.body`: the solid segments (torso without gaps, limbs as capsules) and colours.
* :mod:`.poses`: cached tables of segment frames per gait phase; blends.
* :mod:`.motion`: motion patterns (line, random, stop-and-go, static) as a path over time.
* :mod:`.person`: :class:`Person` and :class:`PersonPose`, the API the environment uses.

>>> import numpy as np
>>> from lidar_pitch_env.config import PersonConfig
>>> person = Person(PersonConfig(motion="line", speed_m_s=1.2, start_xy_m=(5.0, -2.0), height_m=1.8),
...                 np.random.default_rng(0))
>>> pose = person.pose(1.0)
>>> [round(float(c), 2) for c in pose.velocity]
[0.0, 1.2, 0.0]
"""

from __future__ import annotations

from lidar_pitch_env.config import PersonConfig
from lidar_pitch_env.people.body import SEGMENT, SEGMENT_NAMES
from lidar_pitch_env.people.person import KEYPOINT_NAMES, Person, PersonPose

__all__ = ["KEYPOINT_NAMES", "SEGMENT", "SEGMENT_NAMES", "Person", "PersonPose", "make_people"]


def make_people(configs: tuple[PersonConfig, ...], rng) -> list[Person]:
    """One :class:`Person` per config, each drawing from its own child of ``rng``.

    :param configs: the scenario's people.
    :param rng: a ``numpy.random.Generator``; person ``k`` draws from ``rng.spawn(n)[k]``, so
        adding a person leaves the others unchanged.
    """
    return [Person(cfg, child) for cfg, child in zip(configs, rng.spawn(len(configs)), strict=True)]
