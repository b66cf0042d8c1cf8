"""Constraint rows ``h(x) <= 0``: geometry and each row's own ``gamma`` (docs/laws.md, docs/concepts.md)."""

from .base import Constraint
from .body import ArmClearance, BodySpheres, BoxObstacle, SelfClearance
from .cartesian import CartesianBox, HalfSpace, LinearPositionConstraint, Sphere
from .custom import FunctionConstraint, check_gradient
from .joint import JointBounds, JointPositionLimits, JointVelocityLimits, joint_limits
from .orientation import OrientationCone
from .set import ConstraintSet, Rows

__all__ = [
    "ArmClearance",
    "BodySpheres",
    "BoxObstacle",
    "CartesianBox",
    "Constraint",
    "ConstraintSet",
    "FunctionConstraint",
    "HalfSpace",
    "JointBounds",
    "JointPositionLimits",
    "JointVelocityLimits",
    "LinearPositionConstraint",
    "OrientationCone",
    "Rows",
    "SelfClearance",
    "Sphere",
    "check_gradient",
    "joint_limits",
]
