"""Correction backends: they turn ``(u_nom, A_K, b_K, zhat_K)`` into ``u`` and a status."""

from .analytic import AnalyticBackend
from .base import Backend, BoundBackend, Problem, Status
from .cvxpy_backend import CvxpyBackend
from .qp import QPBackend
from .registry import backend, backend_names
from .solvers import SOLVERS, SolverSpec

__all__ = ["SOLVERS", "AnalyticBackend", "Backend", "BoundBackend", "CvxpyBackend", "Problem", "QPBackend",
           "SolverSpec", "Status", "backend", "backend_names"]
