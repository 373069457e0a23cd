"""The onboard controller of the pitching head (paper section 4.3, Eqs. 19-21).

- :mod:`.eso`: Han's ``fal`` and the extended state observer (Eqs. 19-20);
- :mod:`.observers`: the Kalman and finite-difference speed observers, same interface;
- :mod:`.pid`: the integral-separation speed PID (Eq. 21);
- :mod:`.trajectory`: the sweep's speed reference;
- :mod:`.config`: every gain and rate (:class:`ControlConfig`);
- :mod:`.learned`: the learned speed controller (numpy MLP) and its observation;
- :mod:`.onboard`: the MCU that runs them (:class:`OnboardController`).
"""

from lidar_pitch_device.control.config import ControlConfig
from lidar_pitch_device.control.eso import (
    ExtendedStateObserver,
    bandwidth_gains,
    check_eso_stable,
    eso_spectral_radius,
    fal,
)
from lidar_pitch_device.control.learned import (
    LearnedModel,
    LearnedSpeedController,
    MLPPolicy,
    ObservationSpec,
    TrackingObservation,
    load_model,
    save_model,
)
from lidar_pitch_device.control.observers import (
    FiniteDifferenceObserver,
    KalmanSpeedObserver,
    SpeedObserver,
)
from lidar_pitch_device.control.onboard import CONTROLLER_KINDS, OBSERVER_KINDS, OnboardController, make_observer
from lidar_pitch_device.control.pid import SpeedPID
from lidar_pitch_device.control.trajectory import SweepEvent, SweepTrajectory

__all__ = [
    "CONTROLLER_KINDS",
    "OBSERVER_KINDS",
    "ControlConfig",
    "ExtendedStateObserver",
    "FiniteDifferenceObserver",
    "KalmanSpeedObserver",
    "LearnedModel",
    "LearnedSpeedController",
    "MLPPolicy",
    "ObservationSpec",
    "OnboardController",
    "SpeedObserver",
    "SpeedPID",
    "SweepEvent",
    "SweepTrajectory",
    "TrackingObservation",
    "bandwidth_gains",
    "check_eso_stable",
    "eso_spectral_radius",
    "fal",
    "load_model",
    "make_observer",
    "save_model",
]
