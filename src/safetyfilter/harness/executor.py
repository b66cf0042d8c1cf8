"""Where the runs of ``bench`` and ``sweep`` execute: in this process, on a local Dask cluster, or on an existing
Dask cluster.

:class:`Executor` is a context manager; :meth:`Executor.run` yields each task's outcome as soon as it is
finished (in completion order), so that the caller can store it at once. Three modes:

- ``jobs == 1`` and no ``scheduler``: every task in this process, one after the other (no Dask needed);
- ``jobs > 1``: a local Dask cluster (``distributed.LocalCluster``: ``jobs`` worker processes of one thread,
  on 127.0.0.1, dashboard off), started on entry and stopped on exit;
- ``scheduler="tcp://HOST:PORT"``: the tasks go to the Dask cluster behind that scheduler (its workers must
  be able to import ``safetyfilter``); ``jobs`` is then not used.

A task whose worker dies is rescheduled by Dask on another worker (up to Dask's
``distributed.scheduler.allowed-failures``, 3 by default); after that its outcome is an error
(``KilledWorker: ...``), not a crash of the whole run. If the cluster has no worker for ``worker_wait``
seconds the executor stops with :class:`NoWorkersError` (the tasks not finished are lost, a resumable sweep
runs them later).

On Ctrl-C (``KeyboardInterrupt`` in the caller, or while waiting here) the exit cancels the tasks in flight
and stops a local cluster within about a second; workers ignore SIGINT so that a Ctrl-C on the terminal (which
reaches the whole process group) prints no traceback from them.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

DASK_HINT = "pip install 'dask[distributed]>=2024.1' (a dependency of safetyfilter: reinstall it)"


class NoWorkersError(RuntimeError):
    """The Dask cluster had no worker for longer than the executor waits."""


@dataclass(frozen=True)
class Outcome:
    """What became of one task: ``index`` into the tasks, ``ok`` and ``value`` (the task's return value), or
    ``ok=False`` and ``error`` (why the executor could not get a value, e.g. ``KilledWorker: ...``).

    Attributes
    ----------
    index : int
        Position of the task's item in the ``items`` given to :meth:`Executor.run`.
    ok : bool
        Whether the task returned a value.
    value : Any
        The task's return value (``None`` when not ``ok``).
    error : str
        ``"ExceptionType: message"`` when not ``ok``, else empty.
    """

    index: int
    ok: bool
    value: Any = None
    error: str = ""


def _quiet_call(fn: Callable, item: Any) -> Any:
    # solvers print from C (HiGHS's banner) and a local worker shares the client's stdout, which carries the report
    from .bench import quiet_stdout

    with quiet_stdout():
        return fn(item)


def _ignore_sigint() -> None:
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _import_distributed():
    try:
        import distributed
    except ImportError as exc:
        raise ImportError(f"running on Dask needs the distributed scheduler: {DASK_HINT} ({exc})") from exc
    return distributed


class Executor:
    """Runs tasks ``fn(item)`` in this process or on Dask (see the module docstring).

    Parameters
    ----------
    jobs : int
        Worker processes of the local cluster (1: in this process, no cluster). Must be >= 1.
    scheduler : str, optional
        Address ``tcp://HOST:PORT`` of an existing Dask scheduler; overrides ``jobs``.
    worker_wait : float
        Seconds the executor waits while the cluster has no worker before it raises :class:`NoWorkersError`.
    cluster : bool
        Start the local Dask cluster also for ``jobs == 1`` (one worker process; e.g. to measure Dask's
        overhead per task against the in-process executor).

    Raises
    ------
    ValueError
        ``jobs`` < 1, a ``scheduler`` that is not ``tcp://HOST:PORT`` or ``worker_wait`` <= 0.
    ImportError
        Dask's ``distributed`` is needed (``jobs > 1`` or a ``scheduler``) and not installed.
    OSError
        On entry: the scheduler cannot be reached (its address in the message).
    """

    def __init__(self, jobs: int = 1, scheduler: str | None = None, worker_wait: float = 60.0,
                 cluster: bool = False) -> None:
        if not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1:
            raise ValueError(f"jobs must be an integer >= 1, got {jobs!r}")
        if scheduler is not None:
            host, _, port = scheduler.removeprefix("tcp://").rpartition(":")
            if not scheduler.startswith("tcp://") or not host or not port.isdigit():
                raise ValueError(f"scheduler must be tcp://HOST:PORT, got {scheduler!r}")
        if not worker_wait > 0:
            raise ValueError(f"worker_wait must be > 0 seconds, got {worker_wait!r}")
        self.jobs, self.scheduler, self.worker_wait = jobs, scheduler, worker_wait
        self.kind = "remote" if scheduler else ("local" if jobs > 1 or cluster else "serial")
        if self.kind != "serial":
            _import_distributed()
        self._cluster = self._client = None
        self._futures: list = []

    def describe(self) -> str:
        """One line for a report header: where the tasks ran.

        Returns
        -------
        str
        """
        if self.kind == "serial":
            return "1 process (this one)"
        if self.kind == "local":
            return f"local Dask cluster: {self.jobs} worker processes of 1 thread"
        return f"Dask cluster at {self.scheduler}"

    def __enter__(self) -> Executor:
        if self.kind == "serial":
            return self
        # before distributed is imported in the local workers: their logs stay quiet (a cancelled task is no
        # warning here), one BLAS thread each (the matrices are tiny);
        # critical: the local cluster is ours, a task's error comes back with its future, and a worker's
        # heartbeat to a scheduler that is closing (Ctrl-C) is no error worth a traceback
        os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "critical")
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")
        distributed = _import_distributed()
        import logging

        logging.getLogger("distributed").setLevel(logging.CRITICAL if self.kind == "local" else logging.ERROR)
        if self.kind == "local":
            self._start_local(distributed)
        else:
            try:
                self._client = distributed.Client(self.scheduler, timeout=10)
            except (OSError, TimeoutError) as exc:
                raise OSError(f"cannot reach the Dask scheduler at {self.scheduler}: {exc}") from exc
        return self

    def _start_local(self, distributed) -> None:
        # While the cluster starts, a Ctrl-C is noted (not raised inside Dask's start-up) and acted on once it
        # stands. The workers are spawned with stdout and stderr on the null device: a Ctrl-C reaching the whole
        # process group prints no traceback from them (they report through their futures), nothing they print
        # reaches the report; they ignore SIGINT once up (the plugin, also on workers the nanny restarts).
        main = threading.current_thread() is threading.main_thread()
        noted: list[int] = []
        old = signal.signal(signal.SIGINT, lambda *_: noted.append(1)) if main else None
        sys.stdout.flush()
        sys.stderr.flush()
        saved = os.dup(1), os.dup(2)  # stdout too: it carries the report
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        os.close(devnull)
        try:
            with _local_worker_settings():
                self._cluster = distributed.LocalCluster(
                    n_workers=self.jobs, threads_per_worker=1, processes=True, dashboard_address=None,
                    host="127.0.0.1", silence_logs=50)
            self._client = distributed.Client(self._cluster)
            self._client.register_plugin(_no_sigint_plugin()(), name="safetyfilter-no-sigint")
        except Exception:
            if not noted:
                raise
            # the Ctrl-C also reached a worker that was starting: Dask's start failed because of it
            self._futures = []
            if self._cluster is not None:
                self.__exit__(KeyboardInterrupt, None, None)
        finally:
            for fd, copy in enumerate(saved, start=1):
                os.dup2(copy, fd)
                os.close(copy)
            if main:
                signal.signal(signal.SIGINT, old)
        if noted:
            if self._client is not None:
                self.__exit__(KeyboardInterrupt, None, None)
            raise KeyboardInterrupt

    def run(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Outcome]:
        """``fn(item)`` for every item, yielded as each finishes (completion order; serial: in order).

        ``fn`` must be importable by the workers (a module-level function) and its items picklable. In this
        process an exception of ``fn`` propagates; on Dask it becomes an :class:`Outcome` with ``ok=False``
        (``fn`` should catch what it means to report itself).

        Call it inside the ``with`` block (a Dask executor's client exists only there).

        Parameters
        ----------
        fn : callable
            ``fn(item)``, a module-level function.
        items : sequence
            The tasks' arguments.

        Yields
        ------
        safetyfilter.harness.executor.Outcome
            One per item, as each finishes.

        Raises
        ------
        NoWorkersError
            A remote cluster had no worker for ``worker_wait`` seconds.
        Exception
            In this process (``jobs == 1``, no cluster): whatever ``fn`` raises.
        """
        if self.kind == "serial":
            for i, item in enumerate(items):
                yield Outcome(i, True, _quiet_call(fn, item))
            return
        distributed = _import_distributed()
        client = self._client
        self._futures = futures = client.map(_quiet_call, [fn] * len(items), items, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        pending = distributed.as_completed(futures)
        no_workers_since = None
        while not pending.is_empty():
            batch = pending.next_batch(block=False)
            if not batch:
                # poll: Ctrl-C is seen at once, and a cluster that lost every worker is noticed
                time.sleep(0.05)
                if self.kind == "remote" and not client.scheduler_info(n_workers=1).get("workers"):
                    no_workers_since = no_workers_since or time.monotonic()
                    if time.monotonic() - no_workers_since > self.worker_wait:
                        raise NoWorkersError(f"the Dask cluster at {self.scheduler} has had no worker for "
                                             f"{self.worker_wait:g} s")
                else:
                    no_workers_since = None
                continue
            for fut in batch:
                i = index[fut.key]
                if fut.status == "finished":
                    yield Outcome(i, True, fut.result())
                else:
                    exc = fut.exception()
                    yield Outcome(i, False, error=f"{type(exc).__name__}: {exc}")
                fut.release()

    def __exit__(self, exc_type, exc, tb) -> None:
        if self.kind == "serial":
            return
        main = threading.current_thread() is threading.main_thread()
        old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None  # a second Ctrl-C: no traceback
        try:
            if self._futures:
                try:
                    self._client.cancel(self._futures, force=True)
                except Exception:  # the cluster may be gone already; closing follows either way
                    pass
            self._futures = []
            # closing is best effort: the runs are done (and stored); a cluster slow to shut down on a busy
            # machine must not turn a finished command into a failure. Its processes end with this one.
            for part in (self._client, self._cluster):
                if part is None:
                    continue
                try:
                    part.close(timeout=CLOSE_TIMEOUT)
                except Exception as exc:
                    print(f"safetyfilter: the Dask {type(part).__name__} did not close cleanly "
                          f"({type(exc).__name__}: {exc}); its processes end with this one", file=sys.stderr)
        finally:
            if main:
                signal.signal(signal.SIGINT, old)
            sys.stderr.flush()


_DASK_TRIM_DEFAULT = 65536
"""Dask's default ``distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_`` (bytes)."""


def _local_worker_settings():
    """Dask settings for the local cluster's worker processes (a ``dask.config.set`` context), neither of which
    changes what a task computes:

    - ``distributed.worker.multiprocessing-method``: ``forkserver`` where the platform has it and Dask's setting
      is its default ``spawn``: the workers are forked from a server that has ``distributed`` and its
      dependencies imported once (each still a new process with nothing of this one's state). Measured on the
      2-core development machine: the cluster closes in 0.04 s instead of 0.17 s; it starts in the same ~0.95 s
      when the machine is idle, and faster when it is loaded (1.1-1.9 s against 1.5-2.1 s at a load average of
      2-3). Another setting (``fork``) is kept.
    - ``distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_`` unset where it is Dask's default (64 KiB):
      that low threshold makes glibc return freed memory to the system at almost every ``free`` of the runs'
      arrays, which made a run about 12 % slower in a worker than in this process; the runs' data are small and
      the workers live as long as the grid. A threshold set in the environment or to another value is kept (under
      the fork server, one configured for a later cluster of the same process reaches the workers' environment
      but not glibc, which read it when the server started: set it in the environment before the first cluster)."""
    import multiprocessing

    import dask

    settings = {}
    method = dask.config.get("distributed.worker.multiprocessing-method", "spawn")
    if method == "spawn" and "forkserver" in multiprocessing.get_all_start_methods():
        settings["distributed.worker.multiprocessing-method"] = "forkserver"
    trim = dask.config.get("distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_", None)
    if trim is not None and str(trim) == str(_DASK_TRIM_DEFAULT) and "MALLOC_TRIM_THRESHOLD_" not in os.environ:
        settings["distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_"] = None
    return dask.config.set(settings)


CLOSE_TIMEOUT = 5.0
"""Seconds the client and the local cluster get to close (then this process leaves them)."""


def __getattr__(name: str):
    # the plugin subclasses Dask's WorkerPlugin: made on first use, so that the serial executor (and a CLI run
    # that never starts a cluster) does not import distributed (about 0.5 s); still importable by name, as the
    # workers unpickle it
    if name != "_NoSigintPlugin":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return _no_sigint_plugin()


def _no_sigint_plugin() -> type:
    """The plugin class, made once (then a module attribute like any other)."""
    if "_NoSigintPlugin" not in globals():
        globals()["_NoSigintPlugin"] = _plugin_class(_import_distributed().WorkerPlugin)
    return globals()["_NoSigintPlugin"]


def _plugin_class(base: type) -> type:
    class _NoSigintPlugin(base):
        """Dask worker plugin of the local cluster: the worker ignores SIGINT."""

        def setup(self, worker) -> None:
            _ignore_sigint()

    _NoSigintPlugin.__qualname__ = _NoSigintPlugin.__name__  # pickled by reference: module-level name
    _NoSigintPlugin.__module__ = __name__
    return _NoSigintPlugin
