"""Parameter sweeps: a grid of runs over scenarios, laws, backends, parameter values and seeds, executed by
:class:`~safetyfilter.harness.executor.Executor` (in this process, on a local Dask cluster, or on an existing one) and
stored run by run in a :class:`~safetyfilter.harness.store.ResultStore` (``safetyfilter sweep``).

Parameters. ``--param NAME=V1,V2,...`` sweeps an option of the law (``safetyfilter.laws.LAW_OPTIONS``:
``n``, ``g``, ``gamma_min``, ``recovery``, ...), of the backend (``rcond`` for ``analytic``; ``mode``,
``slack_penalty``, ... for ``qp:*``) or of the scenario (a keyword argument of its factory,
``safetyfilter.scenarios.get(name, **options)``: ``duration``, ``max_force``, ``plant_kind``, and whatever a
scenario adds). A name is resolved
against the selected laws, backends and scenarios (:func:`resolve_params`); it must be taken by every selected
member of its kind (a sweep of ``n`` with the ``conventional`` law, which has no ``n``, is refused rather than
run without it), and a name two kinds take is written ``law.NAME``, ``backend.NAME`` or ``scenario.NAME``.
Values are JSON (``2`` an integer, ``0.5`` a float, ``true``, ``[1, 2]``), anything else a string (``pd``).

Seeds. A scenario with random parts (a ``seed`` option) runs ``episodes`` times per configuration with seeds
``seed, seed + 1, ...``; one without runs once (its seed is stored as empty, and the sweep says so). Every run
builds its own scenario, law and backend from its identity, so a run is reproducible on any worker, and a sweep
run twice gives the same results (timings aside).
"""

from __future__ import annotations

import inspect
import itertools
import json
import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..backends.registry import ANALYTIC_OPTIONS, QP_OPTIONS
from ..laws import LAW_OPTIONS
from . import scenarios
from .store import ResultStore, run_key

TARGETS = ("law", "backend", "scenario")
"""The kinds of parameter a sweep resolves a name against, in the order of the qualified names."""

RESERVED = {"seed": "--seed and --episodes"}
"""Scenario options a ``--param`` may not set (the flag that does)."""


@dataclass(frozen=True)
class Param:
    """One swept parameter: its kind (``law``, ``backend`` or ``scenario``), name and values.

    Attributes
    ----------
    target : str
        One of :data:`TARGETS`.
    name : str
        The option's name (unqualified: ``n``).
    values : tuple
        The values swept.
    """

    target: str
    name: str
    values: tuple

    @property
    def qualified(self) -> str:
        """``<target>.<name>``: the parameter's column in the store (``law.n``)."""
        return f"{self.target}.{self.name}"


@dataclass(frozen=True)
class Run:
    """One run of a sweep: its identity (what the store keys it by).

    Attributes
    ----------
    scenario : str
        The scenario's registry name.
    law : str
        The law's name (``safetyfilter.laws.LAW_NAMES``).
    backend : str
        The backend's name (``analytic``, ``qp:<solver>``, ...).
    params : tuple
        ``(qualified name, value)`` pairs, sorted by name (``("law.n", 2)``).
    seed : int or None
        The scenario's seed; ``None`` for a scenario without random parts.
    engine : str
        The filter's requested engine (``"auto"``, ``"compiled"`` or ``"numpy"``). Not part of the identity (the
        key): the engines give the same steps (held equal by property tests); the stored row's ``engine`` metric
        records the one that ran.
    """

    scenario: str
    law: str
    backend: str
    params: tuple[tuple[str, Any], ...] = field(default=())  # (qualified name, value), sorted
    seed: int | None = None
    engine: str = "auto"

    def _part(self, target: str) -> dict:
        prefix = target + "."
        return {k[len(prefix):]: v for k, v in self.params if k.startswith(prefix)}

    @property
    def scenario_options(self) -> dict:
        """Keyword arguments of the scenario's factory (with the seed, if any)."""
        out = self._part("scenario")
        if self.seed is not None:
            out["seed"] = self.seed
        return out

    @property
    def law_params(self) -> dict:
        """Options of the law."""
        return self._part("law")

    @property
    def backend_options(self) -> dict:
        """Options of the backend."""
        return self._part("backend")

    @property
    def key(self) -> str:
        """The run's key in the store (:func:`~safetyfilter.harness.store.run_key`)."""
        return run_key(self.scenario, self.law, self.backend, dict(self.params), self.seed)

    def identity(self) -> dict:
        """``scenario``, ``law``, ``backend``, ``params``, ``seed``.

        Returns
        -------
        dict
            What :meth:`~safetyfilter.harness.store.ResultStore.put` takes as ``identity``.
        """
        return {"scenario": self.scenario, "law": self.law, "backend": self.backend, "params": dict(self.params),
                "seed": self.seed}


