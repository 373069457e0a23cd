"""Optional compilation of the simulator's inner loops with numba.

:func:`jit` compiles a function with ``numba.njit(cache=True)`` when numba is installed and
``LIDAR_PITCH_NO_JIT`` is not set; otherwise it returns the function itself. Either way the
result has ``py_func``, the plain Python function: the reference the tests compare the compiled
code against (``fastmath`` stays off, so both do the same IEEE double arithmetic).
"""

from __future__ import annotations

import os

try:  # pragma: no cover - depends on the installation
    import numba
except ImportError:  # pragma: no cover
    numba = None

ENABLED = numba is not None and not os.environ.get("LIDAR_PITCH_NO_JIT")


def jit(fn):
    """``numba.njit(cache=True)(fn)`` if available, else ``fn``; ``.py_func`` is ``fn`` in both cases."""
    if ENABLED:
        return numba.njit(cache=True)(fn)
    fn.py_func = fn
    return fn
