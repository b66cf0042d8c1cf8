"""A scenario: everything one simulation needs, and what its report header says about it."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..._validation import as_input_bounds, positive
from ...constraints import Constraint, ConstraintSet
from ...errors import ConfigurationError
from ..nominal.base import Nominal
from ..nominal.references import Reference
from ..plants.base import Plant
from ..wrenches import WrenchProfile

LAW_PARAMETERS = ("n", "g", "gamma_min")
"""Law parameters a scenario may carry (see :func:`~safetyfilter.make_law`)."""


@dataclass(frozen=True, eq=False)
class Scenario:
    """A runnable set-up for :func:`~safetyfilter.harness.simulate`.

    - ``name``, ``description`` (one line), ``doc`` (its source and every parameter the seed leaves open);
    - ``dt``: the control period ``T_A`` (explicit Euler step of the desired state); ``duration`` in s;
    - ``system``: the controlled system (decides the state type), with ``system.dt == dt``;
    - ``constraints``: a :class:`~safetyfilter.ConstraintSet` (or constraints, stacked on construction);
    - ``initial_state``: copied at the start of every run;
    - ``nominal``: the nominal controller (:class:`~safetyfilter.harness.Nominal`), ``reference`` the pose it
      tracks (for plots; the nominal holds it);
    - ``wrench``: the human wrench ``[f, tau]``: a :class:`~safetyfilter.harness.WrenchProfile`, a callable
      ``wrench(t) -> (6,)``, or an array (steps, 6);
    - ``plant``: the tracking robot (:class:`~safetyfilter.harness.Plant`), reset at the start of every run;
    - ``law_params``: ``n``, ``g``, ``gamma_min`` for laws built by name (explicit ones win);
    - ``input_bounds``: ``(u_min, u_max)`` actuator or acceleration limits: passed to backends built by name
      (those that take them) and used to clip the applied command;
    - ``backend_options``: further options for QP backends built by name (e.g. ``slack_penalty``; names of
      ``safetyfilter.backends.registry.QP_OPTIONS``, checked here). ``law_params``, ``input_bounds`` and
      ``backend_options`` are the scenario's defaults for any law and backend: a run passes a law or backend
      built by name only those it takes, and its ``meta["not_applied"]`` lists the rest;
    - ``check_braking``: passed to :class:`~safetyfilter.SafetyFilter` (default True: a constant row whose
      ``gamma`` the input bounds cannot deliver is refused); False only in a scenario made to show it;
    - ``seed``: the seed of its random parts (``None`` if it has none); ``params``: the values of its open
      parameters, for report headers;
    - ``perturbation``: a :class:`~safetyfilter.harness.perturbations.Perturbation` (command delay, measurement noise;
      set by :func:`~safetyfilter.harness.perturbations.perturb`, which also puts the model error into the plant), or
      ``None`` for a plain run.
    - ``physical_plant``: a tracking robot with a physical model that a ``model_error`` perturbation runs on
      instead of ``plant`` (e.g. the whole-arm scenarios' computed-torque robot beside their default perfect
      tracking, which has no masses to get wrong), or ``None`` (default: the model error goes into ``plant``);
    - ``motions``: moving geometry, objects with ``apply(t)`` and ``describe()`` (e.g.
      :class:`~safetyfilter.harness.motion.ObstacleMotion`): a run calls ``apply(t_k)`` of each, in order, before
      the nominal and the filter of step ``k`` (and ``apply(0)`` before its first, warm-up, step, so a rerun starts
      from the same geometry); they move the constraint objects the scenario's rows hold. Default: none.

    Scenarios from :func:`safetyfilter.harness.scenarios.get` are fresh objects; a run never changes a scenario
    except by resetting its nominal and plant. A scenario survives ``copy.deepcopy`` and ``pickle`` (the
    library's systems, constraints, nominals, plants and wrench profiles with it; a user's lambda does not
    pickle): the copy simulates the same trajectory, as every registered scenario does.

    Parameters
    ----------
    name : str
        The registry name.
    description : str
        One line.
    dt : float
        Control period (s), > 0.
    duration : float
        Simulated time (s), at least ``dt``.
    system : safetyfilter.CartesianSystem or safetyfilter.Manipulator
        The controlled system.
    constraints : safetyfilter.ConstraintSet
        The rows.
    initial_state : safetyfilter.CartesianState or safetyfilter.JointState
        The desired state at ``t = 0``.
    nominal : safetyfilter.harness.Nominal
        The nominal controller.
    wrench : safetyfilter.harness.WrenchProfile or callable or numpy.ndarray
        The human wrench.
    plant : safetyfilter.harness.Plant
        The tracking robot.
    reference : safetyfilter.harness.Reference or None
        The nominal's reference pose, for plots.
    law_params : dict
        ``n``, ``g``, ``gamma_min`` (a subset) for laws built by name.
    input_bounds : tuple of numpy.ndarray or None
        ``(u_min, u_max)``, each (nu,).
    backend_options : dict
        Options for QP backends built by name.
    check_braking : bool
        Passed to :class:`~safetyfilter.SafetyFilter`.
    seed : int or None
        The seed of its random parts.
    doc : str
        Its source and open parameters.
    params : dict
        The values of its open parameters.
    perturbation : safetyfilter.harness.perturbations.Perturbation or None
        Command delay and measurement noise applied by the run (set by
        :func:`~safetyfilter.harness.perturbations.perturb`); ``None`` for a plain run.
    motions : tuple
        Objects with ``apply(t)`` and ``describe()`` moving the rows' geometry before each step (a list is
        stored as a tuple).
    physical_plant : safetyfilter.harness.Plant or None
        The tracking robot a model error runs on (see above), or ``None``.

    Raises
    ------
    TypeError
        ``nominal`` not a :class:`~safetyfilter.harness.Nominal`; ``plant`` (or ``physical_plant``, when given)
        without callable ``reset`` and ``step``; ``check_braking`` not a bool; an element of ``constraints`` that
        is not a :class:`~safetyfilter.Constraint`.
    ValueError
        ``dt`` or ``duration`` not finite and > 0, or ``duration < dt``; ``system.dt`` different from ``dt``;
        no constraint, or two with one name; unknown ``law_params`` (the message lists the allowed ones);
        ``input_bounds`` not a pair of (nu,) bounds (or scalars) with ``u_min <= u_max``; an element of
        ``motions`` without callable ``apply`` and ``describe`` (a TypeError).
    safetyfilter.ConfigurationError
        Unknown ``backend_options`` (a ValueError; the message lists the valid ones).
    """

    name: str
    description: str
    dt: float
    duration: float
    system: Any
    constraints: ConstraintSet
    initial_state: Any
    nominal: Nominal
    wrench: WrenchProfile | Callable | np.ndarray
    plant: Plant
    reference: Reference | None = None
    law_params: Mapping[str, float] = field(default_factory=dict)
    input_bounds: tuple[np.ndarray, np.ndarray] | None = None
    backend_options: Mapping[str, Any] = field(default_factory=dict)
    check_braking: bool = True
    seed: int | None = None
    doc: str = ""
    params: Mapping[str, Any] = field(default_factory=dict)
    perturbation: Any = None
    motions: tuple = ()
    physical_plant: Plant | None = None

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "dt", positive(self.dt, "dt"))
        set_(self, "duration", positive(self.duration, "duration"))
        if self.duration < self.dt:
            raise ConfigurationError(f"duration ({self.duration:g} s) must be at least one step dt ({self.dt:g} s)")
        sys_dt = getattr(self.system, "dt", None)
        if sys_dt is not None and not math.isclose(sys_dt, self.dt, rel_tol=1e-9):
            raise ConfigurationError(f"the system's dt ({sys_dt:g} s) differs from the scenario's dt ({self.dt:g} s)")
        if not isinstance(self.constraints, ConstraintSet):
            cons = self.constraints
            set_(self, "constraints", ConstraintSet([cons] if isinstance(cons, Constraint) else list(cons)))
        if not isinstance(self.nominal, Nominal):
            raise TypeError(f"nominal must be a Nominal controller, got {type(self.nominal).__name__}")
        for name, plant in (("plant", self.plant), ("physical_plant", self.physical_plant)):
            if (plant is not None or name == "plant") and not all(callable(getattr(plant, attr, None))
                                                                  for attr in ("reset", "step")):
                raise TypeError(f"{name} must have reset() and step() (a Plant), got {type(plant).__name__}")
        unknown = sorted(set(self.law_params) - set(LAW_PARAMETERS))
        if unknown:
            raise ConfigurationError(f"law_params: unknown {unknown}; allowed: {list(LAW_PARAMETERS)}")
        set_(self, "law_params", dict(self.law_params))
        from ...backends.registry import QP_OPTIONS
        from ...errors import check_options

        check_options(self.backend_options, QP_OPTIONS, "Scenario.backend_options (options of the qp backends)")
        set_(self, "backend_options", dict(self.backend_options))
        if self.input_bounds is not None:
            set_(self, "input_bounds", as_input_bounds(self.input_bounds, self.system.input_dim))
        if not isinstance(self.check_braking, bool):
            raise TypeError(f"check_braking must be True or False, got {self.check_braking!r}")
        from ..perturbations import Perturbation

        if self.perturbation is not None and not isinstance(self.perturbation, Perturbation):
            raise TypeError(f"perturbation must be a Perturbation or None, got {type(self.perturbation).__name__}")
        set_(self, "motions", tuple(self.motions))
        for motion in self.motions:
            if not (callable(getattr(motion, "apply", None)) and callable(getattr(motion, "describe", None))):
                raise TypeError(f"motions must have apply(t) and describe() (e.g. ObstacleMotion), got "
                                f"{type(motion).__name__}")

    @property
    def steps(self) -> int:
        """The number of control steps, ``round(duration / dt)``."""
        return max(1, round(self.duration / self.dt))

    def replace(self, **changes) -> Scenario:
        """A copy with some fields changed (``dataclasses.replace``), validated as a new scenario.

        Parameters
        ----------
        **changes
            Field names to new values.

        Returns
        -------
        safetyfilter.harness.scenarios.Scenario

        Raises
        ------
        TypeError
            An unknown field name, or a value the class refuses (see the class's Raises).
        ValueError
            A value the class refuses.
        """
        return replace(self, **changes)

    def describe(self) -> dict:
        """The scenario's part of a report header.

        Returns
        -------
        dict
            ``scenario``, ``dt``, ``duration``, ``seed``, ``law_params`` and the open ``params``; also
            ``input_bounds`` (as a ``"[min, max]"`` string), ``backend_options``, ``check_braking`` and
            ``motions`` (each one's ``describe()``) where they are set.
        """
        out = {"scenario": self.name, "dt": self.dt, "duration": self.duration, "seed": self.seed,
               "law_params": dict(self.law_params), **dict(self.params)}
        if self.input_bounds is not None:
            out["input_bounds"] = f"[{self.input_bounds[0].min():g}, {self.input_bounds[1].max():g}]"
        if self.backend_options:
            out["backend_options"] = dict(self.backend_options)
        if not self.check_braking:
            out["check_braking"] = False
        if self.motions:
            out["motions"] = [motion.describe() for motion in self.motions]
        return out