def parse_value(text: str) -> Any:
    """A ``--param`` value: JSON if it parses (``2``, ``0.5``, ``true``, ``null``, ``[1, 2]``), else the string.

    Parameters
    ----------
    text : str
        One value as typed.

    Returns
    -------
    object
        The parsed JSON value, or ``text``.
    """
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_param(text: str) -> tuple[str, tuple]:
    """``NAME=V1,V2,...`` as ``(NAME, values)``.

    Parameters
    ----------
    text : str
        The ``--param`` argument; commas inside ``[...]`` belong to a JSON list value.

    Returns
    -------
    tuple
        ``(name, values)``: a str and a tuple of values (:func:`parse_value` each).

    Raises
    ------
    ValueError
        No ``=``, an empty name or value, or a value repeated.
    """
    name, sep, rest = text.partition("=")
    name = name.strip()
    if not sep or not name or not rest.strip():
        raise ValueError(f"--param {text!r}: expected NAME=V1,V2,... (e.g. n=1,2,3)")
    parts = [p.strip() for p in _split(rest)]
    if any(not p for p in parts):
        raise ValueError(f"--param {text!r}: an empty value")
    values = tuple(parse_value(p) for p in parts)
    seen = [json.dumps(v, sort_keys=True) for v in values]
    if len(set(seen)) != len(seen):
        raise ValueError(f"--param {text!r}: a value is repeated")
    return name, values


def _split(text: str) -> list[str]:
    # commas inside [...] belong to a JSON list value
    out, depth, cur = [], 0, ""
    for ch in text:
        depth += ch == "["
        depth -= ch == "]"
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    return [*out, cur]


def law_options(law: str) -> tuple[str, ...]:
    """The options the law ``law`` takes.

    Parameters
    ----------
    law : str
        A law name (``safetyfilter.laws.LAW_NAMES``).

    Returns
    -------
    tuple of str

    Raises
    ------
    KeyError
        An unknown law.
    """
    return tuple(LAW_OPTIONS[law])


def backend_options(backend: str) -> tuple[str, ...]:
    """The options the backend ``backend`` takes.

    Parameters
    ----------
    backend : str
        ``analytic`` or a QP backend name (any other name gets the QP options).

    Returns
    -------
    tuple of str
    """
    return tuple(ANALYTIC_OPTIONS) if backend == "analytic" else tuple(QP_OPTIONS)


def scenario_options(scenario: str) -> tuple[str, ...] | None:
    """The options the scenario takes (``None``: any, its factory takes ``**options``): its factory's and the
    perturbations every scenario takes (``delay``, ``noise``, ``model_error``, ``noise_seed``).

    Parameters
    ----------
    scenario : str
        A registered scenario name.

    Returns
    -------
    tuple of str or None

    Raises
    ------
    ValueError
        An unknown scenario (the message lists the registered ones).
    """
    params = inspect.signature(scenarios.registry._factory(scenario)).parameters
    if any(p.kind is p.VAR_KEYWORD for p in params.values()):
        return None
    return tuple(scenarios.registry.option_names(scenario))


