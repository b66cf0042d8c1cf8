"""The tracking robot: it follows the filtered desired trajectory, with the human wrench acting on it.

The safety filter shapes the *desired* trajectory; a real robot follows it with a lag and yields to the
person's push, so its *actual* pose can cross a boundary the desired one never crosses (``overshoot_actual``).
"""

from __future__ import annotations

import numpy as np


def state_fields(state) -> dict[str, np.ndarray]:
    """The arrays that make up a state, by field name (the live arrays, not copies).

    A state may say so itself with a ``fields()`` method; otherwise every ndarray attribute in its
    ``__slots__`` or ``__dict__`` counts (``position``, ``quaternion``, ``twist`` for a
    :class:`~safetyfilter.CartesianState`).

    Parameters
    ----------
    state
        A state object (e.g. :class:`~safetyfilter.CartesianState` or :class:`~safetyfilter.JointState`).

    Returns
    -------
    dict
        Field name to the state's own :class:`numpy.ndarray`.

    Raises
    ------
    TypeError
        The state has no ``fields()`` method and no ndarray attribute.
    """
    fields = getattr(state, "fields", None)
    if callable(fields):
        return dict(fields())
    names = [n for cls in type(state).__mro__ for n in getattr(cls, "__slots__", ())]
    names += list(getattr(state, "__dict__", {}))
    out = {}
    for n in names:
        value = getattr(state, n, None)
        if isinstance(value, np.ndarray) and n not in out:
            out[n] = value
    if not out:
        raise TypeError(f"cannot find the arrays of a {type(state).__name__}: give it a fields() method")
    return out


class Plant:
    """Base class of the tracking robots; ``simulate`` duck-types against this interface.

    - ``reset(desired_state)``: the actual robot starts at the desired state (a copy of it);
    - ``step(desired_state, desired_accel, wrench)``: advance the actual robot by one ``dt`` towards the
      desired state *at the end of the step* (the setpoint the robot's controller holds during it), given
      the desired acceleration of the step and the human wrench ``[f, tau]`` (6,) acting on the robot;
    - ``state``: the actual state, of the desired state's type; update it in place (the same arrays every
      step) and the simulation records it without looking its arrays up again;
    - ``saturated``: whether the actuators saturated during the last step;
    - ``exact``: True if the actual state always equals the desired one (then the simulation skips
      evaluating the rows on it).

    Parameters
    ----------
    dt : float, optional
        The step in seconds (``None``: the simulation's).

    Attributes
    ----------
    dt : float or None
        The step in seconds.
    state
        The actual state (``None`` before :meth:`reset`).
    saturated : bool
        Whether the actuators saturated during the last step.
    exact : bool
        Whether the actual state always equals the desired one.
    """

    exact = False

    def __init__(self, dt: float | None = None):
        self.dt = dt
        self.state = None
        self.saturated = False

    def reset(self, desired_state) -> None:
        """Start the actual robot at (a copy of) the desired state.

        Parameters
        ----------
        desired_state
            The desired state at the start of the run; it must have a ``copy()`` method.
        """
        self.state = desired_state.copy()
        self.saturated = False

    def step(self, desired_state, desired_accel: np.ndarray, wrench: np.ndarray) -> None:
        """Advance ``state`` by one ``dt`` towards ``desired_state``, in place.

        Parameters
        ----------
        desired_state
            The desired state at the end of the step.
        desired_accel : numpy.ndarray
            The desired acceleration during the step (the filtered command).
        wrench : numpy.ndarray
            (6,) the human wrench ``[f, tau]`` on the robot (N, N m).

        Raises
        ------
        NotImplementedError
            On the base class: every plant implements it.
        """
        raise NotImplementedError

    def describe(self) -> dict:
        """Parameters, for report headers.

        Returns
        -------
        dict
            Names to JSON-serializable values (at least ``"plant"``).
        """
        return {"plant": type(self).__name__}


class PerfectTracking(Plant):
    """A robot that is exactly where it is told to be, whatever the person does (``actual == desired``).

    Parameters
    ----------
    dt : float, optional
        The step in seconds (``None``: the simulation's); a perfect tracker's state does not depend on it.
    """

    exact = True

    def reset(self, desired_state) -> None:
        super().reset(desired_state)
        self._source = None

    def step(self, desired_state, desired_accel, wrench) -> None:
        """Copy ``desired_state`` into ``state`` (``desired_accel`` and ``wrench`` have no effect).

        Parameters
        ----------
        desired_state
            The desired state at the end of the step.
        desired_accel : numpy.ndarray
            Unused.
        wrench : numpy.ndarray
            Unused: a perfect tracker does not yield.

        Raises
        ------
        TypeError
            The state's arrays cannot be found (see :func:`state_fields`).
        ValueError
            ``desired_state`` has a different number of arrays than the state it started from.
        """
        if desired_state is not self._source:  # pair the arrays once per desired-state object
            self._source = desired_state
            self._pairs = list(zip(state_fields(self.state).values(), state_fields(desired_state).values(),
                                   strict=True))
        for dst, src in self._pairs:
            dst[...] = src

    def _track(self, desired: dict, desired_accel, wrench) -> tuple[dict, np.ndarray, None]:
        """:meth:`step` after step along a whole desired trajectory (``desired``: field -> (N, ...) the desired
        state at the end of each step): the actual states at the start of the steps (this state, then the
        desired ones), never saturated; the plant ends on the last desired state."""
        start = state_fields(self.state)
        if list(start) != list(desired):
            raise ValueError(f"the desired states have the fields {list(desired)}, the plant's state {list(start)}")
        actual = {k: np.concatenate([arr.reshape(1, *arr.shape), desired[k][:-1]]) for k, arr in start.items()}
        for k, arr in start.items():
            if len(desired[k]):
                arr[...] = desired[k][-1]
        return actual, np.zeros(len(next(iter(desired.values()))), dtype=bool), None

    _track.step = step  # the step it replays: a subclass that overrides step is stepped step by step

    def describe(self) -> dict:
        return {"plant": "perfect"}
