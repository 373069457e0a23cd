"""The camera's frame rendered in column strips by helper processes (``EnvConfig.render_workers``).

TinyRenderer, PyBullet's CPU renderer, costs about a fixed 2-3 ms a frame plus a few hundred
nanoseconds for each pixel a surface covers, and it holds the GIL, so threads cannot share the
work. Here a frame of ``W`` columns is cut into ``n`` strips: each helper process, holding a
mirror of the world (its own PyBullet client, built by the same calls), starts on its strip as
soon as the step's physics has fixed the head's pitch at the step's end; this process casts the
step's rays meanwhile and then renders the first, narrower strip (:func:`strip_columns`). A strip
is rendered at its own width through the camera's projection matrix followed by the map of the
strip's columns onto the whole viewport, ``x' = a x + b`` in normalised device coordinates. In
exact arithmetic every pixel is the whole frame's; in floating point a pixel on a triangle's edge
now and then falls on the other side (3 pixels in 26 frames of 76,800 in
``tests/test_camera_strips.py``, which bounds it, and boxes within a pixel), so a closed loop
that reads the image can part from the one-process episode, as with any renderer change.

The mirror: :class:`MirroredClient` stands in for the world's ``BulletClient`` and records every
call that creates, removes or colours a body (since the last ``resetSimulation``, the start of
each episode); each frame ships the calls a helper has not yet seen, then the poses of the
people's bodies at the frame's time. A helper replays the calls and checks that it got the same
body and shape ids, so a mirror that drifted is an error, not a wrong picture.

What it buys depends on free cores: ``python benchmarks/bench_env.py`` times the camera step
with 1 and 2 workers in one run (``docs/performance.md``). Off (1 worker) by default: an
evaluation already runs one episode per core.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import traceback
import weakref
from multiprocessing.connection import Connection

import numpy as np

from lidar_pitch_device._jit import jit
from lidar_pitch_env.bullet import connect
from lidar_pitch_env.bullet import pybullet as pb

#: the client calls that change what a frame shows or which ids later calls get; all others
#: (ray tests, queries, the physics settings) are passed on unrecorded
MIRRORED_CALLS = frozenset({
    "resetSimulation", "createCollisionShape", "createVisualShape", "createMultiBody", "removeBody",
    "changeVisualShape", "resetBasePositionAndOrientation", "loadURDF",
})
#: calls whose result (an id) the mirror must reproduce
_ID_CALLS = frozenset({"createCollisionShape", "createVisualShape", "createMultiBody", "loadURDF"})
_REPLY_TIMEOUT_S = 120.0


class MirroredClient:
    """A ``BulletClient`` that records its :data:`MIRRORED_CALLS` for mirrors (see module doc).

    Everything else is the wrapped client's own attribute (looked up once, then cached).
    ``log`` holds ``(name, args, kwargs, result)`` since the last ``resetSimulation`` (that call
    first); a call that raises is not recorded.
    """

    def __init__(self, client) -> None:
        self._inner = client
        self._client = client._client  # the raw client id, for callers that use pybullet directly
        self.log: list[tuple] = []
        self.generation = 0  # resetSimulation calls so far

    def __getattr__(self, name: str):
        attr = getattr(self._inner, name)
        if name not in MIRRORED_CALLS:
            if callable(attr):
                self.__dict__[name] = attr  # next time found without __getattr__
            return attr
        log = self.log

        def recorded(*args, **kwargs):
            result = attr(*args, **kwargs)
            if name == "resetSimulation":
                log.clear()
                self.generation += 1
            log.append((name, args, kwargs, result))
            return result

        self.__dict__[name] = recorded
        return recorded


#: the first strip, this process's, is ``1 / (strips + FIRST_STRIP_LAG)`` of the width: it is
#: rendered after the step's rays are cast, while the helpers start on theirs before
FIRST_STRIP_LAG = 0.2


def strip_columns(width: int, strips: int) -> list[tuple[int, int]]:
    """The ``[c0, c1)`` column range of each of ``strips`` strips of ``width``: the first
    ``width / (strips + FIRST_STRIP_LAG)`` wide, the others sharing the rest equally. Fixed for
    a width and count, so a seeded episode's frames do not depend on the machine's timing."""
    if not 1 <= strips <= width:
        raise ValueError(f"strips: must lie in 1..{width} (the image width), got {strips}")
    if strips == 1:
        return [(0, width)]
    first = max(1, min(width - strips + 1, round(width / (strips + FIRST_STRIP_LAG))))
    rest = width - first
    edges = [0] + [first + round(k * rest / (strips - 1)) for k in range(strips)]
    return list(zip(edges[:-1], edges[1:]))


def strip_projection(projection: list[float], width: int, c0: int, c1: int) -> list[float]:
    """PyBullet's (column-major) projection matrix of columns ``[c0, c1)`` of a ``width`` image.

    The strip's span of normalised x, ``[xl, xr]``, is mapped onto ``[-1, 1]``: clip x becomes
    ``a x_c + b w_c`` with ``a = 2 / (xr - xl)`` and ``b = -(xr + xl) / (xr - xl)``.
    """
    p = np.array(projection, dtype=float).reshape(4, 4).T  # row-major
    xl, xr = -1.0 + 2.0 * c0 / width, -1.0 + 2.0 * c1 / width
    a, b = 2.0 / (xr - xl), -(xr + xl) / (xr - xl)
    p[0] = a * p[0] + b * p[3]
    return p.T.ravel().tolist()


@jit
def _ground_into(rgb, seg, rgba, depth, covered, ground_depth, colour, ground_id):  # pragma: no cover - compiled
    """``rgb`` and ``seg`` from the renderer's ``rgba`` and ``seg`` (in place for ``seg``), with
    the ground drawn in where a covered row shows nothing (``seg < 0``) or something deeper."""
    height, width = seg.shape
    for i in range(height):
        row_ground = covered[i]
        dg = ground_depth[i]
        for j in range(width):
            if row_ground and (seg[i, j] < 0 or depth[i, j] > dg):
                rgb[i, j, 0] = colour[0]
                rgb[i, j, 1] = colour[1]
                rgb[i, j, 2] = colour[2]
                seg[i, j] = ground_id
            else:
                rgb[i, j, 0] = rgba[i, j, 0]
                rgb[i, j, 1] = rgba[i, j, 1]
                rgb[i, j, 2] = rgba[i, j, 2]


def render_strip(client, width: int, height: int, view, projection, lighting: dict, c0: int, c1: int,
                 ground: tuple | None = None):
    """RGB ``(height, c1 - c0, 3)`` uint8 and segmentation mask ``(height, c1 - c0)`` int32 of
    columns ``[c0, c1)`` of the frame (all of it for ``c0, c1 = 0, width``).

    ``ground``: ``(body id, colour, rows covered, depth per row)`` of a ground hidden from the
    renderer, drawn back here (:meth:`~lidar_pitch_env.camera.HeadCamera.ground_frame`)."""
    proj = projection if (c0, c1) == (0, width) else strip_projection(projection, width, c0, c1)
    w = c1 - c0
    _, _, rgba, depth, seg = client.getCameraImage(w, height, view, proj, renderer=pb.ER_TINY_RENDERER, shadow=0,
                                                   **lighting)
    rgba = np.asarray(rgba, dtype=np.uint8).reshape(height, w, 4)
    seg = np.asarray(seg, dtype=np.int32).reshape(height, w)
    if ground is None:
        return np.ascontiguousarray(rgba[:, :, :3]), seg
    ground_id, colour, covered, ground_depth = ground
    if not seg.flags.writeable:
        seg = seg.copy()
    rgb = np.empty((height, w, 3), dtype=np.uint8)
    _ground_into(rgb, seg, rgba, np.asarray(depth, dtype=np.float32).reshape(height, w), covered, ground_depth,
                 colour, ground_id)
    return rgb, seg


def _replay(client, calls: list[tuple]) -> None:
    for name, args, kwargs, result in calls:
        got = getattr(client, name)(*args, **kwargs)
        if name in _ID_CALLS and got != result:
            raise RuntimeError(f"camera mirror drifted: {name} gave id {got}, the world's client {result}")


def _serve(conn) -> None:  # pragma: no cover - runs in the helper process (covered through its replies)
    """A helper's loop: replay, pose, render a strip, reply; until told to stop or the pipe closes."""
    client = connect()
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            break
        if msg is None:
            break
        try:
            calls, ids, positions, orientations, frame = msg
            _replay(client, calls)
            cid = client._client
            for body, pos, orn in zip(ids.tolist(), positions.tolist(), orientations.tolist()):
                pb.resetBasePositionAndOrientation(body, pos, orn, physicsClientId=cid)
            rgb, seg = render_strip(client, *frame)
            conn.send(("ok", rgb.tobytes(), seg.tobytes()))
        except Exception:  # the error travels to the world, which raises it
            conn.send(("error", traceback.format_exc(), b""))
    client.disconnect()


