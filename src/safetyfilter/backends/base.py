"""The backend interface: ``(u_nom, A, b, law output)`` in, ``u`` and a status out. No robots here."""

from __future__ import annotations

import numpy as np

from .._fixed import FixedParameters
from ..problem import Problem, Status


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

    Parameters
    ----------
    backend : safetyfilter.backends.Backend
        The parameters it was compiled from.
    m : int
        Number of constraint rows.
    nu : int
        Number of inputs.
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

        Raises
        ------
        NotImplementedError
            On the base class: every bound backend implements it.
        """
        raise NotImplementedError


class Backend(FixedParameters):
    """Parameters of a correction backend; :meth:`Backend.bind` compiles it for a problem size."""

    name = "backend"

    def bind(self, m: int, nu: int) -> BoundBackend:
        """Compile for ``m`` rows and ``nu`` inputs (the filter calls this once, at construction).

        Parameters
        ----------
        m : int
            Number of constraint rows.
        nu : int
            Number of inputs.

        Returns
        -------
        safetyfilter.backends.BoundBackend
            The backend with its workspace preallocated; one per filter.

        Raises
        ------
        NotImplementedError
            On the base class: every backend implements it.
        """
        raise NotImplementedError

    def describe(self) -> dict:
        """Parameters, for report headers.

        Returns
        -------
        dict
            ``{"backend": name}`` and the backend's options.
        """
        return {"backend": self.name}
