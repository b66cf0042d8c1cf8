"""Nominal controllers (what the human or the task commands, before the filter) and their references.

:class:`JointSpaceNominal` needs Pinocchio: it is imported on first access, so this package does not load it.
"""

from typing import TYPE_CHECKING

from ..._lazy import lazy_attributes
from .admittance import CartesianAdmittance
from .base import Nominal
from .references import FixedPose, PoseTrajectory, Reference, quat_from_rotvec, smoothstep

if TYPE_CHECKING:  # for type checkers: at run time on first access (__getattr__)
    from .joint_space import JointSpaceNominal

# the name -> the module that holds it (it imports Pinocchio)
__getattr__, __dir__ = lazy_attributes(__name__, {"JointSpaceNominal": ".joint_space"})


__all__ = ["CartesianAdmittance", "FixedPose", "JointSpaceNominal", "Nominal", "PoseTrajectory", "Reference",
           "quat_from_rotvec", "smoothstep"]