def known_parameters(scenario_names: Sequence[str], laws: Sequence[str],
                     backends: Sequence[str]) -> dict[str, dict[str, tuple[str, ...] | None]]:
    """Per kind, per selected member, the parameter names it takes (``None``: any).

    Parameters
    ----------
    scenario_names, laws, backends : sequence of str
        The sweep's selection.

    Returns
    -------
    dict
        ``{"law": {law: names}, "backend": {...}, "scenario": {...}}``.

    Raises
    ------
    KeyError
        An unknown law.
    ValueError
        An unknown scenario.
    """
    return {"law": {law: law_options(law) for law in laws},
            "backend": {b: backend_options(b) for b in backends},
            "scenario": {s: scenario_options(s) for s in scenario_names}}


def _takes(names: tuple[str, ...] | None, name: str) -> bool:
    return names is None or name in names


def _listing(known: Mapping[str, Mapping[str, tuple[str, ...] | None]]) -> str:
    parts = []
    for target in TARGETS:
        for member, names in known[target].items():
            what = "any" if names is None else (", ".join(n for n in names if n not in RESERVED) or "none")
            parts.append(f"{target} {member!r}: {what}")
    return "; ".join(parts)


def resolve_params(specs: Sequence[tuple[str, tuple]], scenario_names: Sequence[str], laws: Sequence[str],
                   backends: Sequence[str]) -> list[Param]:
    """Resolve each ``(name, values)`` to the kind of parameter it is (see the module docstring).

    Parameters
    ----------
    specs : sequence of tuple
        ``(name, values)`` pairs from :func:`parse_param`; a name may be qualified (``law.n``).
    scenario_names, laws, backends : sequence of str
        The sweep's selection.

    Returns
    -------
    list of safetyfilter.harness.sweep.Param

    Raises
    ------
    ValueError
        A name no selected member takes, one that some members of its kind do not take, one two kinds take
        (write ``law.NAME``, ...), a name given twice, or ``seed`` (set by ``--seed``/``--episodes``); the
        message names the parameter and lists the valid ones.
    """
    known = known_parameters(scenario_names, laws, backends)
    out: list[Param] = []
    for raw, values in specs:
        target, dot, name = raw.partition(".")
        if not dot or target not in TARGETS:
            target, name = None, raw
        if name in RESERVED:
            raise ValueError(f"--param {raw}: set by {RESERVED[name]}, not by --param")
        kinds = [target] if target else list(TARGETS)
        full = [t for t in kinds if all(_takes(n, name) for n in known[t].values())]
        if len(full) == 1:
            out.append(Param(full[0], name, tuple(values)))
            continue
        if len(full) > 1:
            raise ValueError(f"--param {raw}: ambiguous, both {' and '.join(full)} take {name!r}; write "
                             + " or ".join(f"{t}.{name}" for t in full))
        partial = [(t, m) for t in kinds for m, n in known[t].items() if not _takes(n, name)]
        some = [t for t in kinds if any(_takes(n, name) for n in known[t].values())]
        if some:
            missing = ", ".join(f"{t} {m!r}" for t, m in partial if t in some)
            raise ValueError(f"--param {raw}: not taken by {missing} (sweep those separately); valid parameters: "
                             f"{_listing(known)}")
        raise ValueError(f"--param {raw}: unknown parameter {name!r}; valid parameters: {_listing(known)}")
    names = [p.qualified for p in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"--param {dup[0]} is given twice; give its values once, comma-separated")
    return out


def takes_seed(scenario: str) -> bool:
    """Whether the scenario has random parts (a ``seed`` option).

    Parameters
    ----------
    scenario : str
        A registered scenario name.

    Returns
    -------
    bool

    Raises
    ------
    ValueError
        An unknown scenario.
    """
    names = scenario_options(scenario)
    return names is None or "seed" in names


