"""The benchmark grid: scenarios x laws x backends, every run measured the same way (:func:`run_cell`).

Runs go to the worker processes of a local Dask cluster (``jobs``; default: the cores; 1: in this process) or
to an existing Dask cluster (``scheduler``), through :class:`~safetyfilter.harness.executor.Executor`. A run that
fails is a row with its error, not a crash of the grid. Parallel runs contend for the cores, so step times
from ``jobs > 1`` are for comparison within one report only; timings meant to be quoted come from
``jobs = 1`` (the header says how many ran).

Output. ``safetyfilter bench`` prints by default one summary table, a row per run (:func:`summary_columns`:
switches, the overshoot of each group of rows some run overshoots, violation time, median step time, flagged
steps; :func:`render` with ``full=False``); ``--full``, the other formats and ``--out`` give every table of
:func:`columns`, each titled with what it holds.

Columns. Every key of a row has its unit and meaning in :func:`schema` (:data:`SCHEMA`; per group of rows the
overshoot columns of :func:`overshoot_schema` and ``max_unmet_<group>``; per group of inputs the command columns
of :func:`command_schema`). The terminal and markdown tables print a legend of the columns they show under the
table; the JSON output is an object whose ``columns`` holds the schema of every key; the CSV's first line names
the keys and ``bench --out`` writes the schema beside it as ``<name>.columns.csv`` (column, unit, meaning).

No column mixes units. The overshoot (the deepest penetration: the largest ``h_i`` above the row's violation
tolerance, :func:`~safetyfilter.harness.metrics.overshoot_by_row`, 0 if none) is reported per
group of rows of one unit (:data:`~safetyfilter.harness.metrics.ROW_GROUPS`: position rows in mm, orientation
and joint position rows in mrad, joint velocity rows in mrad/s), each with the row that gives it, and so is the
largest miss of a row's bound (``max_unmet_pos`` in m/s^2, ...). The command's total variation, high-frequency
content and intervention are reported per group of inputs of one unit
(:data:`~safetyfilter.systems.base.INPUT_GROUPS`): ``tv_u_lin``, ``hfc_lin`` (m/s^3) and ``intervention_lin``
(m/s^2) on the Cartesian system's linear accelerations, ``tv_u_rot``, ``hfc_rot`` (rad/s^3) and
``intervention_rot`` (rad/s^2) on its angular ones, ``*_joint`` (rad/s^3, rad/s^2) on a manipulator's revolute
joints. :func:`~safetyfilter.harness.metrics.evaluate`'s keys that combine units (:data:`MIXED_UNITS`) are left
out.

Perturbations and episodes. A case may carry scenario options (:attr:`Case.options`: the perturbations
``delay``, ``noise``, ``model_error`` of :mod:`safetyfilter.harness.perturbations`, a per-scenario
``duration``); its row then names them in ``perturbation``. With ``episodes`` (:func:`run_grid`) each case
runs that many seeded episodes and its row is their summary
(:func:`safetyfilter.harness.episodes.summarize`: ``<metric>_mean``, ``<metric>_ci95`` and the per-episode
rows in ``episodes``); the human tables show ``mean ± ci95``.
"""

from __future__ import annotations

import inspect
import math
import os
import sys
import textwrap
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from ..backends.registry import backend as make_backend
from ..backends.registry import backend_names
from ..laws import LAW_NAMES, make_law
from ..systems.base import INPUT_GROUPS
from . import report, scenarios
from .metrics import (
    COMMAND_METRICS,
    METRIC_NAMES,
    PSEUDO_INPUT_UNITS,
    ROW_GROUPS,
    body_clearance_by_group,
    body_summary,
    command_by_group,
    evaluate,
    max_unmet_by_group,
    overshoot_by_group,
    overshoot_by_row,
)
from .suites import SUITES, Suite

MIXED_UNITS = ("tv_u", "hfc", "overshoot", "overshoot_actual", "intervention", "max_unmet")
"""Keys of :func:`~safetyfilter.harness.metrics.evaluate` that combine rows or inputs of different units (m and
rad): a bench row carries their split instead, by group of rows (:func:`overshoot_columns`,
:func:`max_unmet_column`) and by group of inputs (:func:`command_columns`)."""

