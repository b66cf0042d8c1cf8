"""Report headers and table formats, so two reports can be compared honestly (as qpbenchmark does).

A header names the date, the machine (CPU, cores), Python and the versions of every package and solver that
took part, and whatever settings the caller adds (law parameters, solver settings, jobs). Timings are only
comparable within one report.

Every column can carry a *schema* entry, ``{"unit": ..., "meaning": ...}``: the human formats print it as a
legend under the table, the JSON format carries it as ``columns``. :func:`to_json` is the one JSON writer of the
package (the CLI's ``run`` and the reports use it): non-finite numbers become ``null``.
"""

from __future__ import annotations

import csv
import datetime as _dt
import enum
import io
import json
import math
import os
import platform
from collections.abc import Iterable, Mapping, Sequence
from importlib import metadata
from pathlib import PurePath

import numpy as np

FORMATS = ("table", "markdown", "csv", "json")
"""The formats :func:`render` writes."""

TABLE_WIDTH = 120
"""Characters of the terminal table (``table`` format): wider content wraps inside its cells."""

PACKAGES = ("safetyfilter", "numpy", "pin", "daqp", "proxsuite", "osqp", "qpsolvers", "cvxpy", "clarabel", "piqp",
            "highspy", "quadprog", "scs", "matplotlib")


def cpu_model() -> str:
    """The CPU's model name (from /proc/cpuinfo where there is one).

    Returns
    -------
    str
        The model name, else ``platform.processor()`` or ``platform.machine()``.
    """
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def package_versions(names: Iterable[str] = PACKAGES) -> dict[str, str]:
    """Installed versions of ``names``; packages that are not installed are left out.

    Parameters
    ----------
    names : iterable of str
        Distribution names; default :data:`PACKAGES`.

    Returns
    -------
    dict
        Name to version string.
    """
    out = {}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return out


def environment() -> dict:
    """Date, machine and versions: the part of a header every report shares.

    Returns
    -------
    dict
        ``date`` (UTC), ``machine`` (CPU, cores, OS), ``python`` and ``packages`` (:func:`package_versions`).
    """
    return {
        "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC"),
        "machine": f"{cpu_model()}, {os.cpu_count()} cores, {platform.system()} {platform.machine()}",
        "python": platform.python_version(),
        "packages": package_versions(),
    }


def measurement_header(**settings) -> list[str]:
    """The lines a measurement prints above its figures (the benchmark scripts, ``bench``): what ran, on what.

    Parameters
    ----------
    **settings
        The measurement's own settings, one line each after the environment (e.g. ``runs="40 of paper-exp"``).

    Returns
    -------
    list of str
        ``date``, ``machine``, ``python`` and ``packages`` of :func:`environment`, the load at the start (where
        the OS reports it: other processes contend for the cores), then ``settings``, as
        ``key: value`` lines (:func:`header_lines`). A page that quotes figures quotes these lines with them,
        so that each measurement names its own machine.
    """
    load = {"load": f"{os.getloadavg()[0]:.2f} (1-minute average of runnable processes, on {os.cpu_count()} cores) "
                    "at the start"} if hasattr(os, "getloadavg") else {}
    return header_lines({**environment(), **load, **settings})


def header_lines(header: dict) -> list[str]:
    """``key: value`` lines; nested dicts become ``key: a=1, b=2``.

    Parameters
    ----------
    header : dict
        The header.

    Returns
    -------
    list of str
        One line per key.
    """
    lines = []
    for key, value in header.items():
        if isinstance(value, dict):
            value = ", ".join(f"{k}={_plain(v)}" for k, v in value.items())
        lines.append(f"{key}: {value}")
    return lines


def _plain(value) -> str:
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}={_plain(v)}" for k, v in value.items()) + "}"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def format_value(value) -> str:
    """Numbers for humans: integers as such, floats to 4 significant digits, NaN as '-'.

    Parameters
    ----------
    value : Any
        A table cell.

    Returns
    -------
    str
        ``-`` for ``None`` and NaN, ``yes``/``no`` for booleans, floats below 1e-3 or from 1e4 in magnitude in
        exponent notation (4 digits), ``str(value)`` for anything else.
    """
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "-"
        if value == 0.0:
            return "0"
        if abs(value) >= 1e4 or abs(value) < 1e-3:
            return f"{value:.3e}"
        return f"{value:.4g}"
    return str(value)


