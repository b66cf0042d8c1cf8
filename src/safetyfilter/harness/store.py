"""The results store of ``safetyfilter sweep``: one SQLite file, one row per run, written as each run finishes.

A row is keyed by the run's identity (scenario, law, backend, its parameters and its seed: :func:`run_key`), so
the same run is never stored twice and a sweep can be resumed: the runs whose key is in the store are done.
Each row carries the package version that produced it and :data:`SCHEMA_VERSION`. The file is in WAL mode and
every run is committed on its own, so a crash, a killed process or Ctrl-C loses at most the runs in flight; only
the process that drives the sweep writes (workers return their results to it).

Statuses: ``ok`` (the run's metrics), ``failed`` (the run raised: its ``error``; a resume does not retry it
unless asked), ``lost`` (the executor lost the run, e.g. its worker was killed too often: a resume runs it again).
"""

from __future__ import annotations

import csv
import datetime as _dt
import json
import math
import sqlite3
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..errors import ConfigurationError
from .report import to_json

SCHEMA_VERSION = 2
"""Version of the store's tables and of the metrics a run's row carries; a store of another version is refused
(not silently reinterpreted). 2: the command's metrics per group of inputs of one unit (``tv_u_lin``,
``tv_u_rot``, ``tv_u_joint``, ...) and ``max_unmet`` per group of rows, instead of sums over units."""

STATUSES = ("ok", "failed", "lost")
"""The ``status`` of a stored run (see the module docstring)."""

KEY_COLUMNS = ("scenario", "law", "backend", "seed")
"""The identity of a run besides its parameters (the columns named ``<target>.<name>``, e.g. ``law.n``)."""

_TABLE = """CREATE TABLE IF NOT EXISTS runs (
    key TEXT PRIMARY KEY,
    scenario TEXT NOT NULL, law TEXT NOT NULL, backend TEXT NOT NULL,
    params TEXT NOT NULL, seed INTEGER,
    status TEXT NOT NULL, error TEXT NOT NULL, metrics TEXT NOT NULL, wall_s REAL,
    version TEXT NOT NULL, schema_version INTEGER NOT NULL, finished_at TEXT NOT NULL)"""


def run_key(scenario: str, law: str, backend: str, params: Mapping[str, Any], seed: int | None) -> str:
    """The key of a run: canonical JSON of its identity (parameters sorted by name).

    Parameters
    ----------
    scenario, law, backend : str
        The run's scenario, law and backend names.
    params : dict
        Its parameters (``law.n``, ``scenario.duration``, ...) to JSON-serializable values.
    seed : int or None
        Its seed.

    Returns
    -------
    str
        The same string for the same identity, whatever the order of ``params``.

    Raises
    ------
    TypeError
        A parameter value that JSON cannot serialize.
    """
    return json.dumps({"scenario": scenario, "law": law, "backend": backend, "params": dict(sorted(params.items())),
                       "seed": seed}, sort_keys=True, separators=(",", ":"))


def _version() -> str:
    from .. import __version__

    return __version__


