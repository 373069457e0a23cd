"""A Gymnasium ``AsyncVectorEnv`` worker that waits for its next command by polling, not sleeping.

Why: on the 2-vCPU KVM machines this project is measured on, a process that sleeps between steps
steps slower when it wakes: ``LidarPitch-v0``'s step, run in one process with a 1 ms
``time.sleep`` after each, took 1.4-1.7x as long as back to back (``python
benchmarks/bench_vector.py`` prints this "idle penalty"). Gymnasium's own worker blocks in
``pipe.recv()`` between steps, so every step of an async env pays it. :func:`spin_worker` runs
Gymnasium's worker unchanged except that it first polls its pipe (yielding the CPU between polls)
for up to ``spin_s`` seconds, then blocks as before: a driver that steps in a tight loop finds its
workers awake; one that stops (a policy update, ``close``) costs each worker at most ``spin_s`` of
CPU before it sleeps.

Use it where there are no more envs than cores::

    import gymnasium as gym
    import lidar_pitch_env
    from lidar_pitch_env.vector import spin_worker

    envs = gym.make_vec("LidarPitch-v0", num_envs=2, vectorization_mode="async",
                        vector_kwargs={"worker": spin_worker})

or ``spin_worker_for(0.001)`` for another budget. The episodes are the
ones the default worker gives (same commands, same order: tested). With more envs than cores a
polling worker competes with the ones still stepping; keep the default worker there.
"""

from __future__ import annotations

import functools
import os
import time
from multiprocessing.connection import Connection

from gymnasium.vector.async_vector_env import _async_worker

DEFAULT_SPIN_S = 0.005
"""How long a worker polls for its next command before it blocks (seconds)."""

_yield = getattr(os, "sched_yield", lambda: time.sleep(0))


class _PollingPipe:
    """A worker's end of the pipe whose ``recv`` polls for ``spin_s`` before it blocks; every
    other attribute is the pipe's own."""

    def __init__(self, pipe: Connection, spin_s: float) -> None:
        self._pipe = pipe
        self._spin_s = spin_s

    def recv(self):
        pipe = self._pipe
        if not pipe.poll(0):
            deadline = time.perf_counter() + self._spin_s
            while not pipe.poll(0) and time.perf_counter() < deadline:
                _yield()
        return pipe.recv()

    def __getattr__(self, name: str):
        return getattr(self._pipe, name)


def spin_worker(index, env_fn, pipe, parent_pipe, shared_memory, error_queue, autoreset_mode,
                semaphore, spin_s: float = DEFAULT_SPIN_S) -> None:
    """Gymnasium's ``_async_worker`` (same signature) on a pipe that polls for ``spin_s`` seconds
    before each blocking ``recv``. Pass as ``AsyncVectorEnv(..., worker=spin_worker)`` or
    ``make_vec(..., vector_kwargs={"worker": spin_worker})``."""
    return _async_worker(index, env_fn, _PollingPipe(pipe, float(spin_s)), parent_pipe,
                         shared_memory, error_queue, autoreset_mode, semaphore)


def spin_worker_for(spin_s: float) -> functools.partial:
    """:func:`spin_worker` with another polling budget (seconds; 0 is Gymnasium's worker), checked
    here rather than in the subprocess, where a bad value would only kill the worker."""
    if not (isinstance(spin_s, (int, float)) and spin_s >= 0 and spin_s < float("inf")):
        raise ValueError(f"spin_s must be a finite number of seconds >= 0, got {spin_s!r}")
    return functools.partial(spin_worker, spin_s=float(spin_s))
