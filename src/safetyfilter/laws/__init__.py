"""Invariance laws, one module each: from the rows ``(h, hdot)`` and the nominal pseudo input ``z_nom`` to
the correction.

Every law returns, per row (:class:`LawResult`):

- ``phi``: its invariance function of the current state;
- ``active``: the rows it constrains this step (the seed's set ``K``);
- ``zhat``: an upper bound on the pseudo input of each active row (``+inf`` elsewhere), used by inequality
  backends as ``A_K u + b_K <= zhat_K``;
- ``z``: the target pseudo input, ``z_nom`` on inactive rows, used by equality backends (eq. (14));
- ``binding``: rows whose target differs from the nominal (``z != z_nom``); ``switches`` counts its flips;
  ``any_binding`` says whether there is one.

For the conventional law and the corrected reduction ``z = min(z_nom, zhat)`` on active rows. A law is a
parameters object; :meth:`Law.bind` compiles it for one constraint set (its ``gamma`` and relative degrees)
into a kernel with preallocated arrays, whose ``evaluate`` is vectorized over rows (no Python loop per
row). :meth:`Law.evaluate` is the same as a pure function that allocates.

Modules: ``safetyfilter.laws.base`` (:class:`Law`, :func:`invariance_function`, the constants),
``safetyfilter.laws.conventional`` (:class:`~safetyfilter.InvarianceLaw`), ``safetyfilter.laws.reduction``
(:class:`~safetyfilter.ChatteringReduction`), ``safetyfilter.laws.discrete``
(:class:`~safetyfilter.DiscreteInvarianceLaw`) and
``safetyfilter.laws.cbf`` (the control barrier functions :class:`~safetyfilter.ExponentialCBF` and
:class:`~safetyfilter.DiscreteCBF`) and ``safetyfilter.laws.registry`` (the names:
:func:`~safetyfilter.make_law`). :class:`LawResult` lives in ``safetyfilter.problem`` (backends read it without
importing the laws).
"""

from .._validation import positive  # noqa: F401  (the old single module had these names)
from ..errors import ConfigurationError, check_options  # noqa: F401
from ..problem import LawResult
from .base import RECOVERY_STALL_TIME, RECOVERY_STEPS, VARIANTS, VIOLATION_TOL, Law, invariance_function  # noqa: F401
from .cbf import DiscreteCBF, ExponentialCBF
from .conventional import InvarianceLaw
from .discrete import DiscreteInvarianceLaw, stopping_distance, stopping_distance_inverse
from .reduction import ChatteringReduction
from .registry import LAW_DESCRIPTIONS, LAW_NAMES, LAW_OPTIONS, make_law

__all__ = [
    "LAW_DESCRIPTIONS",
    "LAW_NAMES",
    "LAW_OPTIONS",
    "RECOVERY_STALL_TIME",
    "RECOVERY_STEPS",
    "VIOLATION_TOL",
    "ChatteringReduction",
    "DiscreteCBF",
    "DiscreteInvarianceLaw",
    "ExponentialCBF",
    "InvarianceLaw",
    "Law",
    "LawResult",
    "invariance_function",
    "make_law",
    "stopping_distance",
    "stopping_distance_inverse",
]
