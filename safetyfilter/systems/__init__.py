"""Systems give the frame quantities constraint rows need (docs/concepts.md)."""

from .base import FrameKinematics, System
from .cartesian import CartesianKinematics, CartesianState, CartesianSystem
from .manipulator import JointState, Manipulator, ManipulatorKinematics

__all__ = ["CartesianKinematics", "CartesianState", "CartesianSystem", "FrameKinematics", "JointState", "Manipulator",
           "ManipulatorKinematics", "System"]