SCHEMA: dict[str, dict[str, str]] = {
    "scenario": {"unit": "", "meaning": "registered scenario (`safetyfilter list`)"},
    "law": {"unit": "", "meaning": "the law: conventional (13), reduced-paper (printed), reduced (corrected), "
                                   "discrete, ecbf (exponential CBF), dcbf (discrete-time CBF)"},
    "backend": {"unit": "", "meaning": "analytic (closed form (14)) or qp:<solver> / cvxpy:<solver>"},
    "engine": {"unit": "", "meaning": "the engine that ran SafetyFilter.step: compiled (the C++ core) or numpy "
                                      "(SafetyFilter.engine); a run that failed shows the one requested (auto, "
                                      "compiled or numpy)"},
    "switches": {"unit": "", "meaning": "flips of any row's 'correction binds' flag between steps (chattering)"},
    "violation_time": {"unit": "s", "meaning": "time with any row of the desired trajectory outside the set: h above "
                                               "the row's tolerance (1e-9 m, rad or rad/s unless the row sets "
                                               "another), the steps the status recovering counts"},
    "step_us_median": {"unit": "us", "meaning": "median wall time of SafetyFilter.step (first 100 steps left out)"},
    "step_us_p99": {"unit": "us", "meaning": "99th percentile of the step time"},
    "step_us_max": {"unit": "us", "meaning": "largest step time"},
    "failures": {"unit": "steps", "meaning": "steps whose status says a row was not met (overconstrained, "
                                             "inaccurate, fallback, failed, error)"},
    "relaxed": {"unit": "steps", "meaning": "steps solved only with slack on the rows (status relaxed)"},
    "recovering": {"unit": "steps", "meaning": "steps that started outside the set (status recovering: some row "
                                               "had h above its tolerance, 1e-9 m, rad or rad/s unless the row sets "
                                               "another)"},
    "unmet": {"unit": "steps", "meaning": "steps whose applied command misses an active row's bound by more than "
                                          "1e-6 max(1, |zhat|)"},
    "overshoot_rows": {"unit": "", "meaning": "per violated row (h above its tolerance): its overshoot on the "
                                              "desired trajectory, in the row's SI unit (m, rad, rad/s)"},
    "steps": {"unit": "steps", "meaning": "control steps simulated"},
    "statuses": {"unit": "", "meaning": "steps per filter status, as 'status count' pairs separated by commas"},
    "flagged": {"unit": "steps", "meaning": "steps whose status is neither ok nor corrected (each says why in its "
                                            "detail): failures + relaxed + recovering"},
    "wall_s": {"unit": "s", "meaning": "wall time of the whole run (simulation and metrics)"},
    "n_rows": {"unit": "", "meaning": "constraint rows of the run's filter (the step time grows with them)"},
    "body_rows": {"unit": "", "meaning": "whole-arm rows (ArmClearance, SelfClearance) among them"},
    "body_clearance_mm": {"unit": "mm", "meaning": "least clearance -h of any whole-arm row over the run (desired "
                                                   "trajectory; negative: a penetration that deep)"},
    "body_clearance_row": {"unit": "", "meaning": "the whole-arm row of body_clearance_mm"},
    "body_violation_time": {"unit": "s", "meaning": "time with a whole-arm row above its tolerance (1e-9 m unless "
                                                    "the row sets another)"},
    "body_clearance_links": {"unit": "mm", "meaning": "per link of the body spheres, the least clearance of its "
                                                      "rows (a self row counts for both its links)"},
    "body_clearance_constraints": {"unit": "mm", "meaning": "per whole-arm constraint (e.g. arm, table, self), "
                                                           "the least clearance of its rows"},
    "error": {"unit": "", "meaning": "empty, or why the run failed (its metrics are then empty)"},
    "perturbation": {"unit": "", "meaning": "the run's perturbations (delay in steps, noise sigma in m, model error "
                                            "fraction; safetyfilter.harness.perturbations), or none"},
    "n_episodes": {"unit": "", "meaning": "episodes summarized in this row (episode i uses seed base + i)"},
    "seeds": {"unit": "", "meaning": "the seed of each episode"},
    "episodes": {"unit": "", "meaning": "the per-episode rows (JSON)"},
    "episode": {"unit": "", "meaning": "the episode's index (0-based)"},
    "seed": {"unit": "", "meaning": "the episode's seed (base seed + episode)"},
}
"""Unit and meaning of the fixed columns of a bench row (the columns per group of rows: :func:`overshoot_schema`,
:func:`max_unmet_schema`; per group of inputs: :func:`command_schema`)."""

_KEYS = ("scenario", "law", "backend", "engine")
"""The key columns of a bench row (``engine``: shown when the rows have it)."""
_COMMAND = ("switches", "violation_time")
_SOLVER = ("step_us_median", "step_us_p99", "failures", "relaxed", "unmet", "error")
_BODY = ("body_clearance_mm", "body_clearance_row", "body_violation_time", "body_rows", "n_rows")
_STATISTICS = ("switches", "violation_time", "step_us_median", "step_us_p99", "step_us_max", "failures", "relaxed",
               "recovering", "flagged", "unmet", "steps", "body_clearance_mm", "body_violation_time")


def per_second(unit: str) -> str:
    """``unit`` per second: ``m/s^2`` -> ``m/s^3``, ``rad/s`` -> ``rad/s^2``, ``m`` -> ``m/s`` (empty stays
    empty: a group whose inputs each have their own unit)."""
    if not unit:
        return ""
    if unit.endswith("/s"):
        return unit + "^2"
    head, sep, power = unit.rpartition("/s^")
    if sep and power.isdigit():
        return f"{head}/s^{int(power) + 1}"
    return unit + "/s"


def command_columns(group: str) -> tuple[str, str, str]:
    """The keys of the command's metrics on a group of inputs (:data:`~safetyfilter.systems.base.INPUT_GROUPS`):
    ``tv_u_<group>``, ``hfc_<group>``, ``intervention_<group>`` (e.g. ``tv_u_lin``, ``hfc_lin``,
    ``intervention_lin``)."""
    if group not in INPUT_GROUPS:
        raise KeyError(f"unknown input group {group!r}; the groups are {', '.join(INPUT_GROUPS)}")
    return tuple(f"{name}_{group}" for name in COMMAND_METRICS)


def command_schema(group: str) -> dict[str, dict[str, str]]:
    """Unit and meaning of a group of inputs' three command columns (:func:`command_columns`)."""
    unit, what = INPUT_GROUPS[group]
    own = "" if unit else " (each input in its own unit)"
    tv, hf, iv = command_columns(group)
    return {tv: {"unit": per_second(unit), "meaning": f"total variation of the command per second on the {what}, "
                                                      f"sum_k |u_(k+1) - u_k|_1 / duration{own}"},
            hf: {"unit": per_second(unit), "meaning": f"high-frequency content of the command on the {what}: sum "
                                                      f"over frequencies f of f times amplitude{own}"},
            iv: {"unit": unit, "meaning": f"mean over steps of |u - u_nom|_2 on the {what}: the filter's change of "
                                          f"the command{own}"}}


