"""Tracking robots: the plant that follows the filtered desired state in a simulation.

:class:`ComputedTorquePlant` needs Pinocchio: it is imported on first access, so this package does not load it.
"""

from typing import TYPE_CHECKING

from ..._lazy import lazy_attributes
from .base import PerfectTracking, Plant, state_fields
from .double_integrator import PDDoubleIntegrator

if TYPE_CHECKING:  # for type checkers: at run time on first access (__getattr__)
    from .computed_torque import ComputedTorquePlant

# the name -> the module that holds it (it imports Pinocchio)
__getattr__, __dir__ = lazy_attributes(__name__, {"ComputedTorquePlant": ".computed_torque"})


__all__ = ["ComputedTorquePlant", "PDDoubleIntegrator", "PerfectTracking", "Plant", "state_fields"]
