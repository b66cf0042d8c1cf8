"""The local Dask cluster's workers: started from a fork server, without Dask's low malloc trim threshold (both
only where Dask's settings are its defaults), and the tasks' results are the same as in this process."""

from __future__ import annotations

import os

import pytest

from safetyfilter.harness import bench
from safetyfilter.harness.executor import Executor

pytestmark = pytest.mark.slow


def test_the_local_workers_run_without_dasks_malloc_trim_threshold():
    # Dask's default (64 KiB) made glibc give memory back on almost every free: runs ~12 % slower in a worker
    if "MALLOC_TRIM_THRESHOLD_" in os.environ:
        pytest.skip("MALLOC_TRIM_THRESHOLD_ is set in this environment (kept for the workers)")
    with Executor(2) as ex:
        values = [o.value for o in ex.run(os.getenv, ["MALLOC_TRIM_THRESHOLD_"] * 4)]
    assert values == [None] * 4


def test_a_run_on_the_local_cluster_equals_the_run_in_this_process():
    case = bench.Case("paper-exp", "reduced", "qp:daqp", (("delay", 2), ("duration", 0.5), ("model_error", 0.2),
                                                          ("noise", 0.001)))
    items = [(case, None, None, e) for e in range(2)]
    with Executor(1) as ex:
        here = [o.value for o in ex.run(bench._run_case_task, items)]
    with Executor(2) as ex:
        there = sorted((o.index, o.value) for o in ex.run(bench._run_case_task, items))
    timings = ("wall_s", "step_us_median", "step_us_p99", "step_us_max")
    for a, (_, b) in zip(here, there, strict=True):
        assert {k: v for k, v in a.items() if k not in timings} == {k: v for k, v in b.items() if k not in timings}
