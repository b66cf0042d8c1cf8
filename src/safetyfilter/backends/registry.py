"""Backends by their command-line names: ``analytic``, ``qp:<solver>``, ``cvxpy:<solver>``."""

from __future__ import annotations

from ..errors import ConfigurationError, check_options
from .analytic import AnalyticBackend
from .base import Backend
from .solvers import FAMILIES, SOLVERS, installed_solvers

ANALYTIC_OPTIONS = ("rcond",)
"""The options of ``backend("analytic", ...)``."""
QP_OPTIONS = ("mode", "u_min", "u_max", "weight", "slack_penalty", "settings", "check_tol")
"""The options of ``backend("qp:<solver>", ...)`` and ``backend("cvxpy:<solver>", ...)``."""


def backend(name: str, **options) -> Backend:
    """Build a backend from its name; ``options`` go to the backend's constructor.

    ``qp:<solver>`` and ``cvxpy:<solver>`` take the :class:`QPBackend` options (``QP_OPTIONS``: ``mode``,
    ``u_min``, ``u_max``, ``weight``, ``slack_penalty``, ``settings``, ``check_tol``); ``analytic`` takes only
    ``rcond`` (it has no bounds, weight or slack: any other option is refused). An unknown backend, solver or
    option is a :class:`~safetyfilter.ConfigurationError` (a ValueError) listing the valid ones; a known
    solver that is not installed is a :class:`~safetyfilter.SolverNotInstalledError` (an ImportError)
    naming the pip extra that brings it.

    Parameters
    ----------
    name : str
        ``analytic``, ``qp:<solver>`` or ``cvxpy:<solver>`` (:func:`~safetyfilter.backends.backend_names`).
    **options
        The backend's constructor options.

    Returns
    -------
    safetyfilter.backends.Backend

    Raises
    ------
    safetyfilter.ConfigurationError
        An unknown backend, solver or option.
    safetyfilter.SolverNotInstalledError
        A known solver that is not installed.
    TypeError
        ``name`` is not a string.
    """
    if not isinstance(name, str):
        raise TypeError(f"backend name must be a string, got {type(name).__name__}")
    if name == "analytic":
        check_options(options, ANALYTIC_OPTIONS, "backend 'analytic'")
        return AnalyticBackend(**options)
    family, sep, solver = name.partition(":")
    if sep and family in FAMILIES:
        if family == "qp":
            from .qp import QPBackend as cls
        else:
            from .cvxpy_backend import CvxpyBackend as cls
        check_options(options, QP_OPTIONS, f"backend {name!r}")
        return cls(solver=solver, **options)
    raise ConfigurationError(f"unknown backend {name!r}; available: {', '.join(backend_names())} "
                     f"(forms: analytic, qp:<solver>, cvxpy:<solver>)")


def backend_names() -> list[str]:
    """The backend names usable here (installed solvers only; nothing is imported to find out).

    Returns
    -------
    list of str
        The names :func:`~safetyfilter.backend` can build here: ``analytic`` and those whose solver is installed.
    """
    return ["analytic"] + [f"{family}:{s}" for family in FAMILIES for s in installed_solvers(family)]


def solver_table() -> list[tuple[str, bool, str]]:
    """Every backend this package knows: ``(name, installed here, how to install it)``."""
    return [(spec.label, spec.installed(), spec.install_hint) for family in FAMILIES
            for spec in SOLVERS[family].values()]