def max_unmet_column(group: str) -> str:
    """The key of the largest miss of a bound on a group of rows (:data:`~safetyfilter.harness.metrics.ROW_GROUPS`),
    ``max_unmet_<group>`` (e.g. ``max_unmet_pos``)."""
    if group not in ROW_GROUPS:
        raise KeyError(f"unknown row group {group!r}; the groups are {', '.join(ROW_GROUPS)}")
    return f"max_unmet_{group}"


def max_unmet_schema(group: str) -> dict[str, dict[str, str]]:
    """Unit and meaning of a group of rows' ``max_unmet_<group>`` column."""
    unit, rows = PSEUDO_INPUT_UNITS[group], ROW_GROUPS[group][3]
    return {max_unmet_column(group): {"unit": unit, "meaning": "largest miss of an active row's bound by the "
                                                               f"applied command (z - zhat > 0) over the {rows}"
                                                               + ("" if unit else " (each row in its own unit)")}}


def _statistic(name: str) -> bool:
    """Whether a column is a number that a summary of episodes gives as ``_mean`` and ``_ci95``."""
    per_group = {c for g in INPUT_GROUPS for c in command_columns(g)} | {max_unmet_column(g) for g in ROW_GROUPS}
    return name in _STATISTICS or name in per_group or (name.startswith("overshoot_") and not name.endswith("_row"))


def overshoot_columns(group: str) -> tuple[str, str, str, str]:
    """The keys of a group's overshoot: desired value, its row, actual value, its row (e.g. ``overshoot_pos_mm``,
    ``overshoot_pos_row``, ``overshoot_actual_pos_mm``, ``overshoot_actual_pos_row``)."""
    unit = ROW_GROUPS[group][1].replace("/", "_")
    suffix = f"_{unit}" if unit else ""
    return (f"overshoot_{group}{suffix}", f"overshoot_{group}_row", f"overshoot_actual_{group}{suffix}",
            f"overshoot_actual_{group}_row")


def overshoot_schema(group: str) -> dict[str, dict[str, str]]:
    """Unit and meaning of a group's four overshoot columns."""
    _, unit, _, rows = ROW_GROUPS[group]
    des, des_row, act, act_row = overshoot_columns(group)
    what = ("deepest penetration over the {}, on the {}: the largest h above the row's tolerance (1e-9 in its SI "
            "unit unless the row sets another; 0 if h never exceeds it)" + (" (each row in its own unit)"
                                                                            if not unit else ""))
    return {des: {"unit": unit, "meaning": what.format(rows, "desired (filtered) trajectory")},
            des_row: {"unit": "", "meaning": f"the row that gives {des} (empty if none is violated)"},
            act: {"unit": unit, "meaning": what.format(rows, "tracking robot's trajectory")},
            act_row: {"unit": "", "meaning": f"the row that gives {act} (empty if none is violated)"}}


def schema() -> dict[str, dict[str, str]]:
    """Unit and meaning of every key a bench row can have (:data:`SCHEMA`; every group of rows' overshoot and
    ``max_unmet``; every group of inputs' command columns; and for each metric ``m`` of a summary of episodes
    ``m_mean`` and ``m_ci95``)."""
    out = dict(SCHEMA)
    for g in ROW_GROUPS:
        out.update(overshoot_schema(g))
        out.update(max_unmet_schema(g))
    for g in INPUT_GROUPS:
        out.update(command_schema(g))
    for name, entry in list(out.items()):
        if _statistic(name):
            unit = entry["unit"]
            out[f"{name}_mean"] = {"unit": unit, "meaning": f"mean over the episodes of: {entry['meaning']}"}
            out[f"{name}_ci95"] = {"unit": unit, "meaning": "half-width of the 95 % Student-t confidence interval "
                                                            f"of {name}_mean (NaN for 1 episode)"}
    return out


PER_RUN = "per run (scenario x law x backend)"

SUMMARY_TITLE = (f"summary, {PER_RUN}: does it chatter (switches), does it leave the set (overshoot, violation "
                 "time), how fast (step time), flagged steps")
"""The title of the default ``bench`` table (:func:`summary_columns`)."""


def _keys(rows: Sequence[dict]) -> list[str]:
    """The key columns of ``rows``: scenario, law, backend, and ``engine`` and ``perturbation`` when rows have
    them (rows of a report written before the engine was recorded have none)."""
    optional = ("engine", "perturbation")
    return [k for k in (*_KEYS, "perturbation") if k not in optional or any(k in r for r in rows)]


def columns(rows: Sequence[dict]) -> dict[str, list[str]]:
    """The full human tables for ``rows``, as :func:`~safetyfilter.report.render`'s sections, each titled with
    what it holds: chattering and violation time; per group of inputs present in ``rows``
    (:data:`~safetyfilter.systems.base.INPUT_GROUPS`) the command's total variation, high-frequency content and
    intervention on those inputs; step times and statuses; and per group of rows present (:data:`ROW_GROUPS`)
    its overshoot (the deepest penetration of the desired and of the actual trajectory, each with its row); all
    keyed by scenario, law, backend and engine."""
    keys = _keys(rows)
    episodes = ("n_episodes",) if any("n_episodes" in r for r in rows) else ()
    out = {f"chattering and time outside the set, {PER_RUN}": [*keys, *episodes, *_COMMAND]}
    for g, (unit, what) in INPUT_GROUPS.items():
        cols = command_columns(g)
        if any(c in r or f"{c}_mean" in r for c in cols for r in rows):
            units = (f" [{per_second(unit)}, {per_second(unit)}, {unit}]" if unit else " [each input in its unit]")
            out[f"the command on the {what}: total variation, high-frequency content, intervention{units}, "
                f"{PER_RUN}"] = [*keys, *cols]
    out[f"step time and statuses, {PER_RUN}"] = [*keys, *_SOLVER]
    if any("body_clearance_mm" in r or "body_clearance_mm_mean" in r for r in rows):
        out[f"the whole arm: least clearance (mm) and its row, time with a body row violated, rows, {PER_RUN}"] = [
            *keys, *_BODY]
    for g, (_, unit, _, what) in ROW_GROUPS.items():
        col = overshoot_columns(g)[0]
        if any(col in r or f"{col}_mean" in r for r in rows):
            out[f"overshoot on the {what}" + (f" [{unit}]" if unit else "") + ", desired (filtered) and actual "
                f"(tracked) trajectory, with the row, {PER_RUN}"] = [*keys, *overshoot_columns(g)]
    return out


