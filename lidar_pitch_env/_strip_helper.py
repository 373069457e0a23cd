"""Entry point of a camera strip helper process: ``python -m lidar_pitch_env._strip_helper FD``.

Started by :class:`lidar_pitch_env.camera_strips.StripRenderer` with one end of a socket pair as
file descriptor ``FD``; it serves frames until told to stop or the socket closes.
"""

import sys
from multiprocessing.connection import Connection

from lidar_pitch_env.camera_strips import _serve

if __name__ == "__main__":
    _serve(Connection(int(sys.argv[1])))