class ResultStore:
    """An open results store (a context manager; :meth:`close` on exit).

    Parameters
    ----------
    path : str or pathlib.Path
        The SQLite file; created with its parent directories if missing.

    Attributes
    ----------
    path : pathlib.Path
        The SQLite file.

    Raises
    ------
    ValueError
        The file is not a results store of this :data:`SCHEMA_VERSION` (another SQLite file, another version,
        or not SQLite at all).
    OSError
        The file cannot be created or opened.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._db = sqlite3.connect(self.path, isolation_level=None)  # autocommit: every put commits
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")  # WAL + NORMAL: a committed run survives a crash
            tables = {r[0] for r in self._db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        except sqlite3.DatabaseError as exc:
            raise ConfigurationError(f"path {self.path}: not a SQLite results store ({exc})") from exc
        if tables and not {"runs", "meta"} <= tables:
            self._db.close()
            raise ConfigurationError(f"path {self.path}: a SQLite file without the tables of a results store "
                             f"(it has {sorted(tables)}); choose another path")
        self._db.execute(_TABLE)
        self._db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
        self._db.execute("INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
        found = int(self._db.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()[0])
        if found != SCHEMA_VERSION:
            self._db.close()
            raise ConfigurationError(f"path {self.path}: schema version {found}, this safetyfilter reads version "
                             f"{SCHEMA_VERSION}; export it with the version that wrote it, or choose another path")

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Close the file (every run is committed already)."""
        self._db.close()

    def __len__(self) -> int:
        return self._db.execute("SELECT COUNT(*) FROM runs").fetchone()[0]

    def statuses(self) -> dict[str, str]:
        """``{key: status}`` of every stored run.

        Returns
        -------
        dict
            :func:`run_key` to one of :data:`STATUSES`.
        """
        return dict(self._db.execute("SELECT key, status FROM runs"))

    def put(self, key: str, identity: Mapping[str, Any], status: str, error: str = "",
            metrics: Mapping[str, Any] | None = None, wall_s: float | None = None) -> None:
        """Store one run and commit (a run stored again under its key replaces the old row).

        Parameters
        ----------
        key : str
            :func:`run_key` of the run.
        identity : dict
            ``scenario``, ``law``, ``backend``, ``params`` (a mapping) and ``seed``.
        status : str
            One of :data:`STATUSES`.
        error : str
            Why the run failed or was lost (empty for ``ok``).
        metrics : dict, optional
            The run's measurements (JSON-serializable, numpy scalars and arrays included; NaN allowed).
        wall_s : float, optional
            Wall time of the run in seconds.

        Raises
        ------
        ValueError
            An unknown ``status``.
        KeyError
            ``identity`` lacks one of its five entries.
        TypeError
            A parameter or metric that JSON cannot serialize.
        """
        if status not in STATUSES:
            raise ValueError(f"status must be one of {', '.join(STATUSES)}, got {status!r}")
        now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="microseconds")
        self._db.execute(
            "INSERT OR REPLACE INTO runs VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (key, identity["scenario"], identity["law"], identity["backend"],
             _json(dict(sorted(identity["params"].items()))), identity["seed"], status, error,
             _json(dict(metrics or {})), wall_s, _version(), SCHEMA_VERSION, now))

    def rows(self, keys: Iterable[str] | None = None) -> list[dict]:
        """The stored runs as flat dicts (insertion order), optionally only those of ``keys``: the identity
        columns, one column per parameter (``law.n``, ``scenario.duration``, ...), ``status``, ``error``, every
        metric, ``wall_s``, ``version``, ``schema_version``, ``finished_at``.

        Parameters
        ----------
        keys : iterable of str, optional
            Only the runs with these keys (:func:`run_key`); all runs when ``None``.

        Returns
        -------
        list of dict
            One dict per run, also carrying its ``key``.
        """
        wanted = None if keys is None else set(keys)
        out = []
        for (key, scen, law, back, params, seed, status, error, metrics, wall, version, schema,
             finished) in self._db.execute("SELECT * FROM runs ORDER BY rowid"):
            if wanted is not None and key not in wanted:
                continue
            row = {"scenario": scen, "law": law, "backend": back, **json.loads(params), "seed": seed,
                   "status": status, "error": error, **_metrics(metrics), "wall_s": wall, "version": version,
                   "schema_version": schema, "finished_at": finished, "key": key}
            out.append(row)
        return out


def _json(value) -> str:
    """The package's one JSON writer (strict JSON: NaN and inf as ``null``, which SQLite's own JSON functions
    read), on one line."""
    return to_json(value, indent=None).rstrip("\n")


def _metrics(text: str) -> dict:
    """A run's metrics as written: a ``null`` metric is a NaN one (the writer's only ``null``)."""
    return {k: math.nan if v is None else v for k, v in json.loads(text).items()}


def load_results(path: str | Path):
    """The runs of a results store as a table.

    Parameters
    ----------
    path : str or pathlib.Path
        A store written by ``safetyfilter sweep`` (``--store``).

    Returns
    -------
    pandas.DataFrame or list of dict
        A DataFrame (one row per run, the columns of :meth:`ResultStore.rows`) when pandas is installed,
        else the same rows as a list of dicts. NaN metrics stay NaN.

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist (a missing store is not created by reading it).
    ValueError
        ``path`` is not a results store of this schema version.
    """
    if not Path(path).is_file():
        raise FileNotFoundError(f"no results store at {path}")
    with ResultStore(path) as store:
        rows = store.rows()
    try:
        import pandas as pd
    except ImportError:
        return rows
    return pd.DataFrame(rows)


def export(rows: Sequence[dict], path: str | Path) -> Path:
    """Write ``rows`` (:meth:`ResultStore.rows`) to ``path``: CSV (``.csv``; nested values as JSON, NaN
    empty) or JSON (``.json``: ``{"schema_version", "rows"}``, NaN as ``null``).

    Parameters
    ----------
    rows : sequence of dict
        The runs, e.g. :meth:`ResultStore.rows`.
    path : str or pathlib.Path
        The output file; its parent directories are created if missing.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        ``path`` ends in neither ``.csv`` nor ``.json``.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".json"):
        raise ValueError(f"--export {path}: the file must end in .csv or .json")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".json":
        path.write_text(to_json({"schema_version": SCHEMA_VERSION, "rows": list(rows)}))
        return path
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)  # RFC 4180 line ends: a field with \r or \n is quoted (with "\n" alone, "\r" is not)
        writer.writerow(keys)
        for r in rows:
            writer.writerow([_csv(r.get(k)) for k in keys])
    return path


def _csv(value) -> Any:
    if value is None or (isinstance(value, float) and value != value):
        return ""
    if isinstance(value, (dict, list)):
        return _json(value)
    return value
