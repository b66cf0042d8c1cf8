"""The results store of ``safetyfilter sweep``: one SQLite file, one row per run, written as each run finishes.

A row is keyed by the run's identity (scenario, law, backend, its parameters and its seed: :func:`run_key`), so
the same run is never stored twice and a sweep can be resumed: the runs whose key is in the store are done.
Each row carries the package version that produced it and :data:`SCHEMA_VERSION`. While a sweep writes, the
file is in WAL mode and every run is committed on its own, so a crash, a killed process or Ctrl-C loses at most
the runs in flight; only the process that drives the sweep writes (workers return their results to it). When
the writer closes the store it goes back to a single file (rollback-journal mode), which reads anywhere, a
read-only mount included.

The store is never corrupted by this module: a new store appears complete or not at all (built in a temporary
file, then linked into place), an existing one is checked before it is read or added to (SQLite's
``PRAGMA integrity_check``, the tables, the schema version, every row) and refused with a
:class:`~safetyfilter.StoreError` naming the path, untouched, when it fails; a reader opens it read-only and
never writes; a ``failed`` or ``lost`` result never replaces an ``ok`` one; a write that fails (a full disk) is
a :class:`~safetyfilter.StoreError` and the runs committed before it stay.

Statuses: ``ok`` (the run's metrics), ``failed`` (the run raised: its ``error``; a resume does not retry it
unless asked), ``lost`` (the executor lost the run, e.g. its worker was killed too often: a resume runs it again).
"""

from __future__ import annotations

import csv
import datetime as _dt
import hashlib
import io
import json
import math
import os
import secrets
import sqlite3
import urllib.parse
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from .._validation import strict_keywords
from ..errors import StoreError
from .files import write_atomic
from .report import to_json

SCHEMA_VERSION = 2
"""Version of the store's tables and of the metrics a run's row carries; a store of another version is refused
(not silently reinterpreted). 2: the command's metrics per group of inputs of one unit (``tv_u_lin``,
``tv_u_rot``, ``tv_u_joint``, ...) and ``max_unmet`` per group of rows, instead of sums over units."""

STATUSES = ("ok", "failed", "lost")
"""The ``status`` of a stored run (see the module docstring)."""

KEY_COLUMNS = ("scenario", "law", "backend", "seed")
"""The identity of a run besides its parameters (the columns named ``<target>.<name>``, e.g. ``law.n``)."""

_COLUMNS = ("key", "scenario", "law", "backend", "params", "seed", "status", "error", "metrics", "wall_s",
            "version", "schema_version", "finished_at")

_TABLE = """CREATE TABLE IF NOT EXISTS runs (
    key TEXT PRIMARY KEY,
    scenario TEXT NOT NULL, law TEXT NOT NULL, backend TEXT NOT NULL,
    params TEXT NOT NULL, seed INTEGER,
    status TEXT NOT NULL, error TEXT NOT NULL, metrics TEXT NOT NULL, wall_s REAL,
    version TEXT NOT NULL, schema_version INTEGER NOT NULL, finished_at TEXT NOT NULL)"""

# a failed or lost result never replaces an ok one (an ok one replaces anything)
_PUT = (f"INSERT INTO runs VALUES ({', '.join('?' * len(_COLUMNS))}) ON CONFLICT(key) DO UPDATE SET "
        + ", ".join(f"{c} = excluded.{c}" for c in _COLUMNS[1:])
        + " WHERE excluded.status = 'ok' OR runs.status != 'ok'")

BUSY_TIMEOUT = 30.0
"""Seconds a connection waits for another one's lock (a second process on the same store) before failing."""

_MAGIC = b"SQLite format 3\x00"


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


def grid_digest(keys: Iterable[str]) -> str:
    """What a store records of a sweep's grid: the SHA-256 of its run keys, sorted, one a line.

    Parameters
    ----------
    keys : iterable of str
        The grid's :func:`run_key` values.

    Returns
    -------
    str
        64 hex digits; the same for the same set of runs, whatever their order.
    """
    return hashlib.sha256("\n".join(sorted(set(keys))).encode("utf-8")).hexdigest()


def _version() -> str:
    from .. import __version__

    return __version__


