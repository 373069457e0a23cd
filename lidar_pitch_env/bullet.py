"""The one place that imports PyBullet and connects its clients, without its C-level chatter.

PyBullet prints a banner (``pybullet build time: ...``) when it is imported and ``argv[0]=``
when a client connects, from C: past Python's ``sys.stdout``/``sys.stderr`` (and past pytest's
capture of them), over progress bars and logs. Here the process's stdout and stderr file
descriptors are pointed at temporary files around the import and each connect; what was written
there is read back and every line that is not that chatter is passed on to ``sys.stdout`` or
``sys.stderr``, so warnings that matter still show. ``import lidar_pitch_env`` imports this module first, so the first import of
``pybullet`` anywhere in the package is this one.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import tempfile
from collections.abc import Iterator

#: line prefixes PyBullet prints on import and connect that carry no information
NOISE_PREFIXES = ("pybullet build time:", "argv[0]=", "startThreads creating", "starting thread",
                  "started thread", "ExampleBrowserThreadFunc", "Version = ", "Vendor = ", "Renderer = ",
                  "b3Printf: Selected demo", "MotionThreadFunc", "numActiveThreads = ", "stopping threads",
                  "destroy semaphore", "semaphore destroyed", "Thread with taskId", "destroy main semaphore",
                  "main semaphore destroyed")

try:
    _libc = ctypes.CDLL(None)
except OSError:  # pragma: no cover - no C library to flush (not Linux/macOS)
    _libc = None


def _flush_c_stdout() -> None:
    if _libc is not None:
        with contextlib.suppress(Exception):
            _libc.fflush(None)


def is_noise(line: str) -> bool:
    """Whether a line of PyBullet's output is its banner or connect chatter."""
    return line.strip().startswith(NOISE_PREFIXES)


@contextlib.contextmanager
def _held(fd: int, stream) -> Iterator[None]:
    """Point file descriptor ``fd`` at a temporary file; then pass its non-noise lines to ``stream``."""
    try:
        stream.flush()
    except (AttributeError, ValueError):  # no or closed Python stream
        pass
    _flush_c_stdout()
    try:
        saved = os.dup(fd)
    except OSError:  # no such descriptor to redirect: nothing would be seen anyway
        yield
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), fd)
        try:
            yield
        finally:
            _flush_c_stdout()
            os.dup2(saved, fd)
            os.close(saved)
            tmp.seek(0)
            kept = [line for line in tmp.read().decode("utf-8", "replace").splitlines()
                    if line.strip() and not is_noise(line)]
            if kept:
                print("\n".join(kept), file=stream, flush=True)


@contextlib.contextmanager
def quiet_c_output() -> Iterator[None]:
    """Hold C-level writes to stdout and stderr (fds 1 and 2); pass on what is not PyBullet's chatter."""
    with _held(1, sys.stdout), _held(2, sys.stderr):
        yield


with quiet_c_output():
    import pybullet  # noqa: E402
    from pybullet_utils import bullet_client  # noqa: E402


def connect(gui: bool = False) -> bullet_client.BulletClient:
    """A new PyBullet client (DIRECT, or GUI with ``gui=True``), connected quietly."""
    with quiet_c_output():
        return bullet_client.BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)


__all__ = ["NOISE_PREFIXES", "connect", "is_noise", "pybullet", "quiet_c_output"]
