"""The evaluation harness around the safety filter: what runs it and judges it, not part of it.

- ``safetyfilter.harness.nominal``: nominal controllers (the Cartesian admittance, the joint-space nominal)
  and the references they track;
- ``safetyfilter.harness.plants``: the tracking robots (perfect tracking, the PD double integrator,
  computed torque on a manipulator);
- ``safetyfilter.harness.wrenches``: human wrenches (pushes, random pushes, sampled wrenches);
- :mod:`safetyfilter.harness.scenarios`: scenarios by name;
- ``safetyfilter.harness.simulation``: :func:`simulate` and the recorded :class:`Trajectory`;
- :mod:`safetyfilter.harness.metrics`: :func:`evaluate` and the metrics of a trajectory;
- ``safetyfilter.harness.bench``, ``safetyfilter.harness.suites``, ``safetyfilter.harness.report``:
  the benchmark grid, its named suites and its output formats;
- :mod:`safetyfilter.harness.plotting` (matplotlib, imported on first use) and ``safetyfilter.harness.cli``.

Importing the harness loads neither matplotlib nor Pinocchio: :class:`JointSpaceNominal` and
:class:`ComputedTorquePlant` (built on a :class:`~safetyfilter.Manipulator`) are imported on first access, and
the ``panda-*`` scenarios import them when they are built.

``safetyfilter.harness.control`` gathers the controllers, plants, references and wrenches in one namespace
(the old ``safetyfilter.control``).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from . import control, metrics, scenarios
from .control import (
    CartesianAdmittance,
    FixedPose,
    Nominal,
    PDDoubleIntegrator,
    PerfectTracking,
    Plant,
    PoseTrajectory,
    Push,
    Pushes,
    RandomPushes,
    Reference,
    SampledWrench,
    WrenchProfile,
    ZeroWrench,
    quat_from_rotvec,
    smoothstep,
    state_fields,
)
from .metrics import evaluate
from .simulation import Trajectory, simulate

if TYPE_CHECKING:  # for type checkers: at run time on first access (__getattr__)
    from .control import ComputedTorquePlant, JointSpaceNominal

_LAZY = ("bench", "cli", "plotting", "report", "suites")
_PINOCCHIO = ("ComputedTorquePlant", "JointSpaceNominal")


def __getattr__(name: str):
    # matplotlib (plotting) and rich (bench, report) load only when they are used, Pinocchio when a class
    # built on a Manipulator is
    if name in _LAZY:
        return importlib.import_module(f".{name}", __name__)
    if name in _PINOCCHIO:
        return getattr(control, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY) | set(_PINOCCHIO))


__all__ = [
    "CartesianAdmittance",
    "ComputedTorquePlant",
    "FixedPose",
    "JointSpaceNominal",
    "Nominal",
    "PDDoubleIntegrator",
    "PerfectTracking",
    "Plant",
    "PoseTrajectory",
    "Push",
    "Pushes",
    "RandomPushes",
    "Reference",
    "SampledWrench",
    "Trajectory",
    "WrenchProfile",
    "ZeroWrench",
    "control",
    "evaluate",
    "metrics",
    "quat_from_rotvec",
    "scenarios",
    "simulate",
    "smoothstep",
    "state_fields",
]