def _uri(path: Path, **query: str) -> str:
    return "file:" + urllib.parse.quote(str(path.absolute())) + "?" + urllib.parse.urlencode(query)


def _open_readonly(path: Path) -> sqlite3.Connection:
    """A read-only connection to the existing store ``path`` after the checks SQLite does not do itself
    (empty, not SQLite, a truncated header, a size that is not a whole number of pages)."""
    if not path.exists():
        raise FileNotFoundError(f"no results store at {path}")
    if not path.is_file():
        raise StoreError(path, "not a file")
    try:
        size = path.stat().st_size
        with path.open("rb") as fh:
            head = fh.read(100)
    except OSError as exc:
        raise StoreError(path, f"cannot be read ({exc.strerror or exc})") from exc
    if size == 0:
        raise StoreError(path, "an empty file (0 bytes), not a results store; delete it or choose another path")
    if head[:len(_MAGIC)] != _MAGIC and not (len(head) < len(_MAGIC) and _MAGIC.startswith(head)):
        raise StoreError(path, "not a SQLite file (no SQLite header), so not a results store; choose another path")
    if len(head) < 100:
        raise StoreError(path, f"truncated: {size} bytes, shorter than SQLite's 100-byte header")
    page = int.from_bytes(head[16:18], "big")
    page = 65536 if page == 1 else page
    if page < 512 or page & (page - 1):
        raise StoreError(path, f"a damaged SQLite header (page size {page})")
    if size % page:
        raise StoreError(path, f"truncated: {size} bytes is not a whole number of its {page}-byte pages")
    wal = head[18] == 2 or head[19] == 2
    # a WAL-mode file whose log is gone (closed cleanly by an older writer) holds everything itself: read it as
    # immutable, which needs no -shm/-wal next to it (a read-only mount) and leaves none behind
    if wal and not Path(f"{path}-wal").exists():
        uri = _uri(path, immutable="1")
    else:
        uri = _uri(path, mode="ro")
    try:
        return sqlite3.connect(uri, uri=True, isolation_level=None, timeout=BUSY_TIMEOUT, check_same_thread=False)
    except sqlite3.Error as exc:
        raise StoreError(path, f"cannot be opened read-only ({exc})") from exc


def _check(db: sqlite3.Connection, path: Path) -> None:
    """Refuse (``StoreError``) a file that fails SQLite's integrity check, lacks the store's tables or columns,
    is of another schema version, or has a row that does not parse."""
    try:
        found = [r[0] for r in db.execute("PRAGMA integrity_check")]
    except sqlite3.Error as exc:
        hint = ""
        if Path(f"{path}-wal").exists() and not Path(f"{path}-shm").exists():
            hint = f"; its write-ahead log {path}-wal needs a {path}-shm beside it: read a copy in a writable directory"
        raise StoreError(path, f"not a readable SQLite results store ({exc}){hint}") from exc
    if found != ["ok"]:
        raise StoreError(path, f"damaged: SQLite's integrity check fails ({'; '.join(map(str, found[:3]))}); the "
                               "file was truncated or overwritten: restore it from a copy or choose another path")
    try:
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not {"runs", "meta"} <= tables:
            raise StoreError(path, f"a SQLite file without the tables of a results store (it has {sorted(tables)}); "
                                   "choose another path")
        columns = tuple(r[1] for r in db.execute("PRAGMA table_info(runs)"))
        if columns != _COLUMNS:
            raise StoreError(path, f"its table 'runs' has the columns {list(columns)}, not those of a results store")
        row = db.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
    except sqlite3.Error as exc:
        raise StoreError(path, f"not a readable SQLite results store ({exc})") from exc
    try:
        version = int(row[0])
    except (TypeError, ValueError):
        raise StoreError(path, f"no valid schema version recorded (found {None if row is None else row[0]!r})") \
            from None
    if version != SCHEMA_VERSION:
        raise StoreError(path, f"schema version {version}, this safetyfilter reads version {SCHEMA_VERSION}; "
                               "export it with the version that wrote it, or choose another path")
    _rows(db, path)  # every row parses


