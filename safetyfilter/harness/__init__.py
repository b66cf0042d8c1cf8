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

``safetyfilter.harness.control`` gathers the controllers, plants, references and wrenches in one namespace
(the old ``safetyfilter.control``).
"""

from __future__ import annotations

import importlib

from . import control, metrics, scenarios
from .control import (
    CartesianAdmittance,
    ComputedTorquePlant,
    FixedPose,
    JointSpaceNominal,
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

_LAZY = ("bench", "cli", "plotting", "report", "suites")


def __getattr__(name: str):
    # matplotlib (plotting) and rich (bench, report) load only when they are used
    if name in _LAZY:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