def _overshoots(row: dict, col: str) -> bool:
    value = row.get(col, row.get(f"{col}_mean"))
    return isinstance(value, (int, float)) and value > 0


def summary_columns(rows: Sequence[dict]) -> tuple[list[str], list[str]]:
    """The columns of the default ``bench`` table, and the groups of rows it leaves out.

    Parameters
    ----------
    rows : sequence of dict
        Bench rows (:func:`run_case`) or summaries of episodes.

    Returns
    -------
    tuple of (list of str, list of str)
        The columns: scenario, law, backend, engine (unless every row has the same one: a note says which; with
        ``perturbation`` and ``n_episodes`` when rows have them),
        ``switches``, the desired trajectory's overshoot of each group of rows (:data:`ROW_GROUPS`) in which some
        run overshoots (``overshoot_pos_mm``, ...), ``violation_time``, ``step_us_median`` and ``flagged``; and
        the groups present in ``rows`` in which no run overshoots (their column would be zeros: the table says
        so under it instead).
    """
    keys = _keys(rows)
    if "engine" in keys and len({r.get("engine") for r in rows}) == 1:  # one engine for every run: said under it
        keys.remove("engine")
    episodes = ["n_episodes"] if any("n_episodes" in r for r in rows) else []
    shown, zero = [], []
    for g in ROW_GROUPS:
        col = overshoot_columns(g)[0]
        if not any(col in r or f"{col}_mean" in r for r in rows):
            continue
        (shown if any(_overshoots(r, col) for r in rows) else zero).append(g)
    cols = [*keys, *episodes, "switches", *(overshoot_columns(g)[0] for g in shown), "violation_time",
            "step_us_median", "flagged"]
    return cols, zero


def summary_notes(rows: Sequence[dict], zero: Sequence[str]) -> list[str]:
    """The lines under the default table: the groups of rows no run overshoots, the runs that failed (with their
    error), and where the full tables are."""
    out = []
    engines = {r.get("engine") for r in rows}
    if len(engines) == 1 and None not in engines:
        out.append(f"Every run on the {next(iter(engines))} engine (the engine column of the full tables).")
    if zero:
        names = [f"{overshoot_columns(g)[0]} ({ROW_GROUPS[g][3]})" for g in zero]
        out.append("Overshoot 0 in every run that has the rows, so not shown: " + "; ".join(names) + ".")
    failed = [r for r in rows if r.get("error")]
    for r in failed:
        out.append(f"failed: {r['scenario']} {r['law']} {r['backend']}"
                   + (f" {r['perturbation']}" if r.get("perturbation") else "") + f": {r['error']}")
    out.append("The full tables (the command per group of inputs, step time percentiles and statuses, every group's "
               "overshoot and its row, the settings of every scenario, law and backend): --full, --format "
               "markdown|csv|json, or --out DIR.")
    return out


@dataclass(frozen=True)
class Case:
    """One cell of the grid: names, ``options``, scenario options as sorted ``(name, value)`` pairs (the
    perturbations, a per-scenario ``duration``; they win over the grid's ``duration``), and ``engine``, the
    filter's requested engine (``"auto"``, ``"compiled"`` or ``"numpy"``; the row records the one that ran)."""

    scenario: str
    law: str
    backend: str
    options: tuple = ()
    engine: str = "auto"

    @property
    def perturbation(self) -> str | None:
        """The label of its perturbations (``none``, ``delay=2``, ...), or None if it sets none of them."""
        from .perturbations import Perturbation

        opts = dict(self.options)
        if not any(k in opts for k in ("delay", "noise", "model_error")):
            return None
        return Perturbation(opts.get("delay", 0), opts.get("noise", 0.0), opts.get("model_error", 0.0)).label()


def default_backends(include_cvxpy: bool = False) -> list[str]:
    """``analytic`` and every installed ``qp:*`` solver (and ``cvxpy:*`` when asked)."""
    return [n for n in backend_names() if n == "analytic" or n.startswith("qp:")
            or (include_cvxpy and n.startswith("cvxpy:"))]


def available(name: str) -> tuple[bool, str]:
    """Whether the scenario can run on this install, and if not why (e.g. the pip extra it needs)."""
    check = getattr(scenarios, "available", None)
    if check is not None:
        return check(name)
    try:
        scenarios.get(name)
    except ImportError as exc:
        return False, str(exc)
    return True, ""


