"""Named scenarios: the paper's experiments (Tables 10-13) and a few more.

``paper-1ms``, ``paper-3ms`` and ``paper-5ms`` put one person in front of the scanner (within
the camera's view) walking away from it at that speed, radially or obliquely (heading within
60 deg of straight away), walking at 1 m/s and running at 3 and 5 m/s, as in Tables 10-12, where
the target leaves the detection range at different speeds; ``paper-random`` is Table 13's random
motion. Each seed draws the start, heading (within the stated spread), height and scenery.
"""

from __future__ import annotations

from lidar_pitch_env.config import PersonConfig, ScenarioConfig


def _leaving(speed_m_s: float, start_range_m: tuple[float, float]) -> PersonConfig:
    """Walking away, radially or obliquely, from a start inside the camera's view."""
    return PersonConfig(
        motion="line", speed_m_s=speed_m_s, heading_deg=0.0, heading_spread_deg=60.0,
        start_range_m=start_range_m, start_azimuth_deg=(-20.0, 20.0),
    )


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