def expand(scenario_names: Sequence[str], laws: Sequence[str], backends: Sequence[str], params: Sequence[Param],
           seed: int = 0, episodes: int = 1, engine: str = "auto") -> list[Run]:
    """The grid: scenarios x laws x backends x the parameters' values x the episodes' seeds (scenario-major;
    one run without a seed for a scenario without random parts).

    Parameters
    ----------
    scenario_names, laws, backends : sequence of str
        The selection.
    params : sequence of safetyfilter.harness.sweep.Param
        The swept parameters (:func:`resolve_params`).
    seed : int
        The first episode's seed.
    episodes : int
        Seeds per configuration of a scenario with random parts.
    engine : str
        Every run's requested engine (``engine`` of :class:`Run`).

    Returns
    -------
    list of safetyfilter.harness.sweep.Run

    Raises
    ------
    ValueError
        An unknown scenario.
    """
    combos = list(itertools.product(*(p.values for p in params))) if params else [()]
    runs = []
    for s in scenario_names:
        seeds = [seed + e for e in range(episodes)] if takes_seed(s) else [None]
        for law, back, combo, sd in itertools.product(laws, backends, combos, seeds):
            items = tuple(sorted((p.qualified, v) for p, v in zip(params, combo, strict=True)))
            runs.append(Run(s, law, back, items, sd, engine))
    return runs


def validate(runs: Sequence[Run]) -> None:
    """Build every distinct scenario, law and backend of ``runs`` once, before the first run: a bad value
    (``n=-1``, ``plant_kind=x``) fails here, naming the parameter, not in every run.

    Parameters
    ----------
    runs : sequence of safetyfilter.harness.sweep.Run
        The grid (not empty).

    Raises
    ------
    ValueError
        A value a factory refuses, or a scenario or backend that cannot be built here (the message names the
        run's part and the values); an empty ``runs``.
    """
    from ..backends.registry import backend as make_backend
    from ..laws import make_law

    dts: dict[tuple, float] = {}
    for run in runs:
        opts = run.scenario_options
        key = (run.scenario, json.dumps(opts, sort_keys=True))
        if key not in dts:
            try:
                dts[key] = scenarios.get(run.scenario, **opts).dt
            except (ValueError, TypeError, ImportError) as exc:
                raise ValueError(f"scenario {run.scenario!r} with {opts}: {exc}") from exc
    dt = min(dts.values())
    done: set = set()
    for run in runs:
        lkey = ("law", run.law, json.dumps(run.law_params, sort_keys=True))
        if lkey not in done:
            done.add(lkey)
            try:
                make_law(run.law, dt, **run.law_params)
            except (ValueError, TypeError) as exc:
                raise ValueError(f"law {run.law!r} with {run.law_params}: {exc}") from exc
        bkey = ("backend", run.backend, json.dumps(run.backend_options, sort_keys=True))
        if bkey not in done:
            done.add(bkey)
            try:
                make_backend(run.backend, **run.backend_options)
            except (ValueError, TypeError, ImportError) as exc:
                raise ValueError(f"backend {run.backend!r} with {run.backend_options}: {exc}") from exc


TIMING_KEYS = ("step_us_median", "step_us_p99", "step_us_max", "wall_s")
"""Metrics that are wall times (they differ between two executions of the same run)."""


def run_one(run: Run) -> dict:
    """Execute one run (what a worker does): ``{"key", "status", "error", "metrics", "wall_s"}``, status
    ``ok`` or ``failed`` (the run raised: ``error`` says what; a failed run is a result, not a crash).

    Parameters
    ----------
    run : safetyfilter.harness.sweep.Run
        The run.

    Returns
    -------
    dict
        ``key`` (str), ``status`` (``"ok"`` or ``"failed"``), ``error`` (str), ``metrics`` (dict of the bench's
        row, empty on failure; ``engine`` in it: the engine that ran), ``wall_s`` (float).
    """
    from .bench import run_cell

    t0 = time.perf_counter()
    try:
        _, row = run_cell(run.scenario, run.law, run.backend, run.scenario_options, law_params=run.law_params,
                          backend_options=run.backend_options, engine=run.engine)
    except Exception as exc:
        return {"key": run.key, "status": "failed", "error": f"{type(exc).__name__}: {exc}", "metrics": {},
                "wall_s": time.perf_counter() - t0}
    metrics = {k: v for k, v in row.items() if k not in ("scenario", "law", "backend", "error")}
    return {"key": run.key, "status": "ok", "error": "", "metrics": metrics, "wall_s": time.perf_counter() - t0}


