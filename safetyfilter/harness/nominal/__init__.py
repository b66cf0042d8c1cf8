"""Nominal controllers (what the human or the task commands, before the filter) and their references.

:class:`JointSpaceNominal` needs Pinocchio: it is imported on first access, so this package does not load it.
"""

import importlib
from typing import TYPE_CHECKING

from .admittance import CartesianAdmittance
from .base import Nominal
from .references import FixedPose, PoseTrajectory, Reference, quat_from_rotvec, smoothstep

if TYPE_CHECKING:  # for type checkers: at run time on first access (__getattr__)
    from .joint_space import JointSpaceNominal

_LAZY = {"JointSpaceNominal": ".joint_space"}  # name -> the module that holds it (imports Pinocchio)


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = ["CartesianAdmittance", "FixedPose", "JointSpaceNominal", "Nominal", "PoseTrajectory", "Reference",
           "quat_from_rotvec", "smoothstep"]
