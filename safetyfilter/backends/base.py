"""The backend interface: ``(u_nom, A, b, law output)`` in, ``u`` and a status out. No robots here."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from ..laws import LawResult


class Status(str, Enum):
    """What a filter step did. Every :class:`~safetyfilter.FilterResult` carries one.

    - ``ok``: no row binds, ``u = u_nom``;
    - ``corrected``: ``u`` corrected and every constraint of the backend met;
    - ``overconstrained``: analytic backend with more active rows than inputs or a rank-deficient ``A_K``:
      ``u`` is the least-squares correction, the rows are not all met;
    - ``relaxed``: QP infeasible as posed, solved with slack on the rows (``slack`` says by how much), within
      the input bounds and violating the rows no more than the fallback would;
    - ``inaccurate``: the solver returned, but its solution violates its own rows or bounds by more than 1e-6
      (a solution outside the input bounds is clipped into them: a command outside them is never returned);
    - ``fallback``: the solver failed (error, NaN or inf, a malformed solution, infeasible without slack, or a
      solution worse than the fallback); ``u`` is the documented fallback of the backend, or the filter's last
      resort when the backend itself fails (:class:`~safetyfilter.SafetyFilter`);
    - ``recovering``: the state is outside the set (some row has ``h > 1e-9``); ``u`` holds every row that
      holds and brings the violated rows back as fast as those rows and the input bounds allow (strict
      priority: where both cannot be had, the held rows win and ``detail`` says so). It replaces ``ok`` and
      ``corrected`` until the state is admissible again; a failed step is still ``fallback``.

    Every status but ``ok`` and ``corrected`` comes with ``FilterResult.detail`` saying why.
    """

    OK = "ok"
    CORRECTED = "corrected"
    OVERCONSTRAINED = "overconstrained"
    RELAXED = "relaxed"
    INACCURATE = "inaccurate"
    FALLBACK = "fallback"
    RECOVERING = "recovering"

    def __str__(self) -> str:
        return self.value


@dataclass(eq=False)
class Problem:
    """One step's data, filled in place by the filter and read by the backend.

    ``A`` (m, nu), ``b`` (m,) of ``z = A u + b`` over all rows; ``law`` holds ``active``, ``zhat``, ``z`` (the
    law's target, ``FilterResult.z_law``), ``binding``. Backends must not modify these arrays.
    """

    u_nom: np.ndarray
    A: np.ndarray
    b: np.ndarray
    z_nom: np.ndarray
    law: LawResult


class BoundBackend:
    """A backend compiled for ``m`` rows and ``nu`` inputs, with its workspace preallocated.

    The contract of :meth:`solve`, which a user-written backend meets too: write the command into ``u`` (a
    float64 array of shape ``(nu,)``; the filter copies it out after every call), on ``relaxed`` the
    relaxation of each row into ``slack`` (m,), set ``detail`` (``None``, or why the step is not plainly
    ``ok``/``corrected``, in words) and ``violation`` (the largest violation of the backend's own rows and
    bounds by ``u``; ``None`` lets the filter compute it against the law's bounds on the active rows), and
    return a :class:`~safetyfilter.Status`. The filter checks the result: an exception, a status that is not a
    :class:`~safetyfilter.Status`, or a ``u`` that is not a finite float array of shape ``(nu,)`` gives ``fallback``
    (see :class:`~safetyfilter.SafetyFilter`).

    ``u_min``, ``u_max``: the input bounds (nu,) it enforces, ``None`` if it has none (the filter checks the
    rows' braking against them, see :mod:`safetyfilter.braking`).
    """

    u_min: np.ndarray | None = None
    u_max: np.ndarray | None = None

    def __init__(self, backend: Backend, m: int, nu: int):
        self.backend, self.m, self.nu = backend, m, nu
        self.u = np.zeros(nu)
        self.slack = np.zeros(m)
        self.detail: str | None = None
        self.violation: float | None = 0.0

    def solve(self, problem: Problem) -> Status:
        """Write the command into ``self.u`` (and ``self.slack``, ``self.detail``, ``self.violation``) and
        return the status (class docstring).

        Parameters
        ----------
        problem : Problem
            this step's rows and the law's output (read only).

        Returns
        -------
        safetyfilter.Status
        """
        raise NotImplementedError


class Backend:
    """Parameters of a correction backend; :meth:`Backend.bind` compiles it for a problem size."""

    name = "backend"

    def bind(self, m: int, nu: int) -> BoundBackend:
        raise NotImplementedError

    def describe(self) -> dict:
        return {"backend": self.name}
