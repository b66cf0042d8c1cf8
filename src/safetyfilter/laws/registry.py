"""The laws by name: :data:`LAW_NAMES`, :data:`LAW_DESCRIPTIONS`, :data:`LAW_OPTIONS`, :func:`make_law`."""

from __future__ import annotations

import inspect

from .._validation import positive
from ..errors import ConfigurationError, check_options
from .base import Law
from .cbf import DiscreteCBF, ExponentialCBF
from .conventional import InvarianceLaw
from .discrete import DiscreteInvarianceLaw
from .reduction import ChatteringReduction

LAW_NAMES = ("conventional", "reduced-paper", "reduced", "discrete", "ecbf", "dcbf")
"""Names used on the command line and by :func:`make_law`."""

LAW_DESCRIPTIONS = {
    "conventional": "seed eq. (13): z <= gamma (or 0 moving away) once Phi >= 0; continuous time",
    "reduced-paper": "seed eqs. (19)-(24) as printed (root taken with +), for comparison",
    "reduced": "chattering reduction, derivation redone: lands on Phi = 0 one Euler step ahead",
    "discrete": "exact for the sampled system: the next state stays in the discrete viability kernel",
    "ecbf": "exponential CBF: z <= -k1 hdot - k0 h on every row, every step (-alpha h on rate rows)",
    "dcbf": "discrete-time CBF on the Euler model: h_(k+1) <= (1 - gamma) h_k, high-order form",
}
"""One line per law, for ``safetyfilter list`` and reports."""


_CLASSES = {
    "conventional": InvarianceLaw,
    "reduced-paper": ChatteringReduction,
    "reduced": ChatteringReduction,
    "discrete": DiscreteInvarianceLaw,
    "ecbf": ExponentialCBF,
    "dcbf": DiscreteCBF,
}
"""The class each law name builds."""

_FIXED_BY_NAME = ("self", "dt", "variant")
"""Constructor parameters that are not options: ``dt`` is :func:`make_law`'s own, the name fixes ``variant``."""


def _constructor_options(cls: type) -> tuple[str, ...]:
    return tuple(p.name for p in inspect.signature(cls.__init__).parameters.values()
                 if p.name not in _FIXED_BY_NAME
                 and p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY))


LAW_OPTIONS: dict[str, tuple[str, ...]] = {name: _constructor_options(cls) for name, cls in _CLASSES.items()}
"""The options each law name takes in :func:`make_law` (besides ``dt``): its class's constructor keywords
(``recovery`` for ``conventional``; ``n``, ``g``, ``gamma_min`` for the reductions; ``gamma_min`` for
``discrete``; ``k0``, ``k1``, ``alpha``, ``poles`` for ``ecbf``; ``gamma1``, ``gamma2`` for ``dcbf``)."""

_CONTINUOUS_LAWS = ("conventional", "ecbf")
"""The laws without a ``dt`` of their own (continuous time: the filter gives them the system's step)."""


def make_law(name: str, dt: float | None = None, **params) -> Law:
    """Build a law from its command-line name.

    Parameters
    ----------
    name : ``conventional``, ``reduced`` (corrected), ``reduced-paper``, ``discrete``, ``ecbf`` or ``dcbf``
        (``LAW_NAMES``; the last two are the control barrier functions of ``safetyfilter.laws.cbf``).
    dt : the integrator step; required by all but ``conventional`` and ``ecbf``, which are continuous-time
        laws that take their step from the system when the filter binds them: for those two a ``dt`` given
        here must still be a finite number > 0 (so that a loop over ``LAW_NAMES`` may pass one to every law),
        and is not kept.
    params : the law's options, ``LAW_OPTIONS`` (``n``, ``g``, ``gamma_min`` for the reductions,
        ``gamma_min`` for ``discrete``, ``k0``, ``k1``, ``alpha`` or ``poles`` for ``ecbf``, ``gamma1``,
        ``gamma2`` for ``dcbf``, ``recovery`` for ``conventional``): the keywords of the law's class.

    Returns
    -------
    Law

    Raises
    ------
    ConfigurationError
        an unknown name, a missing ``dt``, a ``dt`` that is not a finite number > 0 (also for the
        continuous-time laws), or an option the law does not take (named, with the valid ones).
    """
    if name not in LAW_NAMES:
        raise ConfigurationError(f"unknown law {name!r}; choose one of {', '.join(LAW_NAMES)}")
    check_options(params, LAW_OPTIONS[name], f"the {name!r} law")
    if dt is not None and name in _CONTINUOUS_LAWS:
        try:
            positive(dt, "dt")
        except ConfigurationError:
            raise ConfigurationError(
                f"the {name!r} law takes no dt of its own: it takes its step from the system when the filter "
                f"binds it; leave dt out (None), or give a finite number > 0, got dt={dt!r}") from None
    if name == "conventional":
        return InvarianceLaw(**params)
    if name == "ecbf":
        return ExponentialCBF(**params)
    if dt is None:
        raise ConfigurationError(f"the {name!r} law needs dt (the integrator step)")
    if name == "discrete":
        return DiscreteInvarianceLaw(dt, **params)
    if name == "dcbf":
        return DiscreteCBF(dt, **params)
    return ChatteringReduction(dt, variant="paper" if name == "reduced-paper" else "corrected", **params)
