"""Systems give the frame quantities constraint rows need (docs/concepts.md)."""

from .base import FrameKinematics, System
from .cartesian import CartesianState, CartesianSystem
from .manipulator import JointState, Manipulator

__all__ = ["CartesianState", "CartesianSystem", "FrameKinematics", "JointState", "Manipulator", "System"]
