"""Scenarios by name: ``sf.scenarios.get("paper-sim")``, ``sf.scenarios.names()``, ``sf.scenarios.register``
(and ``unregister``).

Registered here: ``paper-sim`` and ``paper-exp`` (the seed's simulation and experiment), ``corner``, and
``overconstrained`` and ``saturation`` (the limits of the closed form (14)), and ``panda-box`` (the experiment on
a Franka Panda; needs the ``robots`` extra: ``available("panda-box")`` says whether it can run), ``panda-clutter``
and ``panda-hand`` (the whole arm among still balls and a moving hand; the same extra). Each factory's
docstring (``sf.scenarios.describe(name)``) states its source and every parameter the seed leaves open.
"""

from . import clutter as _clutter  # noqa: F401  (registers)
from . import corner as _corner  # noqa: F401  (registers)
from . import limits as _limits  # noqa: F401  (registers)
from . import panda as _panda  # noqa: F401  (registers)
from . import paper as _paper  # noqa: F401  (registers)
from .base import LAW_PARAMETERS, Scenario
from .registry import available, describe, get, names, register, summary, unregister

__all__ = ["LAW_PARAMETERS", "Scenario", "available", "describe", "get", "names", "register", "summary",
           "unregister"]
