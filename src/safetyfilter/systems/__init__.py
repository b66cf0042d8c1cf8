"""Systems give the frame quantities constraint rows need (docs/concepts.md).

:class:`Manipulator` (and :class:`ManipulatorKinematics`) load Pinocchio: they are imported on first use, so
``import safetyfilter`` does not load it.
"""

import importlib

from .base import INPUT_GROUPS, FrameKinematics, System
from .cartesian import CartesianKinematics, CartesianPredictor, CartesianState, CartesianSystem
from .joint_state import JointState

_PINOCCHIO = ("Manipulator", "ManipulatorKinematics", "ManipulatorPredictor")


def __getattr__(name: str):
    if name in _PINOCCHIO:
        return getattr(importlib.import_module(".manipulator", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["INPUT_GROUPS", "CartesianKinematics", "CartesianPredictor", "CartesianState", "CartesianSystem",
           "FrameKinematics", "JointState", "Manipulator", "ManipulatorKinematics", "ManipulatorPredictor", "System"]
