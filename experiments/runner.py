"""One runner for independent tasks (episodes), on a process pool or on Ray, with nothing lost on a crash.

Every study is a list of independent tasks: a plain, picklable *spec* (a policy name and its
options, a scenario, a seed, ...) and a module-level function that turns one spec into plain data
(a results row). The function builds its own env and policies, so each worker process holds its
own PyBullet clients and nothing is shared between tasks but their specs and results.

Backends (``--backend``):

* ``process`` (the default): a pool of ``--workers`` spawned processes on this machine
  (``--workers 1`` runs the tasks in this process); Ray is not imported.
* ``ray``: Ray tasks, each declaring its CPU need (``num_cpus``). ``--address`` unset starts a
  local Ray instance with ``--workers`` CPUs; ``--address auto`` or ``HOST:PORT`` joins a cluster
  started with ``ray start --head`` / ``ray start --address=...`` (docs/cluster.md). The nodes
  need the project at the same path (the workers import it from the driver's working directory
  and ``sys.path``).

A (spec, seed) gives the same result whatever runs it: results are returned in the order of the
specs, whichever worker finished first.

Nothing lost: with a ``log`` path every finished task is appended to an *episode log*, one JSON
line ``{"key": ..., "result": ...}`` per task, written with one ``write`` and ``fsync``-ed
before the next result is taken, so a crash loses at most the tasks still running and never
leaves a torn line in the middle of the file (a torn *last* line, from a kill during the write,
is ignored on reading and cut off before the next append). ``resume=True`` reads the log and
runs only the tasks whose key is not in it. A task that raises (or whose worker dies) is retried
once (``retries``); if it fails again it is recorded (key, seed, error) in the log and in
:attr:`RunOutcome.failures`, and every other task still runs: the caller ends non-zero with
:meth:`RunOutcome.check`. Floats are written as Python's ``json`` writes them (``NaN`` for an
undefined score), so a result read back from the log is the same value, bit for bit.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

BACKENDS = ("process", "ray")
LOG_SUFFIX = ".episodes.jsonl"
LOG_NAME = "episodes.jsonl"  # the log's name inside a finished report folder


# --- options --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunnerOptions:
    """Where and how the tasks run.

    :param backend: ``process`` or ``ray``.
    :param address: Ray only: ``None`` starts a local instance, ``auto`` or ``HOST:PORT`` joins a cluster.
    :param workers: ``process``: worker processes (1: in this process); ``ray`` with a local
        instance: the CPUs it is given (on a cluster, the cluster's CPUs decide).
    :param retries: how many times a failed task is run again before it is reported.
    :param progress: a tqdm bar over the finished tasks.
    :param desc: the bar's label.
    """

    backend: str = "process"
    address: str | None = None
    workers: int = 2
    retries: int = 1
    progress: bool = True
    desc: str = "episodes"

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ValueError(f"backend: must be one of {', '.join(BACKENDS)}, got {self.backend!r}")
        if self.address is not None and self.backend != "ray":
            raise ValueError("address: only with --backend ray")
        if not (isinstance(self.workers, int) and self.workers >= 1):
            raise ValueError(f"workers: must be an integer >= 1, got {self.workers!r}")
        if not (isinstance(self.retries, int) and self.retries >= 0):
            raise ValueError(f"retries: must be an integer >= 0, got {self.retries!r}")


def add_arguments(parser: argparse.ArgumentParser, resume: bool = True) -> None:
    """``--backend``, ``--address`` (and ``--resume``) for a command that runs tasks."""
    parser.add_argument("--backend", choices=BACKENDS, default="process",
                        help="where the episodes run: a process pool here (default) or Ray (pip install -e '.[ray]')")
    parser.add_argument("--address", default=None,
                        help="Ray only: 'auto' or HOST:PORT joins a running cluster (default: start a local instance "
                             "with --workers CPUs)")
    if resume:
        parser.add_argument("--resume", action="store_true",
                            help="go on from the episode log of an interrupted run (OUT.episodes.jsonl): only the "
                                 "episodes not in it run")


def options_from_args(args: argparse.Namespace, desc: str = "episodes", workers: int | None = None) -> RunnerOptions:
    """:class:`RunnerOptions` from parsed ``--backend``/``--address``/``--workers`` (clear errors on bad ones)."""
    return RunnerOptions(backend=getattr(args, "backend", "process"), address=getattr(args, "address", None),
                         workers=int(workers if workers is not None else getattr(args, "workers", 2)), desc=desc)


# --- the episode log ------------------------------------------------------------------------------


def _default(obj: Any) -> Any:
    """JSON for numpy scalars and arrays (anything with ``item``/``tolist``)."""
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if hasattr(obj, "item"):
        return obj.item()
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


class EpisodeLog:
    """An append-only JSON-lines log of finished tasks (module docstring).

    :param path: the log file (made on the first append; its folder too).
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._fd: int | None = None

    def read(self) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
        """``({key: result}, {key: failure record})`` of the log; the last entry of a key wins.

        A torn last line (no newline, or not JSON) is ignored; a bad line elsewhere raises ``ValueError``.
        """
        done: dict[str, Any] = {}
        failed: dict[str, dict[str, Any]] = {}
        if not self.path.is_file():
            return done, failed
        lines = self.path.read_bytes().split(b"\n")
        for i, raw in enumerate(lines):
            last = i == len(lines) - 1  # after the final newline: empty, or a torn line
            if not raw.strip():
                continue
            try:
                item = json.loads(raw)
            except ValueError:
                if last:
                    continue
                raise ValueError(f"{self.path}: line {i + 1} is not JSON (the log is damaged)") from None
            if last:
                continue  # complete JSON but no newline: the write was cut after it; run it again
            if "result" in item:
                done[item["key"]] = item["result"]
                failed.pop(item["key"], None)
            elif "error" in item:
                failed[item["key"]] = item
                done.pop(item["key"], None)
        return done, failed

    def _open(self) -> int:
        if self._fd is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if self.path.is_file():  # cut a torn last line, so the next line starts on its own
                data = self.path.read_bytes()
                keep = data.rfind(b"\n") + 1
                if keep != len(data):
                    with self.path.open("r+b") as fh:
                        fh.truncate(keep)
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        return self._fd

    def append(self, item: dict[str, Any]) -> None:
        """Write one line with a single ``write`` and ``fsync`` it."""
        line = (json.dumps(item, default=_default) + "\n").encode()
        fd = self._open()
        view = memoryview(line)
        while view:  # one write for any line a pipe or disk takes whole; the loop only for a short write
            n = os.write(fd, view)
            view = view[n:]
        os.fsync(fd)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def log_path(out: str | os.PathLike) -> Path:
    """Where the episode log of a run writing the folder ``out`` lives while it runs: beside ``out``."""
    out = Path(out).resolve()
    return out.with_name(out.name + LOG_SUFFIX)


def prepare_log(out: str | os.PathLike, resume: bool) -> Path:
    """The log path of a run writing ``out``, made ready for a fresh run or a resumed one.

    Resuming: the log of the interrupted run beside ``out``, or else the one a finished run left in
    ``out/episodes.jsonl`` (every episode done: the report is rebuilt from it). A fresh run moves
    an old log beside ``out`` to ``*.old`` (never silently appended to).
    """
    path = log_path(out)
    finished = Path(out) / LOG_NAME
    if resume:
        if not path.is_file() and finished.is_file():
            shutil.copyfile(finished, path)
        if not path.is_file():
            print(f"resume: no episode log at {path}: running every episode", file=sys.stderr)
    elif path.is_file():
        old = path.with_name(path.name + ".old")
        path.replace(old)
        print(f"an earlier run's episode log was moved to {old} (pass --resume to go on from a log)", file=sys.stderr)
    return path


def finish_log(path: Path, folder: Path) -> None:
    """Move the log into the (temporary) report folder as ``episodes.jsonl``: the run is complete."""
    if path.is_file():
        shutil.move(str(path), str(folder / LOG_NAME))


# --- running --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Failure:
    """A task that failed on every try."""

    key: str
    seed: int | None
    error: str


@dataclass
class RunOutcome:
    """What :func:`run_tasks` returns: results in the specs' order (``None`` where failed)."""

    results: list[Any]
    failures: list[Failure] = field(default_factory=list)
    resumed: int = 0
    log: Path | None = None

    def ok(self) -> list[Any]:
        """The results of the tasks that succeeded, in the specs' order."""
        return [r for r in self.results if r is not None]

    def check(self, what: str = "tasks") -> None:
        """``SystemExit`` (non-zero) naming every failed task's key, seed and error, if any failed."""
        if self.failures:
            kept = (f"the others are kept in the episode log {self.log}, and --resume runs only the failed ones"
                    if self.log is not None else "the others finished")
            lines = [f"{len(self.failures)} of {len(self.results)} {what} failed on every try; {kept}:"]
            lines += [f"  {f.key} (seed {f.seed}): {f.error.strip().splitlines()[-1] if f.error.strip() else '?'}"
                      for f in self.failures]
            raise SystemExit("\n".join(lines))


def default_key(spec: Any) -> str:
    """A spec's key in the log: its fields as JSON (a dataclass, a dict or a tuple)."""
    from dataclasses import asdict, is_dataclass

    body = asdict(spec) if is_dataclass(spec) else spec
    return json.dumps(body, sort_keys=True, default=_default)


def _seed_of(spec: Any) -> int | None:
    seed = spec.get("seed") if isinstance(spec, dict) else getattr(spec, "seed", None)
    return int(seed) if isinstance(seed, (int,)) or hasattr(seed, "__index__") else None


def _init_worker() -> None:
    """One math thread per worker: the workers already fill the cores."""
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["MKL_NUM_THREADS"] = "1"
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _call(fn: Callable[[Any], Any], spec: Any) -> tuple[bool, Any]:
    """``(True, fn(spec))`` or ``(False, the error and its traceback)``: an error comes back as data."""
    try:
        return True, fn(spec)
    except Exception as err:  # noqa: BLE001  (reported with its traceback, retried by the caller)
        return False, f"{type(err).__name__}: {err}\n{traceback.format_exc(limit=8)}"


def _worker_call(fn: Callable[[Any], Any], spec: Any) -> tuple[bool, Any]:
    """:func:`_call` in a worker process: one torch thread (the workers fill the cores)."""
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    return _call(fn, spec)


class _Inline:
    """Tasks run one after the other in this process (``process`` backend, one worker)."""

    def __init__(self, fn: Callable[[Any], Any]) -> None:
        self.fn = fn
        self._ready: deque = deque()

    def submit(self, index: int, spec: Any, cpus: float) -> None:
        self._ready.append((index, spec))

    def wait(self) -> list[tuple[int, bool, Any]]:
        index, spec = self._ready.popleft()
        return [(index, *_call(self.fn, spec))]

    def close(self, abort: bool = False) -> None:
        pass


class _Pool:
    """A pool of spawned processes (``concurrent.futures``: a dead worker fails its tasks, it does not hang)."""

    def __init__(self, fn: Callable[[Any], Any], workers: int) -> None:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        self.fn, self.workers = fn, workers
        self._make = lambda: ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_init_worker)
        self._pool = self._make()
        self._futures: dict[Any, int] = {}

    def submit(self, index: int, spec: Any, cpus: float) -> None:
        from concurrent.futures.process import BrokenProcessPool

        try:
            future = self._pool.submit(_worker_call, self.fn, spec)
        except BrokenProcessPool:  # a worker died earlier: a new pool for what is left
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._make()
            future = self._pool.submit(_worker_call, self.fn, spec)
        self._futures[future] = index

    def wait(self) -> list[tuple[int, bool, Any]]:
        from concurrent.futures import FIRST_COMPLETED
        from concurrent.futures import wait as wait_futures

        done, _ = wait_futures(list(self._futures), return_when=FIRST_COMPLETED)
        out = []
        for future in done:
            index = self._futures.pop(future)
            try:
                out.append((index, *future.result()))
            except Exception as err:  # noqa: BLE001  (the worker died: BrokenProcessPool)
                out.append((index, False, f"{type(err).__name__}: {err}"))
        return out

    def close(self, abort: bool = False) -> None:
        """Stop the pool; ``abort`` (an error or Ctrl-C here): without waiting for the running tasks."""
        if abort:
            for proc in list(getattr(self._pool, "_processes", {}).values()):
                proc.terminate()
        self._pool.shutdown(wait=not abort, cancel_futures=True)


