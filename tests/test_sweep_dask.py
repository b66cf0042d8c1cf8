"""Sweeps and the bench on Dask with real processes: a scheduler and two workers started here on 127.0.0.1 (random
free ports, stopped even when a test fails), a worker killed mid-sweep, and Ctrl-C (SIGINT to the process group,
as a terminal sends it) to a running sweep and bench."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

import safetyfilter as sf
from safetyfilter.harness.cli import main

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
TIMINGS = ("step_us_median", "step_us_p99", "step_us_max", "wall_s", "finished_at", "key")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, *args], env=ENV, cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)


def stop(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(10)


def wait_for(condition, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            raise TimeoutError(what)
        time.sleep(0.05)


def members(pgid: int) -> list[int]:
    """The live processes of a process group (zombies, already dead, are not counted: this container's init may
    reap them late)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(stat.parent.name))
    return out


def group_gone(pgid: int) -> bool:
    return not members(pgid)


def stored(path: Path) -> int:
    if not path.exists():
        return 0
    try:
        return len(sf.load_results(path))
    except Exception:  # the sweep is creating it
        return 0


@pytest.fixture
def cluster():
    """``tcp://127.0.0.1:PORT`` of a scheduler with two single-thread workers; yields (address, workers)."""
    from distributed import Client

    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [start("-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(port),
                   "--no-dashboard")]
    try:
        workers = [start("-m", "distributed.cli.dask_worker", address, "--nworkers", "1", "--nthreads", "1",
                         "--no-dashboard", "--host", "127.0.0.1") for _ in range(2)]
        procs += workers
        with Client(address, timeout=20) as client:
            client.wait_for_workers(2, timeout=30)
        yield address, workers
    finally:
        for p in reversed(procs):
            stop(p)


def records(path) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMINGS} for r in sf.load_results(path).to_dict("records")]


def test_a_sweep_on_an_existing_cluster_stores_what_a_local_sweep_stores(cluster, tmp_path):
    address, _ = cluster
    grid = ["--scenario", "paper-exp", "--param", "n=2,4", "--episodes", "3", "--duration", "0.1"]
    assert main(["sweep", *grid, "--scheduler", address, "--store", str(tmp_path / "remote.sqlite")]) == 0
    assert main(["sweep", *grid, "--jobs", "1", "--store", str(tmp_path / "local.sqlite")]) == 0
    remote, local = records(tmp_path / "remote.sqlite"), records(tmp_path / "local.sqlite")
    assert len(remote) == 6 and all(r["status"] == "ok" for r in remote)
    key = lambda r: (r["law.n"], r["seed"])  # noqa: E731  (completion order differs on a cluster)
    assert sorted(remote, key=key) == sorted(local, key=key)


def test_a_worker_killed_mid_sweep_loses_no_run_and_resume_finishes(cluster, tmp_path):
    address, workers = cluster
    store = tmp_path / "k.sqlite"
    grid = ["-m", "safetyfilter", "sweep", "--scenario", "paper-exp", "--param", "n=2,3,4,5", "--episodes", "4",
            "--duration", "1.5", "--scheduler", address, "--store", str(store)]
    proc = subprocess.Popen([sys.executable, *grid], env=ENV, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_for(lambda: stored(store) >= 2, 60, "the first runs")
        os.killpg(workers[0].pid, signal.SIGKILL)  # the worker and its nanny
        _, err = proc.communicate(timeout=90)
    finally:
        stop(proc)
    assert "Traceback" not in err
    rows = sf.load_results(store)
    assert len(rows) == 16 and set(rows["status"]) <= {"ok", "lost"}  # Dask reran the killed worker's run
    assert proc.returncode == (0 if set(rows["status"]) == {"ok"} else 1)
    assert main(["sweep", *grid[3:-4], "--jobs", "1", "--store", str(store), "--resume"]) == 0
    after = sf.load_results(store)
    assert len(after) == 16 and set(after["status"]) == {"ok"}


def test_sigint_stops_a_sweep_keeps_the_finished_runs_and_resume_does_no_run_twice(tmp_path):
    store = tmp_path / "i.sqlite"
    grid = ["sweep", "--scenario", "paper-exp", "--param", "n=2,3,4,5,6", "--episodes", "6", "--duration", "1",
            "--store", str(store)]
    proc = subprocess.Popen([sys.executable, "-m", "safetyfilter", *grid, "--jobs", "2"], env=ENV, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_for(lambda: stored(store) >= 2, 60, "the first runs")
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C on a terminal does: the whole process group
        out, err = proc.communicate(timeout=30)
        wait_for(lambda: group_gone(proc.pid), 10, "the workers to stop")
    finally:
        stop(proc)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    first = sf.load_results(store)
    assert 2 <= len(first) < 30 and set(first["status"]) == {"ok"}
    assert "paper-exp" in out  # the finished runs are printed
    assert main([*grid, "--jobs", "1", "--resume"]) == 0
    after = sf.load_results(store).set_index("key")
    assert len(after) == 30 and set(after["status"]) == {"ok"}
    before = first.set_index("key")
    assert (after.loc[before.index, "finished_at"] == before["finished_at"]).all()  # no run done twice


def test_sigint_stops_the_bench_and_prints_what_finished(tmp_path):
    args = ["-m", "safetyfilter", "bench", "--scenario", "paper-exp", "--scenario", "corner", "--law", "reduced",
            "--law", "conventional", "--law", "discrete", "--backend", "analytic", "--backend", "qp:daqp",
            "--duration", "30", "--jobs", "2", "--format", "csv"]  # runs of >= 1.5 s: it cannot end first
    proc = subprocess.Popen([sys.executable, *args], env=ENV, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_for(lambda: len(members(proc.pid)) >= 3, 60, "the workers")  # the bench and its two workers
        time.sleep(3)  # the first runs may finish (the outcome is checked either way)
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=30)
        wait_for(lambda: group_gone(proc.pid), 10, "the workers to stop")
    finally:
        stop(proc)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    done = int(err.split("interrupted, ")[1].split(" of 12")[0])
    assert len(out.splitlines()) == (done + 1 if done else 0)  # the CSV: header and the finished rows
