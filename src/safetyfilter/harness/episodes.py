"""Episodes with error bars: a cell of the benchmark run N times with fresh random parts, and its statistics.

Episode ``i`` (0-based) of a cell uses the seed ``base_seed + i``, where ``base_seed`` is the grid's ``seed``
(``bench --seed``) or, without one, the scenario's default seed (``paper-exp``: 0, ``panda-box``: 36; 0 for a
scenario without random parts). The seed goes to the scenario's ``seed`` option if it takes one (the person's
pushes of ``paper-exp`` and ``panda-box`` are drawn anew) and to ``noise_seed`` in a noisy cell (the
measurement noise is drawn anew); a scenario without random parts and without noise repeats the same run, and
its interval is zero.

Each metric ``m`` of the cell is reported as ``m_mean`` (the sample mean over the episodes) and ``m_ci95``,
the half-width of the 95 % confidence interval of the mean under Student's t: ``t.ppf(0.975, N - 1) * s /
sqrt(N)`` with the sample standard deviation ``s`` (``ddof = 1``). With ``N = 1`` there is no spread to
estimate: ``m_ci95`` is NaN (``null`` in JSON, empty in CSV, ``-`` in the tables). The per-episode rows stay in
the cell's ``episodes`` list (JSON), or one CSV line each with ``bench --per-episode``.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence

import numpy as np

KEYS = ("scenario", "law", "backend", "perturbation")
"""The keys that name a cell (``perturbation`` only in grids that have perturbations)."""

NOT_STATISTICS = ("wall_s", "episode", "seed")
"""Numeric keys of an episode's row that are not metrics (``wall_s`` is summed over the episodes instead)."""


