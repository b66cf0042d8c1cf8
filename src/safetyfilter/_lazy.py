"""Attributes of a module imported on first access (PEP 562), for names whose module loads something heavy."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable


def lazy_attributes(module: str, names: dict[str, str]) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of ``module`` whose ``names`` load on first access.

    Parameters
    ----------
    module : str
        The module's ``__name__``.
    names : dict of str to str
        Attribute name to the module that holds it (absolute, or relative to ``module`` with a leading dot).

    Returns
    -------
    tuple of callable
        ``__getattr__`` (raises ``AttributeError`` for any other name) and ``__dir__``.
    """

    def __getattr__(name: str):
        if name not in names:
            raise AttributeError(f"module {module!r} has no attribute {name!r}")
        return getattr(importlib.import_module(names[name], module), name)

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[module])) | set(names))

    return __getattr__, __dir__