def jsonable(value):
    """``value`` as plain JSON data: dicts (keys as strings), lists, strings, finite numbers, booleans, ``None``.

    Parameters
    ----------
    value : Any
        Any nesting of dicts, lists, tuples, sets, numpy arrays and scalars, enums, paths and plain values.

    Returns
    -------
    The same data with NaN and infinities as ``None`` (JSON has no such numbers; the strings ``"nan"`` would
    read as text), numpy scalars and arrays as Python numbers and lists, enums as their values, paths as
    strings, tuples and sets as lists.

    Raises
    ------
    TypeError
        For a value of no such kind (an object JSON cannot hold), naming its type.
    """
    if isinstance(value, Mapping):
        return {str(k.value if isinstance(k, enum.Enum) else k): jsonable(v) for k, v in value.items()}
    if isinstance(value, enum.Enum):
        return jsonable(value.value)
    if isinstance(value, (np.ndarray, np.generic)):
        return jsonable(value.tolist())
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (set, frozenset)):
        return [jsonable(v) for v in sorted(value, key=str)]
    if isinstance(value, bool) or value is None or isinstance(value, (int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, PurePath):
        return str(value)
    raise TypeError(f"cannot write a {type(value).__name__} as JSON: {value!r}")


def to_json(value, indent: int | None = 2) -> str:
    """The package's JSON writer: :func:`jsonable` of ``value``, as strict JSON text (no ``NaN`` tokens).

    Parameters
    ----------
    value : Any
        What to write (see :func:`jsonable`).
    indent : int, optional
        Indentation of the text (``None``: one line).

    Returns
    -------
    The JSON text, ending in a newline.

    Raises
    ------
    TypeError
        For a value :func:`jsonable` cannot convert.
    """
    return json.dumps(jsonable(value), indent=indent, allow_nan=False) + "\n"


def legend_lines(columns: Sequence[str], schema: Mapping[str, Mapping[str, str]]) -> list[str]:
    """One line per column of ``columns`` that ``schema`` describes: ``name [unit]: meaning``.

    Parameters
    ----------
    columns : sequence of str
        Column names, in order.
    schema : dict
        Per column ``{"unit": ..., "meaning": ...}``; columns without an entry are left out.

    Returns
    -------
    list of str

    Raises
    ------
    KeyError
        A schema entry without ``meaning``.
    """
    out = []
    for c in columns:
        entry = schema.get(c)
        if entry:
            unit = f" [{entry['unit']}]" if entry.get("unit") else ""
            out.append(f"{c}{unit}: {entry['meaning']}")
    return out


def render(rows: Sequence[dict], columns: Sequence[str] | Mapping[str, Sequence[str]], fmt: str = "table",
           header: dict | None = None, title: str = "", schema: Mapping[str, Mapping[str, str]] | None = None) -> str:
    """One report in ``fmt``: ``table`` (aligned text), ``markdown``, ``csv`` or ``json``.

    Parameters
    ----------
    rows : sequence of dict
        One dict per row.
    columns : sequence of str or dict
        What the human formats (``table``, ``markdown``) show, in order: a sequence of keys (one table), or
        named sections ``{name: keys}``, a table each (so that a wide report fits the width). The keys every
        section shows name a row; a row that has none of a section's other keys is left out of that section
        (e.g. a table of joint rows lists only the runs that have joints). ``csv`` and ``json`` carry every
        key of each row, the shown ones first.
    fmt : str
        One of :data:`FORMATS`.
    header : dict, optional
        ``key: value`` lines above the human tables; the ``json`` object's ``header``.
    title : str
        First line of the human formats; the ``json`` object's ``title``.
    schema : dict, optional
        Per column ``{"unit": ..., "meaning": ...}`` (``unit`` empty for counts and names): a legend under
        each human table (the columns it shows), ``columns`` in the ``json`` object (every key that has an
        entry). ``csv`` carries the rows only (its first line names the keys); its schema is the ``json``'s.

    Returns
    -------
    The text. ``table`` is at most :data:`TABLE_WIDTH` characters wide (rich: cells that do not fit wrap,
    numbers are right aligned); ``json`` is an object ``{"title", "header", "columns", "rows"}`` written by
    :func:`to_json` (non-finite numbers as ``null``).

    Raises
    ------
    ValueError
        For an unknown ``fmt``, naming the choices.
    TypeError
        ``json``: a value :func:`jsonable` cannot convert.
    KeyError
        A schema entry of a shown column without ``meaning`` (human formats).
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
    schema = schema or {}
    sections = dict(columns) if isinstance(columns, Mapping) else {"": list(columns)}
    shown = list(dict.fromkeys(c for cols in sections.values() for c in cols))
    keys = shown + sorted({k for r in rows for k in r} - set(shown))
    if fmt == "json":
        return to_json({"title": title, "header": header or {},
                        "columns": {k: dict(schema[k]) for k in keys if k in schema}, "rows": list(rows)})
    if fmt == "csv":
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore", lineterminator="\n")
        writer.writeheader()
        for r in rows:
            writer.writerow({k: _csv_value(r.get(k)) for k in keys})
        return buf.getvalue()
    head = header_lines(header or {})
    shared = set.intersection(*(set(cols) for cols in sections.values())) if len(sections) > 1 else set()
    members = {name: [r for r in rows if not (set(cols) - shared) or any(c in r for c in set(cols) - shared)]
               for name, cols in sections.items()}
    if fmt == "markdown":
        out = [f"# {title}", ""] if title else []
        out += [f"- {line}" for line in head] + ([""] if head else [])
        described: set[str] = set()
        for name, cols in sections.items():
            if not members[name]:
                continue
            out += [f"## {name}", ""] if name else []
            out.append("| " + " | ".join(cols) + " |")
            out.append("| " + " | ".join("---" if _is_text(rows, c) else "---:" for c in cols) + " |")
            out += ["| " + " | ".join(format_value(r.get(c)) for c in cols) + " |" for r in members[name]]
            legend = legend_lines([c for c in cols if c not in described], schema)
            described.update(cols)
            out += ["", "Columns:", ""] + [f"- {line}" for line in legend] + [""] if legend else [""]
        return "\n".join(out).rstrip("\n") + "\n"
    return _rich_tables(members, sections, head, title, schema)


def _is_text(rows: Sequence[dict], column: str) -> bool:
    """A column of names (left aligned) rather than numbers (right aligned)."""
    return any(isinstance(r.get(column), str) for r in rows)


def _chunks(widths: Sequence[int], keys: int, limit: int) -> list[list[int]]:
    """Column indices per table: the ``keys`` leading columns in each, the others in order, as many as fit in
    ``limit`` characters (each column takes its width, 2 of padding and 1 of separator); at least one more
    per table."""
    used = sum(widths[:keys]) + 3 * keys
    out, current, width = [], [], used
    for i in range(keys, len(widths)):
        if current and width + widths[i] + 3 > limit:
            out.append(current)
            current, width = [], used
        current.append(i)
        width += widths[i] + 3
    out.append(current)
    return [list(range(keys)) + chunk for chunk in out]


def _rich_tables(members, sections, head, title, schema) -> str:
    from rich import box
    from rich.console import Console
    from rich.table import Table

    buf = io.StringIO()
    console = Console(file=buf, width=TABLE_WIDTH, color_system=None, force_terminal=False, highlight=False,
                      emoji=False, markup=False)
    for line in ([title] if title else []) + head:
        console.print(line, overflow="fold")
    shared = set.intersection(*(set(cols) for cols in sections.values())) if len(sections) > 1 else set()
    described: set[str] = set()  # each column's legend once, under the first table that shows it
    for name, cols in sections.items():
        rows = members[name]
        if not rows:
            continue
        cells = [[format_value(r.get(c)) for c in cols] for r in rows]
        free = [c == "error" or (_is_text(rows, c) and max(len(row[i]) for row in cells) > 24)
                for i, c in enumerate(cols)]
        # a value keeps its width (no number is folded); free text (an error) folds, headers wrap at words
        titles = [_title(c, schema) for c in cols]
        widths = [8 if free[i] else max([len(row[i]) for row in cells] + [len(w) for w in titles[i].split()])
                  for i in range(len(cols))]
        keys = len(shared) if shared else next((i for i, c in enumerate(cols) if not _is_text(rows, c)), 1)
        keys = min(keys, len(cols) - 1) if len(cols) > 1 else 0
        # too wide for one table: several, each with the key columns (the rows' names) first
        parts = _chunks(widths, keys, TABLE_WIDTH)
        for part, idx in enumerate(parts):
            label = (name + (f" ({part + 1}/{len(parts)})" if len(parts) > 1 else "")).strip() or None
            table = Table(box=box.SIMPLE_HEAD, pad_edge=False, padding=(0, 1), show_edge=False, title=label,
                          title_justify="left")
            for i in idx:
                table.add_column(titles[i], justify="left" if _is_text(rows, cols[i]) else "right",
                                 overflow="fold", width=None if free[i] else widths[i], min_width=widths[i])
            for row in cells:
                table.add_row(*(row[i] for i in idx))
            console.print("")
            console.print(table)
        legend = legend_lines([c for c in cols if c not in described], schema)
        described.update(cols)
        if legend:
            console.print("")
            console.print("Columns (header words joined by _; the unit in brackets):")
            for line in legend:
                console.print(line, overflow="fold")
    return "\n".join(line.rstrip() for line in buf.getvalue().splitlines()) + "\n"


def _title(column: str, schema: Mapping[str, Mapping[str, str]]) -> str:
    """A terminal table's header of ``column``: its words (the key split at ``_``), then ``[unit]`` from the
    schema unless the key already ends in or holds the unit (``overshoot_pos_mm``, ``step_us_median``)."""
    words = " ".join(w for w in column.split("_") if w) or column
    unit = (schema.get(column) or {}).get("unit", "")
    spelled = unit.replace("/", "_").replace("^", "")
    if unit and f"_{spelled}_" not in f"_{column}_":
        words += f" [{unit}]"
    return words


def _csv_value(v):
    if isinstance(v, dict):
        return "; ".join(f"{k}={format_value(x)}" for k, x in v.items())
    return "" if v is None or (isinstance(v, float) and math.isnan(v)) else v
