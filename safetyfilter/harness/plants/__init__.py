"""Tracking robots: the plant that follows the filtered desired state in a simulation.

:class:`ComputedTorquePlant` needs Pinocchio: it is imported on first access, so this package does not load it.
"""

import importlib
from typing import TYPE_CHECKING

from .base import PerfectTracking, Plant, state_fields
from .double_integrator import PDDoubleIntegrator

if TYPE_CHECKING:  # for type checkers: at run time on first access (__getattr__)
    from .computed_torque import ComputedTorquePlant

_LAZY = {"ComputedTorquePlant": ".computed_torque"}  # name -> the module that holds it (imports Pinocchio)


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = ["ComputedTorquePlant", "PDDoubleIntegrator", "PerfectTracking", "Plant", "state_fields"]
