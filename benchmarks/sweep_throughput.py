"""Throughput of a sweep: runs per minute for ``paper-exp`` runs, in this process, in a process pool of 2, and on a
local Dask cluster of 1 and 2 workers (what ``safetyfilter sweep --jobs 2`` uses), and Dask's overhead per run.

    python benchmarks/sweep_throughput.py                  # 40 runs of 2 simulated seconds
    python benchmarks/sweep_throughput.py --runs 100 --duration 0.2
    python benchmarks/sweep_throughput.py --record benchmarks/results/sweep_throughput.md   # what docs/sweeps.md shows

The output starts with the header of :func:`safetyfilter.harness.report.measurement_header` (date, machine,
versions): ``--record FILE`` writes the whole output to ``FILE`` too, and ``docs/sweeps.md`` includes that file
as it is, so the figures come with the machine that measured them.

Every mode runs the same runs (seeds 0, 1, ...) through :func:`safetyfilter.harness.sweep.run_one`, the function a
sweep's workers execute; the results store is left out (one SQLite commit per run costs well under a
millisecond). The cluster's start and stop are timed apart from the runs. The overhead per run is the round
trip of an empty task (a run's description sent to one worker and returned: scheduling and pickling), and, as a
check, ``(Dask with 1 worker - in this process) / runs``. Timings
depend on the machine and its load: the numbers are for comparing the modes within one invocation.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from safetyfilter.harness.executor import Executor
from safetyfilter.harness.report import measurement_header
from safetyfilter.harness.sweep import Param, expand, run_one


def runs(count: int, duration: float):
    return expand(["paper-exp"], ["reduced"], ["analytic"], [Param("scenario", "duration", (duration,))], 0, count)


def serial(items) -> float:
    t0 = time.perf_counter()
    with Executor(1) as ex:
        for outcome in ex.run(run_one, items):
            assert outcome.ok and outcome.value["status"] == "ok", outcome
    return time.perf_counter() - t0


def pool(items, jobs: int) -> float:
    ctx = mp.get_context("spawn")  # what bench --jobs used before the Dask executor
    with ProcessPoolExecutor(jobs, mp_context=ctx) as ex:
        list(ex.map(run_one, items[:jobs]))  # the workers' imports, as the cluster's start is left out below
        t0 = time.perf_counter()
        for res in ex.map(run_one, items):
            assert res["status"] == "ok", res
        return time.perf_counter() - t0


def echo(item):
    return item


def dask(items, jobs: int) -> tuple[float, float, float, float]:
    """(start, runs, stop, seconds per empty task) of a local cluster of ``jobs`` workers."""
    t0 = time.perf_counter()
    ex = Executor(jobs, cluster=True).__enter__()
    try:
        for _ in ex.run(run_one, items[:jobs]):  # the workers import safetyfilter once
            pass
        t1 = time.perf_counter()
        for outcome in ex.run(run_one, items):
            assert outcome.ok and outcome.value["status"] == "ok", outcome
        t2 = time.perf_counter()
        for _ in ex.run(echo, items):  # the same runs' descriptions sent and returned, nothing simulated
            pass
        empty = (time.perf_counter() - t2) / len(items)
        t3 = time.perf_counter()
    finally:
        ex.__exit__(None, None, None)
    return t1 - t0, t2 - t1, time.perf_counter() - t3, empty


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=40)
    p.add_argument("--duration", type=float, default=2.0, help="simulated seconds per run")
    p.add_argument("--record", metavar="FILE", help="also write the output (markdown) to FILE")
    args = p.parse_args()
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    items = runs(args.runs, args.duration)
    serial(items[:2])  # imports and first-call costs out of the way
    rows = [("in this process (--jobs 1)", serial(items), "")]
    rows.append(("process pool of 2 (the former bench --jobs 2)", pool(items, 2), ""))
    start1, run1, stop1, empty1 = dask(items, 1)
    rows.append(("local Dask cluster, 1 worker", run1, f"start {start1:.1f} s, stop {stop1:.1f} s"))
    start2, run2, stop2, _ = dask(items, 2)
    rows.append(("local Dask cluster, 2 workers (--jobs 2)", run2, f"start {start2:.1f} s, stop {stop2:.1f} s"))
    head = measurement_header(runs=f"{args.runs} runs of paper-exp (reduced, analytic), {args.duration:g} simulated s "
                                   "each, per mode")
    lines = ["```text", *head, "```", "", "| mode | runs/min | s per run | cluster |", "| --- | ---: | ---: | --- |"]
    lines += [f"| {name} | {args.runs / wall * 60:.0f} | {wall / args.runs:.3f} | {note} |"
              for name, wall, note in rows]
    overhead = (run1 - rows[0][1]) / args.runs
    lines += ["", f"Dask overhead per run: {empty1 * 1e3:.1f} ms (an empty task's round trip on 1 worker); "
                  f"1 worker minus in this process: {overhead * 1e3:.1f} ms per run."]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.record:
        Path(args.record).write_text(text)


if __name__ == "__main__":
    main()