class StripRenderer:
    """Renders frames in ``strips`` column strips: the first here, the others in helper processes
    (started at the first frame; stopped by :meth:`close`, at garbage collection, or when this
    process goes away and their pipes close)."""

    def __init__(self, width: int, height: int, strips: int) -> None:
        self.width, self.height = width, height
        self.columns = strip_columns(width, strips)
        self._conns: list = []
        self._procs: list = []
        self._seen: list[tuple[int, int]] = []  # (generation, calls) of the log each helper has replayed
        self._pending = None  # (view, projection, lighting, ground) of a submitted frame not yet collected
        self._finalizer = None

    def _start(self) -> None:
        # a fresh interpreter running only the helper loop (python -m lidar_pitch_env._strip_helper):
        # no forked PyBullet, torch or numba state, and no re-import of the user's __main__
        for _ in self.columns[1:]:
            ours, theirs = socket.socketpair()
            proc = subprocess.Popen([sys.executable, "-m", "lidar_pitch_env._strip_helper", str(theirs.fileno())],
                                    pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL)
            theirs.close()
            self._conns.append(Connection(ours.detach()))
            self._procs.append(proc)
            self._seen.append((-1, 0))
        self._finalizer = weakref.finalize(self, _stop, list(self._conns), list(self._procs))

    def submit(self, client: MirroredClient, body_ids: np.ndarray, positions: np.ndarray, orientations: np.ndarray,
               view, projection, lighting: dict, ground: tuple | None = None) -> None:
        """Send a frame's strips to the helpers, which start rendering at once; :meth:`collect`
        renders this process's strip and returns the frame. ``client``'s world with ``body_ids``
        posed as given (the other bodies as in ``client``); ``ground`` as in :func:`render_strip`."""
        if self._pending is not None:  # a frame asked for and never collected: its replies are stale
            self._receive()
        if not self._procs:
            self._start()
        log, generation = client.log, client.generation
        for k, (conn, (c0, c1)) in enumerate(zip(self._conns, self.columns[1:])):
            seen_generation, seen = self._seen[k]
            if seen_generation != generation:  # a new episode: the whole log, from its reset
                seen = 0
            try:
                conn.send((log[seen:], body_ids, positions, orientations,
                           (self.width, self.height, view, projection, lighting, c0, c1, ground)))
            except OSError as exc:  # BrokenPipeError: it is gone
                self._pending = None
                raise self._gone(self._procs[k]) from exc
            self._seen[k] = (generation, len(log))
        self._pending = (view, projection, lighting, ground)

    def collect(self, client: MirroredClient) -> tuple[np.ndarray, np.ndarray]:
        """The frame of the last :meth:`submit`: RGB ``(H, W, 3)`` uint8 and segmentation ``(H, W)``.
        This process's strip is rendered now, from ``client`` as its bodies stand now."""
        if self._pending is None:
            raise RuntimeError("collect() without a submit()")
        view, projection, lighting, ground = self._pending
        c0, c1 = self.columns[0]
        rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        seg = np.empty((self.height, self.width), dtype=np.int32)
        try:
            rgb[:, c0:c1], seg[:, c0:c1] = render_strip(client, self.width, self.height, view, projection, lighting,
                                                        c0, c1, ground)
        finally:
            replies = self._receive()
        for (a, b), (c0, c1) in zip(replies, self.columns[1:]):
            w = c1 - c0
            rgb[:, c0:c1] = np.frombuffer(a, dtype=np.uint8).reshape(self.height, w, 3)
            seg[:, c0:c1] = np.frombuffer(b, dtype=np.int32).reshape(self.height, w)
        return rgb, seg

    def _receive(self) -> list[tuple[bytes, bytes]]:
        """Every helper's reply to the pending frame (raises on a failed or vanished helper)."""
        self._pending = None
        replies, error = [], None
        for conn, proc in zip(self._conns, self._procs):
            try:
                if not conn.poll(_REPLY_TIMEOUT_S):
                    raise RuntimeError(f"camera strip helper (pid {proc.pid}) gave no frame in {_REPLY_TIMEOUT_S:.0f} s")
                status, a, b = conn.recv()
                if status != "ok":
                    raise RuntimeError(f"camera strip helper failed:\n{a}")
                replies.append((a, b))
            except (EOFError, OSError) as exc:
                if error is None:
                    error = self._gone(proc)
                    error.__cause__ = exc
            except RuntimeError as exc:
                error = error or exc
        if error is not None:
            raise error
        return replies

    @staticmethod
    def _gone(proc) -> RuntimeError:
        return RuntimeError(f"camera strip helper (pid {proc.pid}) exited (code {proc.poll()})")

    @property
    def helpers_alive(self) -> int:
        """How many helper processes are running."""
        return sum(p.poll() is None for p in self._procs)

    def close(self) -> None:
        """Stop the helpers (safe to call twice)."""
        if self._finalizer is not None:
            self._finalizer()
        self._conns, self._procs, self._seen, self._pending = [], [], [], None


def _stop(conns: list, procs: list) -> None:
    for conn in conns:
        try:
            conn.send(None)
        except (OSError, ValueError):
            pass
    for proc in procs:
        try:
            proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5.0)
    for conn in conns:
        conn.close()