class _Ray:
    """Ray tasks, each with its CPU need; a local instance is started (and stopped) when none is connected."""

    def __init__(self, fn: Callable[[Any], Any], options: RunnerOptions) -> None:
        ray = import_ray()
        self.ray, self.fn = ray, fn
        self._owned = connect(options.address, options.workers)
        self._remote = ray.remote(_worker_call)
        self._refs: dict[Any, int] = {}

    def submit(self, index: int, spec: Any, cpus: float) -> None:
        ref = self._remote.options(num_cpus=cpus, max_retries=0).remote(self.fn, spec)
        self._refs[ref] = index

    def wait(self) -> list[tuple[int, bool, Any]]:
        ready, _ = self.ray.wait(list(self._refs), num_returns=1)
        out = []
        for ref in ready:
            index = self._refs.pop(ref)
            try:
                out.append((index, *self.ray.get(ref)))
            except Exception as err:  # noqa: BLE001  (the worker or its node died)
                out.append((index, False, f"{type(err).__name__}: {err}"))
        return out

    def close(self, abort: bool = False) -> None:
        for ref in list(self._refs):
            self.ray.cancel(ref, force=True)
        if self._owned:
            self.ray.shutdown()


def import_ray() -> Any:
    """``import ray``, or a one-line error saying how to install it."""
    try:
        import ray
    except ImportError:
        raise SystemExit("--backend ray needs Ray: pip install -e '.[ray]'") from None
    return ray


