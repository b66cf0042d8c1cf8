"""The nominal controller interface: what the safety filter supervises."""

from __future__ import annotations

import numpy as np


class Nominal:
    """A nominal controller: the command the robot would get without a safety filter.

    ``command(t, state, wrench, out)`` writes the nominal input ``u_nom`` (``input_dim``,) for the (desired)
    state at time ``t`` under the human wrench ``[f, tau]`` (6,) into ``out`` and returns it. ``reset(times)``
    is called once before a run with its time grid, so that a controller can precompute what depends on time
    only (a moving reference); ``command`` must still work at any ``t`` without it.
    """

    input_dim = 6

    def reset(self, times: np.ndarray) -> None:
        """Prepare a run on the time grid ``times`` (N,)."""

    def command(self, t: float, state, wrench: np.ndarray, out: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def describe(self) -> dict:
        """Parameters, for report headers."""
        return {"nominal": type(self).__name__}
