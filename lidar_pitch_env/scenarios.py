"""Named scenarios: the paper's experiments (Tables 10-13) and a few more.

``paper-1ms``, ``paper-3ms`` and ``paper-5ms`` put one person in front of the scanner (within
the camera's view) walking away from it at that speed, radially or obliquely (heading within
60 deg of straight away), walking at 1 m/s and running at 3 and 5 m/s, as in Tables 10-12, where
the target leaves the detection range at different speeds; ``paper-random`` is Table 13's random
motion. Each seed draws the start, heading (within the stated spread), height and scenery.
``crowd`` fills the scene in front of the scanner with 20 people (:func:`crowd`): 16 walking
between random waypoints at 0.8-2 m/s, in random directions across the scene, and 4 standing.
"""

from __future__ import annotations

from lidar_pitch_env.config import PersonConfig, ScenarioConfig


def _leaving(speed_m_s: float, start_range_m: tuple[float, float]) -> PersonConfig:
    """Walking away, radially or obliquely, from a start inside the camera's view."""
    return PersonConfig(
        motion="line", speed_m_s=speed_m_s, heading_deg=0.0, heading_spread_deg=60.0,
        start_range_m=start_range_m, start_azimuth_deg=(-20.0, 20.0),
    )


def crowd(people: int = 20, standing: int | None = None, name: str = "crowd") -> ScenarioConfig:
    """``people`` people in the outdoor scene, 3-16 m in front (+/-60 deg): a fifth of them (or
    ``standing``) stand, facing any way; the others walk between random waypoints of that band
    at 0.8-2 m/s (``random`` motion, a new waypoint and speed every 4 s)."""
    if not isinstance(people, int) or people < 0:
        raise ValueError(f"people: must be a non-negative integer, got {people!r}")
    standing = people // 5 if standing is None else standing
    if not isinstance(standing, int) or not 0 <= standing <= people:
        raise ValueError(f"standing: must be an integer in [0, {people}], got {standing!r}")
    band = {"start_range_m": (3.0, 16.0), "start_azimuth_deg": (-60.0, 60.0)}
    walker = PersonConfig(motion="random", speed_m_s=2.0, segment_s=4.0, **band)
    still = PersonConfig(motion="static", speed_m_s=0.0, heading_deg=0.0, heading_spread_deg=180.0, **band)
    return ScenarioConfig(name, "outdoor", (walker,) * (people - standing) + (still,) * standing)


SCENARIOS: dict[str, ScenarioConfig] = {
    "paper-1ms": ScenarioConfig("paper-1ms", "outdoor", (_leaving(1.0, (3.0, 8.0)),)),
    "paper-3ms": ScenarioConfig("paper-3ms", "outdoor", (_leaving(3.0, (3.0, 8.0)),)),
    "paper-5ms": ScenarioConfig("paper-5ms", "outdoor", (_leaving(5.0, (3.0, 8.0)),)),
    "paper-random": ScenarioConfig(
        "paper-random", "outdoor",
        (PersonConfig(motion="random", speed_m_s=3.0, segment_s=3.0, start_range_m=(4.0, 10.0)),),
    ),
    "static": ScenarioConfig("static", "outdoor", (PersonConfig(motion="static", speed_m_s=0.0, start_range_m=(3.0, 12.0)),)),
    "stop-and-go": ScenarioConfig(
        "stop-and-go", "outdoor", (PersonConfig(motion="stop_and_go", speed_m_s=1.5, heading_spread_deg=40.0),)
    ),
    "multi-target": ScenarioConfig(
        "multi-target", "outdoor",
        (
            _leaving(1.0, (3.0, 8.0)),
            _leaving(3.0, (4.0, 10.0)),
            PersonConfig(motion="static", speed_m_s=0.0, start_range_m=(3.0, 12.0), start_azimuth_deg=(-45.0, 45.0)),
        ),
    ),
    "lab": ScenarioConfig(
        "lab", "lab",
        (PersonConfig(motion="random", speed_m_s=1.5, segment_s=2.0, start_range_m=(3.0, 6.0), start_azimuth_deg=(-20.0, 20.0)),),
    ),
    "empty": ScenarioConfig("empty", "outdoor", ()),
    "crowd": crowd(20),
}


def scenario_names() -> list[str]:
    """The valid scenario names."""
    return sorted(SCENARIOS)


def get_scenario(name: str) -> ScenarioConfig:
    """The named scenario; an unknown name raises ``ValueError`` listing the valid ones."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ValueError(f"scenario: unknown scenario {name!r}; valid: {', '.join(scenario_names())}") from None
