"""The nominal controller interface: what the safety filter supervises."""

from __future__ import annotations

import numpy as np


class Nominal:
    """A nominal controller: the command the robot would get without a safety filter.

    ``command(t, state, wrench, out)`` writes the nominal input ``u_nom`` (``input_dim``,) for the (desired)
    state at time ``t`` under the human wrench ``[f, tau]`` (6,) into ``out`` and returns it. ``reset(times)``
    is called once before a run with its time grid, so that a controller can precompute what depends on time
    only (a moving reference); ``command`` must still work at any ``t`` without it.

    Attributes
    ----------
    input_dim : int
        Size of the command (6 on the Cartesian system, ``nv`` on a manipulator).
    """

    input_dim = 6

    def reset(self, times: np.ndarray) -> None:
        """Prepare a run on the time grid ``times`` (N,).

        Parameters
        ----------
        times : numpy.ndarray
            (N,) the run's sample times in seconds.
        """

    def command(self, t: float, state, wrench: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Write the nominal command at time ``t`` into ``out``.

        Parameters
        ----------
        t : float
            Time in seconds.
        state
            The (desired) state the command acts on.
        wrench : numpy.ndarray
            (6,) the human wrench ``[f, tau]`` (N, N m).
        out : numpy.ndarray
            (input_dim,) buffer.

        Returns
        -------
        numpy.ndarray
            ``out``, holding ``u_nom``.

        Raises
        ------
        NotImplementedError
            On the base class: every nominal controller implements it.
        """
        raise NotImplementedError

    def describe(self) -> dict:
        """Parameters, for report headers.

        Returns
        -------
        dict
            Names to JSON-serializable values (at least ``"nominal"``).
        """
        return {"nominal": type(self).__name__}