def _rows(db: sqlite3.Connection, path: Path, keys: Iterable[str] | None = None) -> list[dict]:
    wanted = None if keys is None else set(keys)
    try:
        stored = db.execute("SELECT rowid, * FROM runs ORDER BY rowid").fetchall()
    except sqlite3.Error as exc:
        raise StoreError(path, f"cannot be read ({exc})") from exc
    out = []
    for rowid, *values in stored:
        if wanted is not None and values[0] not in wanted:
            continue
        try:
            out.append(_row(dict(zip(_COLUMNS, values, strict=True))))
        except (ValueError, TypeError, AttributeError) as exc:
            raise StoreError(path, f"the run in row {rowid} does not parse ({type(exc).__name__}: {exc}); the file "
                                   "is damaged") from exc
    return out


def _row(v: dict) -> dict:
    for name in ("key", "scenario", "law", "backend", "error", "version", "finished_at"):
        if not isinstance(v[name], str):
            raise TypeError(f"{name} is {v[name]!r}, not a string")
    if v["status"] not in STATUSES:
        raise ValueError(f"status {v['status']!r} is not one of {', '.join(STATUSES)}")
    if v["seed"] is not None and not isinstance(v["seed"], int):
        raise TypeError(f"seed is {v['seed']!r}, not an integer")
    if v["wall_s"] is not None and not isinstance(v["wall_s"], (int, float)):
        raise TypeError(f"wall_s is {v['wall_s']!r}, not a number")
    params, metrics = json.loads(v["params"]), json.loads(v["metrics"])
    if not isinstance(params, dict) or not isinstance(metrics, dict):
        raise TypeError("params and metrics must be JSON objects")
    return {"scenario": v["scenario"], "law": v["law"], "backend": v["backend"], **params, "seed": v["seed"],
            "status": v["status"], "error": v["error"], **_metrics(metrics), "wall_s": v["wall_s"],
            "version": v["version"], "schema_version": v["schema_version"], "finished_at": v["finished_at"],
            "key": v["key"]}


