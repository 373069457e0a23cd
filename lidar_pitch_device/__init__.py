"""The device model of the scanner: what a policy may know about the device it commands.

No PyBullet and no simulator state here. The simulator (:mod:`lidar_pitch_env`) builds on this
package, and so do the policies (:mod:`policies`); neither side imports the other.

- :mod:`.config`: the device's configuration dataclasses (lidar, motor, head, encoder, camera,
  sweep limits);
- :mod:`.validate`: the checks those dataclasses use, each raising ``ValueError`` naming the field;
- :mod:`.observation`: the observation codec (the env encodes, policies decode; one place);
- :mod:`.actions`: the ``sweep`` action's mapping, both ways;
- :mod:`.calibration`: the lidar's beam layout and firing times, the camera's intrinsics and the
  lidar-to-pixel matrix;
- :mod:`.control`: the onboard controller (ESO, integral-separation PID, sweep trajectory).
"""