def connect(address: str | None, cpus: int) -> bool:
    """Connect to Ray: an instance already connected, the cluster at ``address``, or a new local
    instance with ``cpus`` CPUs. Returns whether this call started the connection (the caller then
    shuts it down)."""
    ray = import_ray()
    if ray.is_initialized():
        return False
    kwargs: dict[str, Any] = {"include_dashboard": False, "configure_logging": False}
    if address is None:  # "local": a new instance, even where a cluster started by `ray start` runs here
        kwargs.update(address="local", num_cpus=cpus)
    else:
        kwargs["address"] = address
    ray.init(**kwargs)
    return True


def run_tasks(fn: Callable[[Any], Any], specs: Sequence[Any], options: RunnerOptions | None = None, *,
              key: Callable[[Any], str] = default_key, cpus: Callable[[Any], float] | float = 1.0,
              log: str | os.PathLike | None = None, resume: bool = False,
              rerun: Callable[[Any], bool] | None = None,
              on_result: Callable[[Any, Any], None] | None = None) -> RunOutcome:
    """Run ``fn(spec)`` for every spec; results in the specs' order.

    :param fn: a module-level function (picklable by name) from a spec to plain data.
    :param specs: picklable task specs.
    :param options: backend, workers, retries, progress bar.
    :param key: a spec's unique key in the log (include everything that changes its result).
    :param cpus: a task's CPU need (Ray schedules by it), a number or a function of the spec.
    :param log: the episode log, appended to as each task finishes (``None``: no log).
    :param resume: take the results already in ``log`` and run only the other specs.
    :param rerun: specs to run even when their result is in the log (e.g. one that draws a figure).
    :param on_result: called as ``on_result(spec, result)`` for every result, from the log and new.
    """
    options = options or RunnerOptions()
    keys = [key(s) for s in specs]
    if len(set(keys)) != len(keys):
        raise ValueError("specs: two tasks have the same key")
    journal = EpisodeLog(log) if log is not None else None
    results: list[Any] = [None] * len(specs)
    todo = list(range(len(specs)))
    resumed = 0
    if journal is not None and resume:
        done, _ = journal.read()
        todo = []
        for i, k in enumerate(keys):
            if k in done and not (rerun and rerun(specs[i])):
                results[i] = done[k]
                resumed += 1
                if on_result:
                    on_result(specs[i], done[k])
            else:
                todo.append(i)
    failures: dict[int, Failure] = {}
    if todo:
        _drive(fn, specs, keys, todo, options, cpus, journal, results, failures, resumed, on_result)
    if journal is not None:
        journal.close()
    return RunOutcome(results, [failures[i] for i in sorted(failures)], resumed, Path(log) if log is not None else None)