def expand(scenario_names: Iterable[str], laws: Iterable[str], backends: Iterable[str],
           perturbations: Sequence[dict] | None = None, durations: dict | None = None,
           engine: str = "auto") -> list[Case]:
    """The grid, scenario-major (rows of one scenario together), then per law and backend each of
    ``perturbations`` (dicts of ``delay``, ``noise``, ``model_error``; ``{}`` is the plain run; each case of
    such a grid names its perturbation). ``durations``: a duration per scenario (s), as case options. ``engine``:
    every case's requested engine (:attr:`Case.engine`)."""
    laws, backends = list(laws), list(backends)
    perts = [None] if perturbations is None else [
        {"delay": 0, "noise": 0.0, "model_error": 0.0, **dict(p)} for p in perturbations]
    cases = []
    for s in scenario_names:
        base = {"duration": durations[s]} if durations and s in durations else {}
        for law in laws:
            for b in backends:
                cases += [Case(s, law, b, tuple(sorted({**base, **(p or {})}.items())), engine) for p in perts]
    return cases


def scenario_options(name: str, seed: int | None, duration: float | None) -> dict:
    """The grid's ``seed`` and ``duration`` as options of scenario ``name``, each only if its factory takes it
    (a scenario without random parts has no seed; the header says which seed ran)."""
    accepted = inspect.signature(scenarios.registry._factory(name)).parameters
    options = {}
    if seed is not None and "seed" in accepted:
        options["seed"] = seed
    if duration is not None and "duration" in accepted:
        options["duration"] = duration
    return options


def run_cell(scenario: str, law: str, backend: str, options: dict | None = None, *,
             law_params: dict | None = None, backend_options: dict | None = None,
             engine: str = "auto") -> tuple[object, dict]:
    """Build one cell of the grid (scenario, law, backend, options), simulate it and measure it: what
    ``safetyfilter bench`` does for each cell and ``safetyfilter run`` for one.

    Parameters
    ----------
    scenario, law, backend
        Registered names (``safetyfilter list``).
    options
        Keyword arguments of the scenario's factory (``duration``, ``seed``, ``plant_kind``, ...); an option
        the factory does not take raises (the bench passes only those it takes: :func:`scenario_options`).
    law_params, backend_options
        Options of the law and of the backend (``sweep --param``), passed to
        :func:`~safetyfilter.simulate` (strict there: an option the law or backend does not take raises).
    engine
        The filter's engine: ``"auto"`` (default), ``"compiled"`` or ``"numpy"`` (``safetyfilter.engine``).

    Returns
    -------
    ``(trajectory, row)``: the :class:`~safetyfilter.harness.Trajectory` and its row, with the names, ``engine`` (the
    engine that ran, ``trajectory.meta["engine"]``), every metric of
    :func:`~safetyfilter.harness.metrics.evaluate` but the unit-mixing :data:`MIXED_UNITS`, the overshoot and the
    largest miss of a bound per group of rows (:func:`overshoot_columns`, :func:`max_unmet_column`), the command's
    metrics per group of inputs (:func:`command_columns`), ``overshoot_rows``, ``steps`` and ``statuses``; units
    in :func:`schema`.

    Raises
    ------
    ValueError, TypeError, ImportError
        From the scenario, law or backend (an unknown name, a bad option, a missing extra); a
        ``safetyfilter.ConfigurationError`` (a ``ValueError``) for an unknown ``engine`` or ``"compiled"`` with a
        part the compiled core does not run.
    """
    from .simulation import simulate

    row: dict = {"scenario": scenario, "law": law, "backend": backend}
    scen = scenarios.get(scenario, **dict(options or {}))
    with warnings.catch_warnings():  # qpsolvers warns on every inexact SCS exit; the statuses say it
        warnings.filterwarnings("ignore", category=UserWarning, module=r"qpsolvers\.")
        traj = simulate(scen, law=law, backend=backend, law_params=law_params, backend_options=backend_options,
                        engine=engine)
    row["engine"] = traj.meta["engine"]
    row.update({k: v for k, v in evaluate(traj).items() if k not in MIXED_UNITS})
    for g, values in command_by_group(traj).items():
        row.update(zip(command_columns(g), (values[name] for name in COMMAND_METRICS), strict=True))
    for g, entry in overshoot_by_group(traj).items():
        des, des_row, act, act_row = overshoot_columns(g)
        scale = ROW_GROUPS[g][2]
        row[des], row[des_row] = entry["desired"][0] * scale, entry["desired"][1]
        row[act], row[act_row] = entry["actual"][0] * scale, entry["actual"][1]
    for g, value in max_unmet_by_group(traj).items():
        row[max_unmet_column(g)] = value
    row["overshoot_rows"] = {label: d for label, (d, _) in overshoot_by_row(traj).items() if d > 0}
    row["n_rows"] = len(traj.labels)
    row.update(body_columns(traj))
    row["steps"] = traj.steps
    counts = traj.status_counts()
    row["statuses"] = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
    row["flagged"] = sum(v for k, v in counts.items() if str(k) not in ("ok", "corrected"))
    row["error"] = ""
    return traj, row


def body_columns(traj) -> dict:
    """A run's whole-arm columns (:func:`~safetyfilter.harness.metrics.body_summary`,
    :func:`~safetyfilter.harness.metrics.body_clearance_by_group`): ``body_rows``, ``body_clearance_mm`` and its
    row, ``body_violation_time``, and the per-link and per-constraint least clearances (mm) as dicts; empty for a
    run without whole-arm rows (their penetration is the ``body`` group's overshoot column)."""
    summary = body_summary(traj)
    if not summary:
        return {}
    return {"body_rows": summary["body_rows"], "body_clearance_mm": summary["body_clearance"] * 1e3,
            "body_clearance_row": summary["body_clearance_row"],
            "body_violation_time": summary["body_violation_time"],
            "body_clearance_links": {g: v["clearance"] * 1e3 for g, v in body_clearance_by_group(traj).items()},
            "body_clearance_constraints": {g: v["clearance"] * 1e3
                                           for g, v in body_clearance_by_group(traj, by="constraint").items()}}