@dataclass
class Summary:
    """What a sweep did: runs in the grid, skipped (already stored), done now (ok, failed, lost), and whether it
    was interrupted.

    Attributes
    ----------
    total : int
        Runs in the grid.
    skipped : int
        Runs already in the store (also a run whose ``failed`` or ``lost`` result found an ``ok`` row of it,
        stored meanwhile by another sweep, and kept that).
    ok : int
        Runs done now with status ``ok``.
    failed : int
        Runs done now that failed (the run raised).
    lost : int
        Runs the executor lost.
    interrupted : bool
        Whether a ``KeyboardInterrupt`` stopped the sweep.
    keys : list of str
        Not filled by :func:`run_sweep` (empty).
    """

    total: int
    skipped: int = 0
    ok: int = 0
    failed: int = 0
    lost: int = 0
    interrupted: bool = False
    keys: list[str] = field(default_factory=list)

    @property
    def done(self) -> int:
        """Runs finished by this sweep (ok, failed or lost)."""
        return self.ok + self.failed + self.lost

    def line(self) -> str:
        """One line for the terminal.

        Returns
        -------
        str
        """
        text = (f"{self.done} runs done ({self.ok} ok, {self.failed} failed, {self.lost} lost), {self.skipped} "
                f"already in the store, of {self.total}")
        if self.interrupted:
            text += f"; interrupted: {self.total - self.skipped - self.done} not run (--resume runs them)"
        return text


def pending(runs: Sequence[Run], store: ResultStore, retry_failed: bool = False) -> list[Run]:
    """The runs of ``runs`` still to do: not in the store, ``lost`` ones, and ``failed`` ones if
    ``retry_failed``.

    Parameters
    ----------
    runs : sequence of safetyfilter.harness.sweep.Run
        The grid.
    store : safetyfilter.harness.store.ResultStore
        The open store.
    retry_failed : bool
        Run the ``failed`` runs again.

    Returns
    -------
    list of safetyfilter.harness.sweep.Run
        In the order of ``runs``.
    """
    have = store.statuses()
    redo = {"lost", "failed"} if retry_failed else {"lost"}
    return [r for r in runs if r.key not in have or have[r.key] in redo]


def run_sweep(runs: Sequence[Run], store: ResultStore, executor, retry_failed: bool = False,
              progress: Callable[[Summary], None] | None = None) -> Summary:
    """Run what :func:`pending` leaves of ``runs`` on ``executor`` (entered already), storing each as it
    finishes; ``progress(summary)`` after each. On ``KeyboardInterrupt`` the summary is marked interrupted and
    returned (what finished is stored); any other exception propagates after the finished runs are stored.

    Parameters
    ----------
    runs : sequence of safetyfilter.harness.sweep.Run
        The grid.
    store : safetyfilter.harness.store.ResultStore
        The open store.
    executor : safetyfilter.harness.executor.Executor
        An entered executor.
    retry_failed : bool
        Run the ``failed`` runs again.
    progress : callable, optional
        ``progress(summary)``, called after each stored run.

    Returns
    -------
    safetyfilter.harness.sweep.Summary

    Raises
    ------
    safetyfilter.harness.executor.NoWorkersError
        From the executor (the runs finished before it are stored); so does any exception of the executor or
        the store other than ``KeyboardInterrupt``.
    safetyfilter.StoreError
        A run could not be stored (e.g. a full disk); the runs stored before it are kept.
    """
    todo = pending(runs, store, retry_failed)
    summary = Summary(total=len(runs), skipped=len(runs) - len(todo))
    try:
        for outcome in executor.run(run_one, todo):
            run = todo[outcome.index]
            if outcome.ok:
                res = outcome.value
                if store.put(run.key, run.identity(), res["status"], res["error"], res["metrics"], res["wall_s"]):
                    summary.ok += res["status"] == "ok"
                    summary.failed += res["status"] == "failed"
                else:  # an ok row of this run (another sweep's) is kept
                    summary.skipped += 1
            elif store.put(run.key, run.identity(), "lost", outcome.error):
                summary.lost += 1
            else:
                summary.skipped += 1
            if progress:
                progress(summary)
    except KeyboardInterrupt:
        summary.interrupted = True
    return summary


