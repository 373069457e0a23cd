"""The same report whatever runs the episodes: a process pool, a local Ray instance, a two-node Ray cluster."""

from __future__ import annotations

import argparse
import csv
import json
import re
from pathlib import Path

import pytest

from experiments import compare
from experiments.runner import RunnerOptions, run_tasks

ray = pytest.importorskip("ray")

pytestmark = pytest.mark.timeout(900)


def _compare(out: Path, **options) -> tuple[list[dict[str, str]], dict]:
    """A small comparison (2 policies x 2 scenarios x 2 seeds, 2 s episodes, their fixed-best row): its CSV
    rows (less the wall time), and the rest of its report: summary.json whole but for the wall time, and
    report.md with the wall times blanked."""
    args = argparse.Namespace(policies="fixed-12,fixed-24", scenarios="paper-3ms,multi-target", seeds="1000-1001",
                              episode_seconds=2.0, workers=2, out=out, quick=False, curve=out.parent / "none.csv",
                              cloud_scenario=None, no_figures=True, backend="process", address=None, resume=False,
                              fixed_grid="12,24")
    for k, value in options.items():
        setattr(args, k, value)
    compare.run(args)
    with (out / "results.csv").open(newline="") as fh:
        rows = [{k: x for k, x in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"].pop("wall_s") > 0 and summary["config"].pop("episode_wall_s") > 0
    report = (out / "report.md").read_text()
    report, n_wall = re.subn(r"; \d+ s wall (.*) own times sum to \d+ s\.", r"; _ s wall \1 own times sum to _ s.", report)
    report, n_rows = re.subn(r"^(\| [\w-]+ \| \d+ \| )[\d.]+ \|$", r"\1_ |", report, flags=re.M)
    assert (n_wall, n_rows) == (1, 3), "the report's wall times were found (fixed-12, fixed-24, fixed-best)"
    assert "fixed-best" in summary["scores"]["paper-3ms"]
    return rows, {"summary": json.dumps(summary, sort_keys=True), "report": report}  # as text: NaN equals NaN


@pytest.fixture(scope="module")
def on_processes(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[dict[str, str]], dict]:
    return _compare(tmp_path_factory.mktemp("process") / "cmp")


def test_ray_local_instance_gives_the_same_results_row_by_row(on_processes, tmp_path: Path) -> None:
    """A real local Ray instance (``ray.init(num_cpus=2)``): the comparison's rows and a dataset's arrays."""
    ray.init(num_cpus=2, address="local", include_dashboard=False)
    try:
        rows, numbers = _compare(tmp_path / "cmp", backend="ray")  # the runner uses the connected instance
        assert ray.is_initialized(), "an instance the runner did not start is left running"
        assert len(rows) == 8 == len(on_processes[0])  # fixed-best is in the summary, not results.csv
        for mine, theirs in zip(rows, on_processes[0], strict=True):
            assert mine == theirs
        assert numbers == on_processes[1]
        assert (tmp_path / "cmp" / "episodes.jsonl").is_file()
        _dataset_on_ray()
    finally:
        ray.shutdown()


def _dataset_on_ray() -> None:
    """``train.py dataset --backend ray``: the episodes as Ray tasks, put together in order, the same arrays."""
    import numpy as np

    from training.datasets import DatasetConfig, generate_split

    tiny = DatasetConfig(seed=3, frames=4, split_fractions=(1.0, 1.0, 0.0), episode_steps=14, frame_every=7,
                         sweep_every_steps=7)
    here = generate_split(tiny, "val", 3, progress=False)
    on_ray = generate_split(tiny, "val", 3, progress=False, workers=2, backend="ray")
    for a, b in zip(here, on_ray, strict=True):
        assert a.keys() == b.keys()
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_two_node_cluster_gives_the_same_results(on_processes, tmp_path: Path) -> None:
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    try:
        cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()

        def where(spec: dict) -> str:  # pickled by value: a closure, not importable by name
            import time

            time.sleep(3.0)  # both tasks at once: one CPU a node, so one task on each node
            return ray.get_runtime_context().get_node_id()

        probe = run_tasks(where, [{"seed": 0}, {"seed": 1}],
                          RunnerOptions(backend="ray", address=cluster.address, progress=False))
        assert len(set(probe.results)) == 2, "the tasks ran on both nodes"
        rows, numbers = _compare(tmp_path / "cmp", backend="ray", address=cluster.address)
        assert rows == on_processes[0]
        assert numbers == on_processes[1]
    finally:
        if ray.is_initialized():
            ray.shutdown()
        cluster.shutdown()