def run_case(case: Case, seed: int | None = None, duration: float | None = None,
             episode: int | None = None) -> dict:
    """:func:`run_cell`'s row for one case of the grid, plus ``wall_s`` (and ``perturbation`` if the case sets
    one); ``error`` is empty, or what went wrong (the metrics are then NaN: a failed run is a row of the
    report, not a crash of the grid). ``episode`` (0-based): run episode ``episode`` of the case with the seed
    ``base + episode`` (``base``: ``seed``, or the scenario's default; see :mod:`safetyfilter.harness.episodes`), and
    say so in the row's ``episode`` and ``seed``."""
    from .episodes import default_seed, episode_seed

    t0 = time.perf_counter()
    extra = dict(case.options)
    if episode is not None:
        seed = episode_seed(default_seed(case.scenario) if seed is None else seed, episode)
        if extra.get("noise"):
            extra["noise_seed"] = seed
    try:
        options = {**scenario_options(case.scenario, seed, duration), **extra}
        _, row = run_cell(case.scenario, case.law, case.backend, options, engine=case.engine)
    except Exception as exc:
        row = {"scenario": case.scenario, "law": case.law, "backend": case.backend, "engine": case.engine}
        row.update({name: math.nan for name in METRIC_NAMES if name not in MIXED_UNITS})
        row["overshoot_rows"] = {}
        row["error"] = f"{type(exc).__name__}: {exc}"
    if case.perturbation is not None:
        row = {**{k: row.pop(k) for k in _KEYS}, "perturbation": case.perturbation, **row}
    if episode is not None:
        row["episode"], row["seed"] = episode, seed
    row["wall_s"] = time.perf_counter() - t0
    return row


@contextmanager
def quiet_stdout():
    """Send file descriptor 1 to the null device while solvers run: some print from C (HiGHS's banner), and
    the report on stdout must stay machine-readable."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.close(devnull)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


class GridInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run_grid`: ``rows`` holds the rows that finished (grid order), ``total`` the cases.
    A ``KeyboardInterrupt``, so code that does not know it still stops."""

    def __init__(self, rows: list[dict], total: int) -> None:
        super().__init__(f"interrupted after {len(rows)} of {total} runs")
        self.rows, self.total = rows, total


def _run_case_task(item: tuple) -> dict:
    return run_case(*item)


def run_grid(cases: Sequence[Case], jobs: int = 1, seed: int | None = None, duration: float | None = None,
             progress: Callable[[int, int], None] | None = None, scheduler: str | None = None,
             episodes: int | Sequence[int] | None = None) -> list[dict]:
    """Every case, in order, on :class:`~safetyfilter.harness.executor.Executor`: ``jobs`` worker processes of a local
    Dask cluster (1: in this process) or the Dask cluster at ``scheduler``. ``progress(done, total)`` counts runs.
    ``episodes``: run each case that many times (episode ``i`` with seed ``base + i``, each a task of its own) and
    return per case the summary of :func:`safetyfilter.harness.episodes.summarize` (``None``: one plain run per
    case); a sequence: one count per case (a suite's ``scenario_episodes``).

    Raises
    ------
    ValueError
        ``jobs`` < 1, ``episodes`` < 1 or a bad ``scheduler`` address.
    GridInterrupted
        On Ctrl-C, with the rows that finished (the workers are stopped first; with episodes: the runs).
    """
    from .episodes import summarize
    from .executor import Executor

    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    per_case = [episodes] * len(cases) if episodes is None or isinstance(episodes, int) else list(episodes)
    if len(per_case) != len(cases):
        raise ValueError(f"episodes: give one count per case ({len(cases)}), got {len(per_case)}")
    for count in per_case:
        if count is not None and (isinstance(count, bool) or not isinstance(count, int) or count < 1):
            raise ValueError(f"episodes must be an integer >= 1, got {count!r}")
    if None in per_case and episodes is not None:
        raise ValueError("episodes: a count per case, each an integer >= 1 (None only for the whole grid)")
    tasks = [(c, e) for c in range(len(cases)) for e in ([None] if episodes is None else range(per_case[c]))]
    rows: list[dict | None] = [None] * len(tasks)
    done = 0
    try:
        with Executor(jobs, scheduler) as ex:
            for outcome in ex.run(_run_case_task, [(cases[c], seed, duration, e) for c, e in tasks]):
                if outcome.ok:
                    rows[outcome.index] = outcome.value
                else:  # the executor lost the run (its worker died): a row with the error, like a failed run
                    case = cases[tasks[outcome.index][0]]
                    rows[outcome.index] = {"scenario": case.scenario, "law": case.law, "backend": case.backend,
                                           "engine": case.engine,
                                           **({"perturbation": case.perturbation} if case.perturbation else {}),
                                           **{n: math.nan for n in METRIC_NAMES if n not in MIXED_UNITS},
                                           "overshoot_rows": {}, "error": outcome.error, "wall_s": math.nan}
                    if tasks[outcome.index][1] is not None:
                        rows[outcome.index].update(episode=tasks[outcome.index][1], seed=None)
                done += 1
                if progress:
                    progress(done, len(tasks))
    except KeyboardInterrupt:
        raise GridInterrupted([r for r in rows if r is not None], len(tasks)) from None
    if episodes is None:
        return rows
    starts = [sum(per_case[:c]) for c in range(len(cases) + 1)]
    return [summarize(rows[starts[c]:starts[c + 1]]) for c in range(len(cases))]