def _create(path: Path) -> bool:
    """Create the empty store ``path`` if it does not exist, atomically: built in a temporary file beside it
    and hard-linked into place (a complete file appears, or none). False when another process made it first."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        db = sqlite3.connect(tmp, isolation_level=None)
        try:
            db.execute("BEGIN")
            db.execute(_TABLE)
            db.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
            db.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
            db.execute("COMMIT")
        finally:
            db.close()
        try:
            os.link(tmp, path)
            return True
        except FileExistsError:
            return False
        except OSError:  # a file system without hard links: create exclusively, then copy
            try:
                fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            except FileExistsError:
                return False
            try:
                with os.fdopen(fd, "wb") as fh:
                    fh.write(tmp.read_bytes())
                    fh.flush()
                    os.fsync(fh.fileno())
            except BaseException:
                path.unlink(missing_ok=True)
                raise
            return True
    except (OSError, sqlite3.Error) as exc:
        raise StoreError(path, f"cannot be created ({exc}); nothing was written") from exc
    finally:
        for leftover in (tmp, Path(f"{tmp}-journal")):
            try:
                leftover.unlink(missing_ok=True)
            except OSError:
                pass


class ResultStore:
    """An open results store (a context manager; :meth:`close` on exit).

    Opening checks the file (see the module docstring); a file that fails is refused, untouched.

    Parameters
    ----------
    path : str or pathlib.Path
        The SQLite file; unless ``readonly``, created (with its parent directories) if missing.
    readonly : bool
        Open an existing store read-only (``mode=ro``; a store whose write-ahead log is gone also on a
        read-only mount): nothing is written, no table is created, and :meth:`put` and :meth:`claim` refuse.

    Attributes
    ----------
    path : pathlib.Path
        The SQLite file.
    readonly : bool
        Whether it was opened read-only.
    created : bool
        Whether this open created the file.

    Raises
    ------
    StoreError
        (``safetyfilter.StoreError``, a ``safetyfilter.ConfigurationError`` and ``ValueError``) the file is not
        a results store of this :data:`SCHEMA_VERSION` (another SQLite file, another version, an empty file,
        not SQLite at all), is damaged (truncated, fails ``PRAGMA integrity_check``, a row that does not parse),
        or cannot be created or opened; the message names the path.
    FileNotFoundError
        ``readonly`` and the file does not exist.
    """

    def __init__(self, path: str | Path, readonly: bool = False) -> None:
        self.path = Path(path)
        self.readonly = readonly
        self.created = False
        self._db = None
        if readonly or self.path.exists():
            probe = _open_readonly(self.path)
            try:
                _check(probe, self.path)
            finally:
                if not readonly:
                    probe.close()
            if readonly:
                self._db = probe
                return
        else:
            self.created = _create(self.path)
            if not self.created:  # another process made it a moment ago: check what it wrote
                with ResultStore(self.path, readonly=True):
                    pass
        try:
            self._db = sqlite3.connect(_uri(self.path, mode="rw"), uri=True, isolation_level=None,
                                       timeout=BUSY_TIMEOUT, check_same_thread=False)
            self._db.execute("PRAGMA journal_mode=WAL").fetchall()
            self._db.execute("PRAGMA synchronous=NORMAL").fetchall()  # WAL + NORMAL: a committed run survives a crash
        except sqlite3.Error as exc:
            if self._db is not None:
                self._db.close()
                self._db = None
            raise StoreError(self.path, f"cannot be opened for writing ({exc})") from exc

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __reduce__(self):
        raise TypeError("a ResultStore holds an open SQLite connection and cannot be pickled or copied; pass its "
                        "path and open it again")

    def close(self) -> None:
        """Close the file (every run is committed already). A writer first turns the file back into a single
        file (rollback-journal mode: the write-ahead log checkpointed and removed); when it cannot (e.g. no room
        on the disk, or another connection is reading it), the store stays in WAL mode, still whole."""
        if self._db is None:
            return
        try:
            if not self.readonly:
                try:
                    self._db.execute("PRAGMA busy_timeout=200").fetchall()
                    self._db.execute("PRAGMA journal_mode=DELETE").fetchall()  # applied once the statement ends
                except sqlite3.Error:
                    pass
        finally:
            self._db.close()
            self._db = None

    def _read(self, sql: str, params: tuple = ()) -> list:
        if self._db is None:
            raise StoreError(self.path, "is closed")
        try:
            return self._db.execute(sql, params).fetchall()
        except sqlite3.Error as exc:
            raise StoreError(self.path, f"cannot be read ({exc})") from exc

    def _writable(self, what: str) -> None:
        if self._db is None:
            raise StoreError(self.path, "is closed")
        if self.readonly:
            raise StoreError(self.path, f"opened read-only: {what} writes; open it with readonly=False")

    def __len__(self) -> int:
        return self._read("SELECT COUNT(*) FROM runs")[0][0]

    def statuses(self) -> dict[str, str]:
        """``{key: status}`` of every stored run.

        Returns
        -------
        dict
            :func:`run_key` to one of :data:`STATUSES`.

        Raises
        ------
        StoreError
            The file cannot be read.
        """
        return dict(self._read("SELECT key, status FROM runs"))

    def claim(self, keys: Iterable[str], resume: bool = False) -> None:
        """Record the grid of the sweep about to write (:func:`grid_digest` of its keys), in one transaction
        that also checks the store is free for it: without ``resume`` the store must hold no run and no grid.
        Two sweeps started together on one fresh store: exactly one claims it, the other gets ``StoreError``.

        Parameters
        ----------
        keys : iterable of str
            The grid's :func:`run_key` values.
        resume : bool
            Add to whatever the store holds (``--resume``).

        Raises
        ------
        StoreError
            Without ``resume``: the store holds runs or another sweep's grid (the message says which and how
            many of its runs are stored); also when the store is read-only or cannot be written.
        """
        self._writable("claim")
        keys = list(keys)
        digest = grid_digest(keys)
        try:
            self._db.execute("BEGIN IMMEDIATE")  # the write lock: no other sweep checks or claims meanwhile
            try:
                held = self._db.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
                row = self._db.execute("SELECT value FROM meta WHERE key='grid'").fetchone()
                if not resume and (held or row):
                    grid = _parse_grid(row)
                    if grid.get("digest") == digest:
                        what = f"already holds this grid ({held} of its {len(keys)} runs stored)"
                    elif grid:
                        what = (f"already holds {held} runs of another grid (a sweep of {grid.get('runs')} runs "
                                "recorded it)")
                    else:
                        what = f"already holds {held} runs"
                    raise StoreError(self.path, f"{what}: pass --resume to add to it, or choose another --store")
                self._db.execute("INSERT OR REPLACE INTO meta VALUES ('grid', ?)",
                                 (json.dumps({"digest": digest, "runs": len(keys)}),))
                self._db.execute("COMMIT")
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
        except sqlite3.Error as exc:
            raise StoreError(self.path, f"cannot record the sweep's grid ({exc}); nothing was written") from exc

    def put(self, key: str, identity: Mapping[str, Any], status: str, error: str = "",
            metrics: Mapping[str, Any] | None = None, wall_s: float | None = None) -> bool:
        """Store one run and commit. A run stored again under its key replaces the old row, except that a
        ``failed`` or ``lost`` result never replaces an ``ok`` one.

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

        Returns
        -------
        bool
            Whether the row was written (False: an ``ok`` row of that key was kept).

        Raises
        ------
        ValueError
            An unknown ``status``.
        KeyError
            ``identity`` lacks one of its five entries.
        TypeError
            A parameter or metric that JSON cannot serialize.
        StoreError
            The write failed (e.g. ``database or disk is full``; the runs committed before it are kept), or the
            store is read-only.
        """
        if status not in STATUSES:
            raise ValueError(f"status must be one of {', '.join(STATUSES)}, got {status!r}")
        self._writable("put")
        now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="microseconds")
        values = (key, identity["scenario"], identity["law"], identity["backend"],
                  _json(dict(sorted(identity["params"].items()))), identity["seed"], status, error,
                  _json(dict(metrics or {})), wall_s, _version(), SCHEMA_VERSION, now)
        try:
            return self._db.execute(_PUT, values).rowcount > 0
        except sqlite3.Error as exc:
            raise StoreError(self.path, f"cannot store a run ({exc}); the runs stored before it are kept") from exc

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

        Raises
        ------
        StoreError
            The file cannot be read or a row does not parse (the message names the row).
        """
        if self._db is None:
            raise StoreError(self.path, "is closed")
        return _rows(self._db, self.path, keys)


