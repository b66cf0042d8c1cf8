"""Nominal controllers (what the human or the task commands, before the filter) and their references."""

from .admittance import CartesianAdmittance
from .base import Nominal
from .joint_space import JointSpaceNominal
from .references import FixedPose, PoseTrajectory, Reference, quat_from_rotvec, smoothstep

__all__ = ["CartesianAdmittance", "FixedPose", "JointSpaceNominal", "Nominal", "PoseTrajectory", "Reference",
           "quat_from_rotvec", "smoothstep"]