SUMMARY_COLUMNS = ("switches", "violation_time", "step_us_median", "failures")
"""The metrics the sweep's table shows besides the command's per group of inputs (:func:`summary_columns`)."""


def summary_columns(rows: Sequence[dict]) -> list[str]:
    """The metrics of the sweep's table for ``rows``: ``switches``, then per group of inputs present in the rows
    (:data:`~safetyfilter.systems.base.INPUT_GROUPS`) ``tv_u_<group>``, ``hfc_<group>`` and ``intervention_<group>``
    (one unit each), then ``violation_time``, ``step_us_median`` and ``failures``.

    Parameters
    ----------
    rows : sequence of dict
        Stored runs (:func:`table_rows`).

    Returns
    -------
    list of str
        Column names (their units: ``safetyfilter.harness.bench.schema()``).
    """
    from ..systems.base import INPUT_GROUPS
    from .bench import command_columns

    present = [c for g in INPUT_GROUPS for c in command_columns(g) if any(c in r for r in rows)]
    return [SUMMARY_COLUMNS[0], *present, *SUMMARY_COLUMNS[1:]]


def table_rows(store: ResultStore, runs: Sequence[Run]) -> list[dict]:
    """The stored rows of ``runs`` (in grid order), without the store's bookkeeping columns.

    Parameters
    ----------
    store : safetyfilter.harness.store.ResultStore
        The open store.
    runs : sequence of safetyfilter.harness.sweep.Run
        The grid; runs not in the store are left out.

    Returns
    -------
    list of dict
        :meth:`~safetyfilter.harness.store.ResultStore.rows` without ``key``, ``schema_version`` and
        ``finished_at``.
    """
    by_key = {r["key"]: r for r in store.rows(r.key for r in runs)}
    out = []
    for run in runs:
        row = by_key.get(run.key)
        if row is not None:
            out.append({k: v for k, v in row.items() if k not in ("key", "schema_version", "finished_at")})
    return out


def progress_bar(total: int):
    """A rich progress bar on stderr (runs done and failed, rate, time left) and its update function, or
    ``(None, None)`` when stderr is not a terminal.

    Parameters
    ----------
    total : int
        Runs the bar counts to.

    Returns
    -------
    tuple
        ``(bar, update)``: a ``rich.progress.Progress`` (a context manager that shows the bar) and
        ``update(summary)`` taking a :class:`Summary`; or ``(None, None)``.
    """
    if not sys.stderr.isatty():
        return None, None
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    bar = Progress(TextColumn("sweep"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[failed]} failed"),
                   TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), TextColumn("left"),
                   TimeRemainingColumn(), console=Console(stderr=True), transient=True)
    task = bar.add_task("runs", total=total, failed=0, rate="")
    t0 = time.perf_counter()

    def update(summary: Summary) -> None:
        elapsed = time.perf_counter() - t0
        rate = summary.done / elapsed * 60 if elapsed > 0 else math.nan
        bar.update(task, completed=summary.done, failed=summary.failed + summary.lost, rate=f"{rate:.0f} runs/min")

    return bar, update
