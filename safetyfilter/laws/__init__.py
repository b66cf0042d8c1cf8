"""Invariance laws (see :mod:`safetyfilter.laws.base`)."""

from .base import *  # noqa: F403
from .base import (  # noqa: F401
    _INF,
    RECOVERY_STALL_TIME,
    RECOVERY_STEPS,
    VARIANTS,
    VIOLATION_TOL,
    _ConventionalKernel,
    _DiscreteKernel,
    _Kernel,
    _ReductionKernel,
)
