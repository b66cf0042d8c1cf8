"""safetyfilter: safety filters for robots.

A nominal command is supervised and corrected only when needed so that the robot never leaves a safe region
(invariance control with chattering reduction, Kimmel, Lawitzky and Hirche, and its QP generalization).
The data flow: state -> system kinematics -> constraint rows (h, hdot, A, b) -> law (Phi, active, zhat)
-> backend (u) -> integrator.

The top level holds what a user of the filter needs (``__all__``). The rest lives in its subpackage:

- the core: :mod:`safetyfilter.constraints`, :mod:`safetyfilter.systems`, :mod:`safetyfilter.laws`,
  :mod:`safetyfilter.backends`, :mod:`safetyfilter.braking`, ``safetyfilter.problem`` (what a law hands a
  backend), :mod:`safetyfilter.errors`;
- the evaluation harness, :mod:`safetyfilter.harness`: nominal controllers, plants, human wrenches,
  scenarios, :func:`~safetyfilter.harness.simulate`, :func:`~safetyfilter.harness.evaluate`, the bench, the
  reports, the figures and the CLI.

``import safetyfilter`` loads neither the harness nor Pinocchio (loaded when a :class:`Manipulator` is built)
nor matplotlib nor any QP solver (each is imported when a backend uses it). For convenience and for code
written against 0.1, the harness names ``simulate``, ``evaluate``, ``Trajectory``, ``JointSpaceNominal``,
``ComputedTorquePlant`` and the modules ``harness``, ``control``, ``scenarios``, ``metrics`` and ``plotting``
are also reachable as ``safetyfilter.<name>`` (imported on first access, not in ``__all__``), and so are the
0.1 top-level names that moved to a subpackage (``Law``, ``LawResult``, ``Problem``, ``Backend``, ...).
"""

from __future__ import annotations

import importlib

from . import _compat
from .backends import AnalyticBackend, QPBackend, backend
from .braking import braking_capacity
from .constraints import (
    ArmClearance,
    BodySpheres,
    BoxObstacle,
    CartesianBox,
    Constraint,
    ConstraintSet,
    FunctionConstraint,
    HalfSpace,
    JointPositionLimits,
    JointVelocityLimits,
    OrientationCone,
    SelfClearance,
    Sphere,
    check_gradient,
    joint_limits,
)
from .errors import ConfigurationError, SafetyFilterError, SolverNotInstalledError, StateError, StoreError
from .filter import FilterResult, SafetyFilter
from .laws import ChatteringReduction, DiscreteCBF, DiscreteInvarianceLaw, ExponentialCBF, InvarianceLaw, make_law
from .problem import Status
from .systems import CartesianState, CartesianSystem, JointState

__version__ = "0.1.0"

_compat.install()  # the old module paths (safetyfilter.sim, safetyfilter.control, ...) as aliases

_LAZY: dict[str, tuple[str, str | None]] = {
    # name -> (module, attribute or None for the module itself); imported on first access
    "Manipulator": ("safetyfilter.systems", "Manipulator"),
    "harness": ("safetyfilter.harness", None),
    "control": ("safetyfilter.harness.control", None),
    "scenarios": ("safetyfilter.harness.scenarios", None),
    "metrics": ("safetyfilter.harness.metrics", None),
    "plotting": ("safetyfilter.harness.plotting", None),
    "simulate": ("safetyfilter.harness.simulation", "simulate"),
    "Trajectory": ("safetyfilter.harness.simulation", "Trajectory"),
    "evaluate": ("safetyfilter.harness.metrics", "evaluate"),
    "JointSpaceNominal": ("safetyfilter.harness.nominal.joint_space", "JointSpaceNominal"),
    "ComputedTorquePlant": ("safetyfilter.harness.plants.computed_torque", "ComputedTorquePlant"),
    "load_results": ("safetyfilter.harness.store", "load_results"),
    # 0.1 top-level names that live in their subpackage now
    "Backend": ("safetyfilter.backends", "Backend"),
    "CvxpyBackend": ("safetyfilter.backends", "CvxpyBackend"),
    "Problem": ("safetyfilter.problem", "Problem"),
    "backend_names": ("safetyfilter.backends", "backend_names"),
    "BrakingCapacity": ("safetyfilter.braking", "BrakingCapacity"),
    "FrameKinematics": ("safetyfilter.systems", "FrameKinematics"),
    "LAW_NAMES": ("safetyfilter.laws", "LAW_NAMES"),
    "Law": ("safetyfilter.laws", "Law"),
    "LawResult": ("safetyfilter.problem", "LawResult"),
    "invariance_function": ("safetyfilter.laws", "invariance_function"),
    "stopping_distance": ("safetyfilter.laws", "stopping_distance"),
    "stopping_distance_inverse": ("safetyfilter.laws", "stopping_distance_inverse"),
}


def __getattr__(name: str):
    if name in _LAZY:
        module, attr = _LAZY[name]
        obj = importlib.import_module(module)
        return obj if attr is None else getattr(obj, attr)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "AnalyticBackend",
    "ArmClearance",
    "BodySpheres",
    "BoxObstacle",
    "CartesianBox",
    "CartesianState",
    "CartesianSystem",
    "ChatteringReduction",
    "ConfigurationError",
    "Constraint",
    "ConstraintSet",
    "DiscreteCBF",
    "DiscreteInvarianceLaw",
    "ExponentialCBF",
    "FilterResult",
    "FunctionConstraint",
    "HalfSpace",
    "InvarianceLaw",
    "JointPositionLimits",
    "JointState",
    "JointVelocityLimits",
    "Manipulator",
    "OrientationCone",
    "QPBackend",
    "SafetyFilter",
    "SafetyFilterError",
    "SelfClearance",
    "SolverNotInstalledError",
    "Sphere",
    "StateError",
    "Status",
    "StoreError",
    "backend",
    "braking_capacity",
    "check_gradient",
    "joint_limits",
    "make_law",
]
