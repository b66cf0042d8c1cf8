"""Checks of the command line's arguments, run before the first simulation: a sweep of an hour must not fail at
its end because ``--out`` is not writable. Each raises ``ValueError`` whose message names the flag and what is
valid."""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path


def duration(value: float | None, flag: str = "--duration") -> None:
    """``value`` is None or a finite number of seconds > 0.

    Parameters
    ----------
    value : float or None
        The duration in seconds.
    flag : str
        The flag named in the message.

    Raises
    ------
    ValueError
        ``value`` not finite or <= 0.
    """
    if value is not None and not (math.isfinite(value) and value > 0):
        raise ValueError(f"{flag} must be a finite number of seconds > 0, got {value:g}")


def seed(value: int | None, flag: str = "--seed") -> None:
    """``value`` is None or an integer >= 0 (what numpy's generators take).

    Parameters
    ----------
    value : int or None
        The seed.
    flag : str
        The flag named in the message.

    Raises
    ------
    ValueError
        ``value`` not an integer (a bool is not one) or < 0.
    """
    if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 0):
        raise ValueError(f"{flag} must be an integer >= 0, got {value!r}")


def positive_int(value: int, flag: str) -> None:
    """``value`` is an integer >= 1.

    Parameters
    ----------
    value : int
        The number to check.
    flag : str
        The flag named in the message.

    Raises
    ------
    ValueError
        ``value`` not an integer (a bool is not one) or < 1.
    """
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{flag} must be an integer >= 1, got {value!r}")


def name(value: str, flag: str = "--name") -> None:
    """A file name stem that stays inside its directory: no path separator, not ``.``/``..``, not empty.

    Parameters
    ----------
    value : str
        The name.
    flag : str
        The flag named in the message.

    Raises
    ------
    ValueError
        An empty name, ``.`` or ``..``, or one containing a path separator.
    """
    if not value or value in (".", "..") or "/" in value or os.sep in value or (os.altsep and os.altsep in value):
        raise ValueError(f"{flag} must be a plain file name (no '/', not '.' or '..'), got {value!r}")


def writable_dir(path: str | Path, flag: str) -> Path:
    """Create ``path`` (and its parents) if missing and check that a file can be written in it.

    Parameters
    ----------
    path : str or pathlib.Path
        The directory.
    flag : str
        The flag named in the message.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        The directory cannot be created or a file cannot be written in it (the OS's reason in the message).
    """
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=p):  # os.access is not enough (root, read-only mounts)
            pass
    except OSError as exc:
        raise ValueError(f"{flag} {path}: not a writable directory ({exc.strerror or exc})") from exc
    return p


def writable_file(path: str | Path, flag: str, parents: bool = False) -> Path:
    """Check that ``path`` can be written, without changing an existing file and without leaving a new one
    behind; ``parents``: its missing parent directories are created (as the writer will), else they must exist.

    Parameters
    ----------
    path : str or pathlib.Path
        The file.
    flag : str
        The flag named in the message.
    parents : bool
        Create missing parent directories.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        ``path`` is a directory; its directory does not exist (without ``parents``); it cannot be written.
    """
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"{flag} {path}: is a directory, give a file name")
    existed = p.exists()
    if not parents and not p.parent.is_dir():
        raise ValueError(f"{flag} {path}: the directory {p.parent} does not exist")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        with p.open("ab"):
            pass
    except OSError as exc:
        raise ValueError(f"{flag} {path}: cannot be written ({exc.strerror or exc})") from exc
    if not existed:
        p.unlink()
    return p


def figure_file(path: str | Path, flag: str = "--plot") -> Path:
    """:func:`writable_file`, and a file type matplotlib can save (its extension: ``png``, ``pdf``, ``svg``, ...).

    Parameters
    ----------
    path : str or pathlib.Path
        The figure file.
    flag : str
        The flag named in the message.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        An extension matplotlib cannot save (the message lists the valid ones), or a file that cannot be
        written (see :func:`writable_file`).
    """
    from matplotlib.backend_bases import FigureCanvasBase

    types = FigureCanvasBase.get_supported_filetypes()
    ext = Path(path).suffix.lower().lstrip(".")
    if ext not in types:
        raise ValueError(f"{flag} {path}: unknown figure type {ext!r}; choose one of {', '.join(sorted(types))}")
    return writable_file(path, flag)