def confidence95(values: Sequence[float]) -> tuple[float, float]:
    """``(mean, half_width)`` of the 95 % Student-t confidence interval of the mean of ``values``.

    Parameters
    ----------
    values
        The samples (at least one). A NaN (a failed episode) makes both NaN.

    Returns
    -------
    tuple of float
        The sample mean and ``scipy.stats.t.ppf(0.975, N - 1) * std(values, ddof=1) / sqrt(N)``; the
        half-width is NaN for a single sample.

    Raises
    ------
    ValueError
        For no samples.
    """
    from scipy import stats

    x = np.asarray(values, dtype=float).ravel()
    if x.size == 0:
        raise ValueError("confidence95 needs at least one value, got none")
    mean = float(x.mean())
    if x.size == 1:
        return mean, math.nan
    half = float(stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return mean, half


def episode_seed(base_seed: int, episode: int) -> int:
    """The seed of episode ``episode`` (0-based): ``base_seed + episode``.

    Parameters
    ----------
    base_seed
        The grid's seed, or the scenario's default (:func:`default_seed`).
    episode
        The episode's index (0-based).

    Returns
    -------
    int
        ``base_seed + episode``.
    """
    return int(base_seed) + int(episode)


def default_seed(scenario: str) -> int:
    """The seed the scenario runs with when none is given (its factory's default; 0 if it has none).

    Parameters
    ----------
    scenario
        A registered scenario name.

    Returns
    -------
    int
        The default of its factory's ``seed`` option, or 0 for a scenario without one (or a default of ``None``).

    Raises
    ------
    ValueError
        For an unknown scenario name.
    """
    import inspect

    from . import scenarios

    param = inspect.signature(scenarios.registry._factory(scenario)).parameters.get("seed")
    if param is None or param.default is inspect.Parameter.empty or param.default is None:
        return 0
    return int(param.default)


def _numeric(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def summarize(rows: Sequence[dict]) -> dict:
    """One cell's summary of its episodes' rows (as ``safetyfilter.bench.run_cell`` makes them).

    Parameters
    ----------
    rows
        The episodes of one cell, in episode order, each with ``episode`` and ``seed``.

    Returns
    -------
    dict
        The cell's keys (:data:`KEYS` present in the rows), ``n_episodes``, ``seeds``; per numeric metric ``m``
        ``m_mean`` and ``m_ci95`` (:func:`confidence95`); a text column (e.g. an overshoot's row) as its most
        frequent value; ``engine`` each engine of the episodes (comma-separated, in order; one when they agree);
        ``wall_s`` summed; ``error`` empty or ``"k of N episodes failed: <first error>"``; and
        ``episodes``, the rows themselves.

    Raises
    ------
    ValueError
        For no rows, or rows of different cells.
    """
    if not rows:
        raise ValueError("summarize needs the rows of at least one episode")
    keys = [k for k in KEYS if k in rows[0]]
    for r in rows:
        if any(r.get(k) != rows[0][k] for k in keys):
            raise ValueError(f"summarize: rows of different cells: {[r.get(k) for k in keys]} and "
                             f"{[rows[0][k] for k in keys]}")
    out: dict = {k: rows[0][k] for k in keys}
    if any("engine" in r for r in rows):  # each engine that ran an episode (one, unless the episodes differ)
        out["engine"] = ", ".join(dict.fromkeys(str(r.get("engine", "")) for r in rows))
    out["n_episodes"] = len(rows)
    out["seeds"] = [r.get("seed") for r in rows]
    names = list(dict.fromkeys(k for r in rows for k in r))
    for name in names:
        if name in keys or name in NOT_STATISTICS or name in ("error", "statuses", "overshoot_rows",
                                                                 "body_clearance_links", "body_clearance_constraints"):
            continue
        if name == "engine":
            continue
        values = [r.get(name) for r in rows]
        if all(_numeric(v) for v in values):
            out[f"{name}_mean"], out[f"{name}_ci95"] = confidence95(values)
        elif all(isinstance(v, str) for v in values):
            found = [v for v in values if v]
            out[name] = Counter(found).most_common(1)[0][0] if found else ""
        else:  # a failed episode has NaN metrics, missing text: statistics over nothing would mislead
            nums = [v if _numeric(v) else math.nan for v in values]
            out[f"{name}_mean"], out[f"{name}_ci95"] = confidence95(nums)
    out["wall_s"] = float(sum(r.get("wall_s", 0.0) for r in rows))
    failed = [r for r in rows if r.get("error")]
    out["error"] = f"{len(failed)} of {len(rows)} episodes failed: {failed[0]['error']}" if failed else ""
    out["episodes"] = list(rows)
    return out


def display(row: dict) -> dict:
    """A summary row for the human tables: each metric ``m`` as the text ``mean ± ci95`` (``mean`` alone for
    a single episode), under the metric's own name.

    Parameters
    ----------
    row
        A cell's summary, as :func:`summarize` returns it.

    Returns
    -------
    dict
        The row without its ``*_mean``, ``*_ci95`` and ``episodes`` entries, each metric as formatted text.
    """
    out = {k: v for k, v in row.items() if not k.endswith(("_mean", "_ci95")) and k != "episodes"}
    from .report import format_value

    for key, mean in row.items():
        if key.endswith("_mean"):
            name = key[:-5]
            ci = row.get(f"{name}_ci95", math.nan)
            out[name] = format_value(mean) if ci is None or math.isnan(ci) else \
                f"{format_value(mean)} ± {format_value(ci)}"
    return out


def run_episodes(scenario: str, law: str, backend: str, episodes: int, seed: int | None = None,
                 options: dict | None = None) -> list[dict]:
    """Run one cell ``episodes`` times (in this process) and return the episodes' rows (see the module
    docstring for the seeds); :func:`summarize` turns them into the cell's statistics.

    Parameters
    ----------
    scenario, law, backend
        Registered names.
    episodes
        How many (>= 1).
    seed
        The base seed (default: the scenario's own, :func:`default_seed`).
    options
        Further scenario options (``duration``, ``delay``, ``noise``, ``model_error``, ``plant_kind``, ...).

    Returns
    -------
    list of dict
        One row per episode (``safetyfilter.bench.run_cell``'s, with ``episode``, ``seed`` and ``wall_s``).

    Raises
    ------
    ValueError
        For ``episodes < 1``; an episode that fails is a row with its ``error``.
    """
    from .bench import Case, run_case

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    case = Case(scenario, law, backend, tuple(sorted((options or {}).items())))
    return [run_case(case, seed, None, episode=i) for i in range(episodes)]
