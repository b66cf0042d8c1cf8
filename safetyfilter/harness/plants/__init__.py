"""Tracking robots: the plant that follows the filtered desired state in a simulation."""

from .base import PerfectTracking, Plant, state_fields
from .computed_torque import ComputedTorquePlant
from .double_integrator import PDDoubleIntegrator

__all__ = ["ComputedTorquePlant", "PDDoubleIntegrator", "PerfectTracking", "Plant", "state_fields"]
