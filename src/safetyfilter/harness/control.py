"""Control around the safety filter: the nominal admittance, references, human wrenches, tracking robots.

:class:`~safetyfilter.harness.JointSpaceNominal` and :class:`~safetyfilter.harness.ComputedTorquePlant` need
Pinocchio: they are imported on first access, so this module does not load it.
"""

from typing import TYPE_CHECKING

from .._lazy import lazy_attributes
from .nominal.admittance import CartesianAdmittance
from .nominal.base import Nominal
from .nominal.references import FixedPose, PoseTrajectory, Reference, quat_from_rotvec, smoothstep
from .plants.base import PerfectTracking, Plant, state_fields
from .plants.double_integrator import PDDoubleIntegrator
from .wrenches import Push, Pushes, RandomPushes, SampledWrench, WrenchProfile, ZeroWrench

if TYPE_CHECKING:  # for type checkers: at run time on first access (__getattr__)
    from .nominal.joint_space import JointSpaceNominal
    from .plants.computed_torque import ComputedTorquePlant

_PINOCCHIO = {  # name -> the module that holds it (imports Pinocchio)
    "JointSpaceNominal": "safetyfilter.harness.nominal.joint_space",
    "ComputedTorquePlant": "safetyfilter.harness.plants.computed_torque",
}
__getattr__, __dir__ = lazy_attributes(__name__, _PINOCCHIO)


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
    "WrenchProfile",
    "ZeroWrench",
    "quat_from_rotvec",
    "smoothstep",
    "state_fields",
]
