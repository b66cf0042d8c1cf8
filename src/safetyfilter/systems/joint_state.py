"""The joint state of a :class:`~safetyfilter.Manipulator`, in a module without Pinocchio (importing it is cheap)."""

from __future__ import annotations

import numpy as np

from .._validation import as_vector, strict_keywords
from ..errors import StateError


@strict_keywords
class JointState:
    """Joint position ``q`` (nq,) and velocity ``v`` (nv,), copied and validated (1-D, no NaN or inf).

    The sizes are checked against a robot by :meth:`Manipulator.validate_state` (or :meth:`Manipulator.state`,
    which builds a state and checks it). ``nq == nv`` for revolute and prismatic joints; Pinocchio's
    configuration space is used as is for others (a continuous joint has ``nq = 2``: ``(cos, sin)``).

    Parameters
    ----------
    q : array_like
        The joint configuration (nq,).
    v : array_like, optional
        The joint velocity (nv,); default zeros like ``q``.

    Raises
    ------
    ValueError
        ``q`` or ``v`` not 1-D, or containing NaN or inf.
    TypeError
        ``q`` or ``v`` not numbers.
    """

    __slots__ = ("q", "v")

    def __init__(self, q, v=None):
        self.q = as_vector(q, "q", error=StateError)
        self.v = np.zeros_like(self.q) if v is None else as_vector(v, "v", error=StateError)

    def copy(self) -> JointState:
        """An independent copy.

        Returns
        -------
        safetyfilter.JointState
        """
        new = JointState.__new__(JointState)
        new.q, new.v = self.q.copy(), self.v.copy()
        return new

    def __repr__(self) -> str:
        return f"JointState(q={np.array2string(self.q)}, v={np.array2string(self.v)})"