def _parse_grid(row) -> dict:
    try:
        grid = json.loads(row[0]) if row else {}
    except (TypeError, ValueError):
        return {}
    return grid if isinstance(grid, dict) else {}


def _json(value) -> str:
    """The package's one JSON writer (strict JSON: NaN and inf as ``null``, which SQLite's own JSON functions
    read), on one line."""
    return to_json(value, indent=None).rstrip("\n")


def _metrics(values: dict) -> dict:
    """A run's metrics as written: a ``null`` metric is a NaN one (the writer's only ``null``)."""
    return {k: math.nan if v is None else v for k, v in values.items()}


@strict_keywords
def load_results(path: str | Path):
    """The runs of a results store as a table. The file is opened read-only and never written (no table is
    created, a store on a read-only mount reads), and checked first (see :class:`ResultStore`).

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
    StoreError
        (``safetyfilter.StoreError``, a ``safetyfilter.ConfigurationError`` and ``ValueError``) ``path`` is not
        a results store of this schema version, or is damaged (empty, truncated, fails
        ``PRAGMA integrity_check``, a row that does not parse); the message names the path.
    """
    with ResultStore(path, readonly=True) as store:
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
    OSError
        The file cannot be written (e.g. a full disk); it is written whole or not at all (a temporary file beside
        it, then renamed), an existing one is then unchanged.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".json"):
        raise ValueError(f"--export {path}: the file must end in .csv or .json")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".json":
        return write_atomic(path, to_json({"schema_version": SCHEMA_VERSION, "rows": list(rows)}))
    keys = list(dict.fromkeys(k for r in rows for k in r))
    fh = io.StringIO(newline="")
    writer = csv.writer(fh)  # RFC 4180 line ends: a field with \r or \n is quoted (with "\n" alone, "\r" is not)
    writer.writerow(keys)
    for r in rows:
        writer.writerow([_csv(r.get(k)) for k in keys])
    return write_atomic(path, fh.getvalue())


def _csv(value) -> Any:
    if value is None or (isinstance(value, float) and value != value):
        return ""
    if isinstance(value, (dict, list)):
        return _json(value)
    return value