def header(cases: Sequence[Case], jobs: int, seed: int | None, duration: float | None, wall: float,
           skipped: Sequence[str] = (), episodes: int | dict | None = None) -> dict:
    """What a report must say so that two can be compared: machine, versions, settings, jobs. ``episodes``: per
    cell, or a dict of them per scenario."""
    env = report.environment()
    scen_names = list(dict.fromkeys(c.scenario for c in cases))
    law_names = list(dict.fromkeys(c.law for c in cases))
    back_names = list(dict.fromkeys(c.backend for c in cases))
    out = {**env, "runs": f"{len(cases)} ({len(scen_names)} scenarios x {len(law_names)} laws x "
                          f"{len(back_names)} backends) in {wall:.1f} s"}
    out["jobs"] = (f"{jobs} worker process(es)" + (" (timings contend for the cores: quote timings from --jobs 1)"
                                                   if jobs > 1 else ""))
    engines = list(dict.fromkeys(c.engine for c in cases))
    out["engine"] = (f"requested {', '.join(engines) or 'auto'} (the engine column: the one that ran each run; "
                     "safetyfilter.engine)")
    if seed is not None:
        out["seed"] = seed
    if duration is not None:
        out["duration override"] = f"{duration:g} s"
    perts = list(dict.fromkeys(c.perturbation for c in cases if c.perturbation is not None))
    if perts:
        out["perturbations"] = ", ".join(perts) + " (safetyfilter.harness.perturbations)"
    durations = {c.scenario: dict(c.options)["duration"] for c in cases if "duration" in dict(c.options)}
    if durations and duration is None:
        out["durations"] = ", ".join(f"{k} {v:g} s" for k, v in durations.items())
    if episodes is not None and not isinstance(episodes, int):  # a count per scenario
        counts = dict(episodes)
        episodes = ", ".join(f"{k} {v}" for k, v in counts.items()) if len(set(counts.values())) > 1 else \
            next(iter(counts.values()), 1)
    if episodes is not None:
        out["episodes"] = (f"{episodes} per cell, episode i with seed base + i (base: "
                           f"{seed if seed is not None else 'each scenario default'}); tables: mean ± 95 % "
                           "Student-t half-width")
    for name in scen_names:
        try:
            d = scenarios.get(name, **scenario_options(name, seed, duration)).describe()
        except Exception:
            continue
        out[f"scenario {name}"] = {k: v for k, v in d.items() if k != "scenario"}
    for law in law_names:
        out[f"law {law}"] = make_law(law, 1e-3).describe() | {"dt": "the scenario's"} if law != "conventional" \
            else {"law": "conventional", "dt": "none (continuous time)"}
    for name in back_names:
        try:
            out[f"backend {name}"] = make_backend(name).describe()
        except Exception as exc:
            out[f"backend {name}"] = f"unavailable: {exc}"
    if skipped:
        out["skipped"] = "; ".join(skipped)
    return out


SUMMARY_HEADER_SKIP = ("scenario ", "law ", "backend ")
"""Header keys the default table leaves to the full output: the settings of every scenario, law and backend."""


def render(rows: Sequence[dict], head: dict, fmt: str, title: str = "safetyfilter bench",
           per_episode: bool = False, full: bool = True) -> str:
    """The report of ``rows`` in ``fmt`` (see :func:`~safetyfilter.report.render`).

    Parameters
    ----------
    rows : sequence of dict
        The grid's rows (:func:`run_grid`).
    head : dict
        The header (:func:`header`).
    fmt : str
        ``table``, ``markdown``, ``csv`` or ``json``.
    title : str
        The report's first line.
    per_episode : bool
        ``csv`` of summaries of episodes: one line per episode instead of one per cell.
    full : bool
        ``True``: the human formats show every table of :func:`columns` with their legend. ``False`` (the
        ``table`` format only; the others are always full): one table, :func:`summary_columns`, titled
        :data:`SUMMARY_TITLE`, under a header without the settings of every scenario, law and backend
        (:data:`SUMMARY_HEADER_SKIP`), with its legend and :func:`summary_notes`.

    Returns
    -------
    str
        The text. Rows that summarize episodes show ``mean ± ci95`` in the human tables; the CSV has their
        ``_mean`` and ``_ci95`` columns, or with ``per_episode`` one line per episode; the JSON carries
        :func:`schema` as ``columns`` and always the episodes' rows.
    """
    from .episodes import display

    summaries = any("n_episodes" in r for r in rows)
    if not full and fmt == "table":
        cols, zero = summary_columns(rows)
        shown = [display(r) for r in rows] if summaries else list(rows)
        short = {k: v for k, v in head.items() if not k.startswith(SUMMARY_HEADER_SKIP)}
        text = report.render(shown, {SUMMARY_TITLE: cols}, fmt, header=short, title=title, schema=schema())
        notes = [wrapped for line in summary_notes(rows, zero) for wrapped in textwrap.wrap(line, report.TABLE_WIDTH)]
        return text + "\n" + "\n".join(notes) + "\n"
    if summaries and fmt in ("table", "markdown"):
        shown = [display(r) for r in rows]
        return report.render(shown, columns(shown), fmt, header=head, title=title, schema=schema())
    if summaries and fmt == "csv":
        rows = [e for r in rows for e in r["episodes"]] if per_episode else \
            [{k: v for k, v in r.items() if k != "episodes"} for r in rows]
    return report.render(rows, columns(rows), fmt, header=head, title=title, schema=schema())


