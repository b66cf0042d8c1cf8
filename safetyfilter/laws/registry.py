"""The laws by name: :data:`LAW_NAMES`, :data:`LAW_DESCRIPTIONS`, :data:`LAW_OPTIONS`, :func:`make_law`."""

from __future__ import annotations

from ..errors import ConfigurationError, check_options
from .base import Law
from .conventional import InvarianceLaw
from .discrete import DiscreteInvarianceLaw
from .reduction import ChatteringReduction

LAW_NAMES = ("conventional", "reduced-paper", "reduced", "discrete")
"""Names used on the command line and by :func:`make_law`."""

LAW_DESCRIPTIONS = {
    "conventional": "seed eq. (13): z <= gamma (or 0 moving away) once Phi >= 0; continuous time",
    "reduced-paper": "seed eqs. (19)-(24) as printed (root taken with +), for comparison",
    "reduced": "chattering reduction, derivation redone: lands on Phi = 0 one Euler step ahead",
    "discrete": "exact for the sampled system: the next state stays in the discrete viability kernel",
}
"""One line per law, for ``safetyfilter list`` and reports."""


LAW_OPTIONS: dict[str, tuple[str, ...]] = {
    "conventional": (),
    "reduced-paper": ("n", "g", "gamma_min"),
    "reduced": ("n", "g", "gamma_min"),
    "discrete": ("gamma_min",),
}
"""The options each law name takes in :func:`make_law` (besides ``dt``)."""


def make_law(name: str, dt: float | None = None, **params) -> Law:
    """Build a law from its command-line name.

    Parameters
    ----------
    name : ``conventional``, ``reduced`` (corrected), ``reduced-paper`` or ``discrete`` (``LAW_NAMES``).
    dt : the integrator step; required by all but ``conventional`` (which has none and ignores it).
    params : the law's options, ``LAW_OPTIONS`` (``n``, ``g``, ``gamma_min`` for the reductions,
        ``gamma_min`` for ``discrete``, none for ``conventional``).

    Returns
    -------
    Law

    Raises
    ------
    ConfigurationError
        an unknown name, a missing ``dt``, or an option the law does not take (named, with the valid ones).
    """
    if name not in LAW_NAMES:
        raise ConfigurationError(f"unknown law {name!r}; choose one of {', '.join(LAW_NAMES)}")
    check_options(params, LAW_OPTIONS[name], f"the {name!r} law")
    if name == "conventional":
        return InvarianceLaw()
    if dt is None:
        raise ConfigurationError(f"the {name!r} law needs dt (the integrator step)")
    if name == "discrete":
        return DiscreteInvarianceLaw(dt, **params)
    return ChatteringReduction(dt, variant="paper" if name == "reduced-paper" else "corrected", **params)