def _drive(fn, specs, keys, todo, options, cpus, journal, results, failures, resumed, on_result) -> None:
    from tqdm import tqdm

    if options.backend == "ray":
        backend: Any = _Ray(fn, options)
    elif options.workers <= 1 or len(todo) <= 1:
        backend = _Inline(fn)
    else:
        backend = _Pool(fn, min(options.workers, len(todo)))
    tries = dict.fromkeys(todo, 0)
    bar = tqdm(total=len(specs), initial=resumed, desc=options.desc, unit="task", dynamic_ncols=True,
               disable=not options.progress, file=sys.stderr)
    finished = False
    try:
        for i in todo:
            backend.submit(i, specs[i], float(cpus(specs[i]) if callable(cpus) else cpus))
        pending = len(todo)
        while pending:
            for i, ok, value in backend.wait():
                if ok:
                    results[i] = value
                    if journal is not None:
                        journal.append({"key": keys[i], "result": value})
                    if on_result:
                        on_result(specs[i], value)
                elif tries[i] < options.retries:
                    tries[i] += 1
                    print(f"task {keys[i]} failed, trying again: {value.strip().splitlines()[0]}", file=sys.stderr)
                    backend.submit(i, specs[i], float(cpus(specs[i]) if callable(cpus) else cpus))
                    continue
                else:
                    failures[i] = Failure(keys[i], _seed_of(specs[i]), value)
                    if journal is not None:
                        journal.append({"key": keys[i], "seed": failures[i].seed, "error": value})
                pending -= 1
                bar.update()
                bar.set_postfix_str(f"{len(failures)} failed" if failures else "", refresh=False)
        finished = True
    finally:
        bar.close()
        backend.close(abort=not finished)


def keys_of(specs: Iterable[Any], key: Callable[[Any], str] = default_key) -> list[str]:
    """The log keys of ``specs`` (for tests and tools that read a log)."""
    return [key(s) for s in specs]