def schema_csv(rows: Sequence[dict]) -> str:
    """``column,unit,meaning`` for every key of ``rows`` (the CSV report's sidecar)."""
    import csv
    import io

    sch = schema()
    keys = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(("column", "unit", "meaning"))
    writer.writerows((k, sch[k]["unit"], sch[k]["meaning"]) for k in keys if k in sch)
    return buf.getvalue()


def write_outputs(rows: Sequence[dict], head: dict, out_dir: str | Path, name: str) -> list[Path]:
    """``<name>.md`` (with the header and the legend), ``<name>.csv``, ``<name>.columns.csv`` (the CSV's
    schema: column, unit, meaning) and ``<name>.json`` (header, schema and rows) in ``out_dir``; each file is
    written whole or not at all (``safetyfilter.harness.files.write_atomic``): an ``OSError`` (a full disk)
    leaves no partial file."""
    from .files import write_atomic

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for fmt, ext in (("markdown", "md"), ("csv", "csv"), ("json", "json")):
        path = out / f"{name}.{ext}"
        write_atomic(path, render(rows, head, fmt, title=f"safetyfilter bench: {name}"))
        paths.append(path)
    path = out / f"{name}.columns.csv"
    write_atomic(path, schema_csv(rows))
    paths.insert(2, path)
    return paths


QP_FIGURES = ("overconstrained", "saturation")
"""Scenarios whose figure shows a QP backend: they exist for what only a QP does (more active rows than inputs;
input bounds it holds, with slack when braking in time is infeasible)."""


def figure_backend(scenario: str, backends: Sequence[str]) -> tuple[str, str]:
    """The backend of a scenario's figure among the selected ``backends``, and a note (empty, or why it is not
    the one the scenario is for): a QP (``qp:daqp`` first) for :data:`QP_FIGURES`, else the first selected."""
    if scenario not in QP_FIGURES:
        return backends[0], ""
    qps = [b for b in backends if b.startswith(("qp:", "cvxpy:"))]
    if not qps:
        return backends[0], (f"figure of {scenario} with {backends[0]}: no QP backend selected (the scenario is "
                             "about what a QP does)")
    return ("qp:daqp" if "qp:daqp" in qps else qps[0]), ""


def plot_scenario(scenario: str, laws: Sequence[str], backend: str, path: str | Path, seed: int | None = None,
                  duration: float | None = None, engine: str = "auto") -> str:
    """A figure comparing the laws on one scenario (one backend, the filter's ``engine``); returns the path
    written, or a line saying why there is none (a figure that fails is reported, not a crash of the bench)."""
    from .plotting import plot_comparison
    from .simulation import simulate

    try:
        runs = {}
        for law in laws:
            scen = scenarios.get(scenario, **scenario_options(scenario, seed, duration))
            runs[law] = simulate(scen, law=law, backend=backend, engine=engine)
        plot_comparison(runs, path, title=f"{scenario}: laws compared (backend {backend})")
    except Exception as exc:
        return f"no figure for {scenario}: {type(exc).__name__}: {exc}"
    return str(path)


def plot_scenarios(scenario_names: Sequence[str], laws: Sequence[str], backends: Sequence[str],
                   out_dir: str | Path, jobs: int = 1, seed: int | None = None,
                   duration: float | None = None, engine: str = "auto") -> list[str]:
    """A figure per scenario (``<out_dir>/<scenario>.png``), each with :func:`figure_backend`; returns per
    scenario the path written or why there is none, and the notes of :func:`figure_backend`."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    chosen = [figure_backend(s, backends) for s in scenario_names]
    notes = [note for _, note in chosen if note]
    args = [(s, laws, b, out / f"{s}.png", seed, duration, engine)
            for s, (b, _) in zip(scenario_names, chosen, strict=True)]
    from .executor import Executor

    done: list[str] = [""] * len(args)
    with Executor(min(jobs, max(1, len(args)))) as ex:
        for outcome in ex.run(_plot_task, args):
            done[outcome.index] = outcome.value if outcome.ok else f"no figure for {args[outcome.index][0]}: " \
                                                                     f"{outcome.error}"
    return done + notes


def _plot_task(item: tuple) -> str:
    return plot_scenario(*item)


def resolve(suite: Suite, scenario_names: Sequence[str] | None, laws: Sequence[str] | None,
            backends: Sequence[str] | None) -> tuple[list[str], list[str], list[str]]:
    """The selection: command-line choices win over the suite's; names are checked (``ValueError`` naming the
    bad value and the valid choices)."""
    known = scenarios.names()
    scen = list(scenario_names or suite.scenarios or [s for s in known if s not in suite.exclude])
    for s in scen:
        if s not in known:
            raise ValueError(f"unknown scenario {s!r}; choose one of {', '.join(known)}")
    law_list = list(laws or suite.laws)
    for law in law_list:
        if law not in LAW_NAMES:
            raise ValueError(f"unknown law {law!r}; choose one of {', '.join(LAW_NAMES)}")
    back = list(backends or suite.backends or default_backends())
    for b in back:
        try:
            make_backend(b)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"backend {b!r}: {exc}") from exc
        except ImportError as exc:
            raise ImportError(f"backend {b!r}: {exc}") from exc
    return scen, law_list, back


def suite(name: str) -> Suite:
    try:
        return SUITES[name]
    except KeyError:
        raise ValueError(f"unknown suite {name!r}; choose one of {', '.join(SUITES)}") from None


def progress_bar(total: int):
    """A progress bar on the terminal (stderr), or ``None`` when stderr is not one."""
    if not sys.stderr.isatty():
        return None, None
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(TextColumn("bench"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                   console=Console(stderr=True), transient=True)
    task = bar.add_task("runs", total=total)
    return bar, lambda done, _total: bar.update(task, completed=done)
