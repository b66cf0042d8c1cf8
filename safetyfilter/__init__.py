"""safetyfilter: safety filters for robots.

A nominal command is supervised and corrected only when needed so that the robot never leaves a safe region
(invariance control with chattering reduction, Kimmel, Lawitzky and Hirche, and its QP generalization).
The data flow: state -> system kinematics -> constraint rows (h, hdot, A, b) -> law (Phi, active, zhat)
-> backend (u) -> integrator.
"""

from . import control, metrics, scenarios
from .backends import AnalyticBackend, Backend, CvxpyBackend, Problem, QPBackend, Status, backend, backend_names
from .braking import BrakingCapacity, braking_capacity
from .cbf import DiscreteCBF, ExponentialCBF
from .constraints import (
    CartesianBox,
    Constraint,
    ConstraintSet,
    FunctionConstraint,
    HalfSpace,
    JointPositionLimits,
    JointVelocityLimits,
    OrientationCone,
    Sphere,
    joint_limits,
)
from .control import ComputedTorquePlant, JointSpaceNominal
from .errors import ConfigurationError, SafetyFilterError, SolverNotInstalledError, StateError
from .filter import FilterResult, SafetyFilter
from .laws import (
    LAW_NAMES,
    ChatteringReduction,
    DiscreteInvarianceLaw,
    InvarianceLaw,
    Law,
    LawResult,
    invariance_function,
    make_law,
    stopping_distance,
    stopping_distance_inverse,
)
from .metrics import evaluate
from .sim import Trajectory, simulate
from .store import load_results
from .systems import CartesianState, CartesianSystem, FrameKinematics, JointState, Manipulator

__version__ = "0.1.0"


def __getattr__(name: str):
    # matplotlib is imported only when plotting is used
    if name == "plotting":
        import importlib

        return importlib.import_module(".plotting", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = [
    "LAW_NAMES",
    "AnalyticBackend",
    "Backend",
    "BrakingCapacity",
    "CartesianBox",
    "CartesianState",
    "CartesianSystem",
    "ChatteringReduction",
    "ComputedTorquePlant",
    "ConfigurationError",
    "Constraint",
    "ConstraintSet",
    "CvxpyBackend",
    "DiscreteCBF",
    "DiscreteInvarianceLaw",
    "ExponentialCBF",
    "FilterResult",
    "FrameKinematics",
    "FunctionConstraint",
    "HalfSpace",
    "InvarianceLaw",
    "JointPositionLimits",
    "JointSpaceNominal",
    "JointState",
    "JointVelocityLimits",
    "Law",
    "LawResult",
    "Manipulator",
    "OrientationCone",
    "Problem",
    "QPBackend",
    "SafetyFilter",
    "SafetyFilterError",
    "SolverNotInstalledError",
    "Sphere",
    "StateError",
    "Status",
    "Trajectory",
    "__version__",
    "backend",
    "backend_names",
    "braking_capacity",
    "control",
    "evaluate",
    "invariance_function",
    "joint_limits",
    "load_results",
    "make_law",
    "metrics",
    "plotting",
    "scenarios",
    "simulate",
    "stopping_distance",
    "stopping_distance_inverse",
]
