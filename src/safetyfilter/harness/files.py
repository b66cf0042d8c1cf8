"""Writing an output file so that it is never left half-written: :func:`write_atomic`."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def write_atomic(path: str | Path, data: str | bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same directory, flushed to the disk and then
    renamed over ``path`` (``os.replace``): ``path`` is either the complete new file or what it was before.

    Parameters
    ----------
    path : str or pathlib.Path
        The file; its directory must exist.
    data : str or bytes
        The content (a str is written as UTF-8).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    OSError
        The temporary file cannot be created, written (e.g. ``ENOSPC``: the disk is full) or renamed; the
        temporary file is removed first and ``path`` is unchanged.
    """
    path = Path(path)
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
            fh.flush()
            os.fsync(fh.fileno())  # a full disk may only show here (delayed allocation)
        os.chmod(tmp, 0o666 & ~_UMASK)  # what open() would have given the file
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _umask()  # read once, at import (setting it is not thread-safe)
