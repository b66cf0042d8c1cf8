"""Control around the safety filter: the nominal admittance, references, human wrenches, tracking robots."""

from .nominal.admittance import CartesianAdmittance
from .nominal.base import Nominal
from .nominal.joint_space import JointSpaceNominal
from .nominal.references import FixedPose, PoseTrajectory, Reference, quat_from_rotvec, smoothstep
from .plants.base import PerfectTracking, Plant, state_fields
from .plants.computed_torque import ComputedTorquePlant
from .plants.double_integrator import PDDoubleIntegrator
from .wrenches import Push, Pushes, RandomPushes, SampledWrench, WrenchProfile, ZeroWrench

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
