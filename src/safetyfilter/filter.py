"""The safety filter: constraint rows, a law and a backend, wired for a fast control loop."""

from __future__ import annotations

import math
import time
from collections.abc import Iterable

import numpy as np

from ._validation import own_keywords, positive, refuse_keywords, strict_keywords
from .backends.analytic import AnalyticBackend, _BoundAnalytic
from .backends.base import Backend, BoundBackend
from .backends.qp import _BoundQP
from .braking import check_constant_rows, moving_rows_short, out_of_reach_detail
from .constraints.base import Constraint
from .constraints.cartesian import LinearPositionConstraint
from .constraints.set import ConstraintSet
from .engine import bind_qp as _bind_qp
from .engine import build as _build_core
from .engine import resolve as _resolve_engine
from .errors import ConfigurationError, StateError
from .fields import INPUT_FIELDS, ROW_FIELDS, ROW_FLAGS
from .laws import DiscreteInvarianceLaw, Law
from .prediction import NEWTON_SOLVES, PREDICTION_TOL, PredictedRowError, Prediction, prediction_constraints
from .problem import LawResult, Problem, Status
from .systems.cartesian import CartesianState, CartesianSystem, _unit_quaternion
from .systems.joint_state import JointState

_DT_RTOL = 1e-9
_F64 = np.dtype(np.float64)  # (the compiled step's test of a u_nom it takes as it is)
_PLACEHOLDER_H = -1e6  # a failed row's h for the law: far inside, inactive on every law (see _leave_out)
INACCURATE_TOL = 1e-6
"""A command that misses the law's bounds by more than this (and the backend's ``check_tol``) is ``inaccurate``."""


@strict_keywords
class FilterResult:
    """Everything one :meth:`SafetyFilter.step` decided.

    Arrays (the names of ``safetyfilter.fields.STEP_FIELDS``): ``u`` the command; ``u_nom`` the nominal
    one; per row ``h``, ``hdot``, ``phi``, ``z_nom = A u_nom + b`` (with the rows the backend enforced: under the
    discrete law, on the rows it predicts, the sampled pseudo input, see ``docs/laws.md``), ``zhat`` (upper
    bound, ``+inf`` on inactive rows), ``z_law`` (the law's target: ``min(z_nom, zhat)`` on active rows,
    ``z_nom`` elsewhere),
    ``slack`` (relaxation of each row, zero unless ``status == "relaxed"``), ``active`` and ``binding``
    (bool). Scalars: ``status`` (:class:`Status`), ``detail`` (``None`` on ``ok``/``corrected`` steps, except
    while an ``update()`` has left a moving row's ``gamma`` beyond the input bounds' reach, which every step
    then names; or why
    the step is not plainly ``ok``/``corrected``: the solver's verdict or the failed check, in words; with
    input bounds, also the rows whose bound no bounded command reaches, "cannot brake rows [...]"; on
    ``recovering`` steps the rows the state violates), ``violation`` (the largest violation by ``u`` of the
    backend's own rows and bounds (for the analytic backend its rows are the active rows' targets) or of the
    law's bounds on the active rows and the input bounds measured on the returned ``u`` (by the filter, or by
    this library's backends where their own check is on ``u`` itself), whichever is larger; on ``relaxed``
    steps the backend's own, whose rows include the slack) and
    ``solve_time`` (seconds in the backend).

    A result belongs to whoever holds it: :meth:`SafetyFilter.step` returns a new one each call, or fills the
    one given as ``out=`` (make it with :meth:`SafetyFilter.new_result` or ``FilterResult(m, nu)``); nothing
    else writes it. The arrays are views of one buffer (a float block, then a bool block), so a new result
    costs one array copy.

    Parameters
    ----------
    m : int
        Number of constraint rows (``SafetyFilter.constraints.size``), >= 0.
    nu : int
        Number of inputs (``SafetyFilter.input_dim``), >= 1.

    Raises
    ------
    safetyfilter.ConfigurationError
        ``m`` or ``nu`` is not an integer (a ``bool`` is refused), or ``m < 0`` or ``nu < 1``.
    """

    __slots__ = ("_b", "_buf", "_detail", "_f", "_pending", "_sl", "solve_time", "status", "violation")

    def __init__(self, m: int, nu: int):
        """An empty result (zeros, ``zhat = +inf``, status ``ok``) for ``m`` rows and ``nu`` inputs.

        Parameters
        ----------
        m : number of constraint rows (``SafetyFilter.constraints.size``).
        nu : number of inputs (``SafetyFilter.input_dim``).

        Raises
        ------
        ConfigurationError
            ``m`` or ``nu`` is not an integer >= 0 (``nu`` >= 1).
        """
        for value, name, low in ((m, "m", 0), (nu, "nu", 1)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
                raise ConfigurationError(f"{name} must be an integer >= {low}, got {value!r}")
        self._sl = sl = _layout(int(m), int(nu))
        nf = sl[-1].stop
        # one byte buffer: the float block, then the bool block (a result is one copy)
        self._buf = np.zeros(8 * nf + len(ROW_FLAGS) * int(m), np.uint8)
        self._f, self._b = self._buf[: 8 * nf].view(np.float64), self._buf[8 * nf:].view(np.bool_)
        self._f[sl[len(INPUT_FIELDS) + _ZHAT]] = np.inf
        self.status, self.solve_time, self.violation = Status.OK, 0.0, 0.0
        self._detail = self._pending = None

    @classmethod
    def empty(cls, m: int, nu: int) -> FilterResult:
        """``FilterResult(m, nu)``: an empty result to pass as ``step(..., out=)``.

        Parameters
        ----------
        m : int
            Number of rows.
        nu : int
            Number of inputs.

        Returns
        -------
        safetyfilter.FilterResult
        """
        return cls(m, nu)

    @classmethod
    def _wrap(cls, buf: np.ndarray, sl: tuple, status: Status, solve_time: float, detail, violation,
              pending=None):
        res = object.__new__(cls)  # no checks: a copy of a result's buffer; its views are made when first read
        res._buf, res._sl, res._f, res._b = buf, sl, None, None
        res.status, res.solve_time, res._detail, res.violation, res._pending = (status, solve_time, detail,
                                                                                violation, pending)
        return res

    @property
    def detail(self) -> str | None:
        """Why the step is not plainly ``ok``/``corrected``, in words (see the class docstring), else ``None``.

        On a ``recovering`` step the text names the rows the state is outside of and the largest ``h``; it is
        composed when first read (the filter's loop does not pay for a text nobody reads), from values the step
        kept (later steps and writes into the result's arrays do not change it)."""
        if self._pending is not None:
            self._detail, self._pending = _outside_detail(*self._pending), None
        return self._detail

    @detail.setter
    def detail(self, value: str | None) -> None:
        self._detail, self._pending = value, None

    @property
    def size(self) -> tuple[int, int]:
        """The pair ``(m, nu)``, the number of constraint rows and of inputs."""
        return (self._buf.shape[0] - 8 * self._sl[-1].stop) // len(ROW_FLAGS), self._sl[0].stop

    def copy(self) -> FilterResult:
        """An independent copy (arrays and scalars).

        Returns
        -------
        safetyfilter.FilterResult
        """
        return FilterResult._wrap(self._buf.copy(), self._sl, self.status, self.solve_time, self._detail,
                                  self.violation, self._pending)

    def __reduce__(self):
        # the arrays are views of one buffer: a pickle or deep copy of the slots would give independent arrays
        # that neither the buffer (what copy() and an ``out=`` step write) nor one another see
        return FilterResult._wrap, (self._buf, self._sl, self.status, self.solve_time, self._detail, self.violation,
                                    self._pending)

    @property
    def ok(self) -> bool:
        """True when the command meets every row the backend was asked to enforce."""
        return self.status in (Status.OK, Status.CORRECTED)

    def __repr__(self) -> str:
        m, nu = self.size
        return (f"FilterResult(status={self.status.value!r}, m={m}, nu={nu}, u={self.u.tolist()}, "
                f"violation={self.violation:.3g}, detail={self.detail!r})")


_LAYOUTS: dict[tuple[int, int], tuple[slice, ...]] = {}
_ZHAT = ROW_FIELDS.index("zhat")


def _outside_detail(labels: tuple[str, ...], violated: bytes, worst: float, more: str | None) -> str:
    """A recovering step's detail: the rows outside (``violated``, the law's flags as bytes) and the largest h."""
    names = [labels[i] for i in np.flatnonzero(np.frombuffer(violated, np.bool_)).tolist()]
    outside = f"recovering: outside the set on rows {names} (by up to {worst:.3g})"
    return outside if not more else f"{outside}; {more}"


def _layout(m: int, nu: int) -> tuple[slice, ...]:
    """Slices of the float block (INPUT_FIELDS of nu, then ROW_FIELDS of m), then of the bool block."""
    key = (m, nu)
    if key not in _LAYOUTS:
        sizes = [nu] * len(INPUT_FIELDS) + [m] * len(ROW_FIELDS)
        ends = np.cumsum(sizes).tolist()
        floats = [slice(e - n, e) for e, n in zip(ends, sizes, strict=True)]
        flags = [slice(i * m, (i + 1) * m) for i in range(len(ROW_FLAGS))]
        _LAYOUTS[key] = (*floats, *flags, floats[-1])  # the last entry again: the block's end (``stop``)
    return _LAYOUTS[key]


def _views(res: FilterResult) -> None:
    nf = res._sl[-1].stop
    res._f, res._b = res._buf[: 8 * nf].view(np.float64), res._buf[8 * nf:].view(np.bool_)


def _float_view(index: int, doc: str) -> property:
    def get(self):
        if self._f is None:
            _views(self)
        return self._f[self._sl[index]]

    return property(get, doc=doc)


def _flag_view(index: int, doc: str) -> property:
    def get(self):
        if self._b is None:
            _views(self)
        return self._b[self._sl[index]]

    return property(get, doc=doc)


for _i, _name in enumerate((*INPUT_FIELDS, *ROW_FIELDS)):
    setattr(FilterResult, _name, _float_view(_i, f"``{_name}``, see the class docstring"))
for _i, _name in enumerate(ROW_FLAGS):
    setattr(FilterResult, _name, _flag_view(len(INPUT_FIELDS) + len(ROW_FIELDS) + _i,
                                            f"``{_name}`` (m,) bool, see the class docstring"))


@strict_keywords
class SafetyFilter:
    """Supervises a nominal command and corrects it only when needed to stay in the admissible set.

    Each :meth:`step`: the system gives the frame kinematics; the constraint set stacks every row into
    ``h, hdot`` and ``z = A u + b``; the law turns ``(h, hdot, z_nom)`` into the active set, the bound
    ``zhat`` and the target ``z_law``; the backend returns ``u`` and a status, which the filter checks.

    ``constraints``: a :class:`ConstraintSet` or constraints. ``dt``: the control period in seconds (the
    integrator's step). ``law``: default :class:`DiscreteInvarianceLaw` with that period, the recommended law
    (exact in sampled time on rows linear in the position, and the fewest switches of the invariance laws in
    the unperturbed ``families`` runs: docs/laws.md, "Which law to use"). ``backend``: default
    :class:`AnalyticBackend` (14). ``system``: default a :class:`CartesianSystem` with the period. So
    ``SafetyFilter(constraints, dt=T)`` is a complete filter whose ``system.step`` integrates at ``T``. The
    period is ``dt``, else the law's, else the system's; without any (no ``dt``, no law, a system without one)
    construction is refused, saying what to pass. The seed's conventional law (13) is continuous-time and needs
    no period: ``SafetyFilter(constraints, law=InvarianceLaw())`` (its system then has no ``dt`` unless one is
    given). Every period given must agree (to a relative 1e-9): a law, a system and ``dt`` whose steps differ
    are refused (the laws look one integrator step ahead), and so is ``dt`` with a system that has none.
    An :class:`ExponentialCBF` (a law with ``needs_step``) on a system without ``dt`` is refused: its poles are
    checked against the system's step.

    **A row that raises.** An exception while a constraint evaluates its rows (a user's
    :class:`FunctionConstraint` that divides by zero, returns a string or fails its ``check_gradient``) gives
    status ``fallback``, with ``detail`` naming the constraint and the exception; that constraint's rows are left
    out of the step (``h``, ``hdot``, ``phi``, ``z_nom`` and ``z_law`` are NaN on them, they are inactive) and
    ``u`` is the command of last resort below, which needs none of them. The next step evaluates every row
    again.

    The filter evaluates the kinematics on a private workspace of the system (``system.bind()``, when the
    system has it) and owns its row, law and solver buffers, so filters built on the same objects never share
    per-step state, also when stepped from different threads (one filter must still be stepped by one thread
    at a time).

    ``copy.deepcopy`` and ``pickle`` copy the configuration (constraints, law, backend, system,
    ``check_braking``) and build the copy's buffers anew, as a new ``SafetyFilter`` on the copied parts: the
    copy reads the states it is given. Not carried over: the last result and a QP solver's warm start. So a
    copy gives bit-identical commands to the original's on the same sequence of states when it is made before
    the original's first step, or at any time with a backend that keeps nothing between steps (the analytic
    one); a copy made mid-run with a warm-started QP solver agrees with the original to the solver's
    tolerance.

    ``check_braking`` (default True): with a backend that has input bounds (a :class:`QPBackend` with
    ``u_min``/``u_max``), every row whose ``A_i``, ``b_i`` are constant (half-spaces and boxes on the Cartesian
    system, joint position and velocity limits; :attr:`Constraint.constant_gradient`) must have
    ``gamma_i >= min over u_min <= u <= u_max of A_i u + b_i = b_i + sum_j min(A_ij u_min_j, A_ij u_max_j)``:
    a row may count only on braking the bounds deliver, else the law activates it too late and the robot
    leaves the set. A row beyond it is refused (ValueError naming the row, its ``gamma`` and that minimum).
    Only ``gamma`` is checked: a law's ``gamma_min`` (the most it may ask on recovery from outside) may exceed
    the bounds; such steps are reported (``recovering``/``relaxed``/``fallback`` with the rows in ``detail``).
    ``check_braking=False`` skips the check, for users who accept that risk knowingly. Moving half-spaces
    and boxes are checked with their geometry's acceleration (``b = -d_acceleration``: the braking is relative
    to the geometry); after an ``update()`` of one, the next step checks again, and while a row is short every
    step's ``detail`` names it (also on ``ok`` and ``corrected`` steps), see :mod:`safetyfilter.braking`. Rows
    whose gradient
    depends on the state (spheres, the cone, a manipulator's task rows) cannot be checked once: see
    :func:`~safetyfilter.braking_capacity` and the ``detail`` of steps that cannot brake them.
    **The filter's own check** (whatever the backend): a backend that raises, returns something that is not
    a :class:`Status`, or leaves a command that is not a finite float array of shape ``(nu,)``, gives status
    ``fallback`` with ``detail`` saying what happened, and ``u`` is the last resort: with a ``dt`` (the
    system's), the system's brake to rest in one step (``system.brake``); without one (the conventional law
    on a system built without ``dt``), the closed-form correction (14) over the active rows (what
    :class:`AnalyticBackend` computes; finite for the finite rows the filter has checked), or ``u = 0`` if
    even that is not finite.

    Parameters
    ----------
    constraints : safetyfilter.ConstraintSet, safetyfilter.Constraint or iterable of safetyfilter.Constraint
        The rows to keep.
    law : safetyfilter.laws.Law, optional
        Default :class:`~safetyfilter.DiscreteInvarianceLaw` at the control period (``dt``, or the system's).
    backend : safetyfilter.backends.Backend, optional
        Default :class:`~safetyfilter.AnalyticBackend`.
    system : optional
        A :class:`~safetyfilter.CartesianSystem` (default, with the period: ``dt`` or the law's) or a
        :class:`~safetyfilter.Manipulator`.
    dt : float, optional
        The control period in seconds (a finite number > 0), keyword only: the default law's and the default
        system's step; a law or system given with it must have the same step.
    check_braking : bool
        Refuse constant rows the input bounds cannot brake (see above).
    engine : str
        ``"auto"`` (default: the compiled core when it runs every part of the filter, else numpy),
        ``"compiled"`` (refused, naming the part, for a filter the core does not run) or ``"numpy"``; see
        :mod:`safetyfilter.engine`. ``filter.engine`` says which one runs.

    Raises
    ------
    TypeError
        ``law`` not a :class:`~safetyfilter.laws.Law`, ``backend`` not a :class:`~safetyfilter.backends.Backend`,
        ``check_braking`` not a bool, or bad constraints (see :class:`~safetyfilter.ConstraintSet`).
    safetyfilter.ConfigurationError
        No law and no period (no ``dt``, and a system without one): the message says to pass ``dt=``; a ``dt``
        that is not a finite number > 0; a ``dt``, a law's ``dt`` and a system's ``dt`` that differ, or ``dt``
        with a system that has none; joint-space rows on a system without joints; an
        :class:`~safetyfilter.ExponentialCBF` on a system without ``dt``; or (with
        ``check_braking``) a constant row whose ``gamma`` the input bounds cannot deliver.
    """

    def __init__(self, constraints: ConstraintSet | Iterable[Constraint] | Constraint, law: Law | None = None,
                 backend: Backend | None = None, system=None, *, dt: float | None = None,
                 check_braking: bool = True, engine: str = "auto"):
        if not isinstance(constraints, ConstraintSet):
            constraints = ConstraintSet(constraints)
        backend = AnalyticBackend() if backend is None else backend
        if law is not None and not isinstance(law, Law):
            raise TypeError(f"law must be a Law (e.g. sf.DiscreteInvarianceLaw(dt)), got {type(law).__name__}")
        if not isinstance(backend, Backend):
            raise TypeError(f"backend must be a Backend (e.g. sf.AnalyticBackend()), got {type(backend).__name__}")
        system_dt = None if system is None else getattr(system, "dt", None)
        if dt is not None:
            dt = positive(dt, "dt")
            if law is not None:
                check_dt(law, dt, "the dt given to SafetyFilter")
            if system is not None and system_dt is None:
                raise ConfigurationError(f"dt={dt:g} was given but the system has no dt: build the system with it "
                                         f"({type(system).__name__}(..., dt={dt:g})) or leave dt out")
            _check_dt_values(system_dt, dt, "the system's dt", "the dt given to SafetyFilter")
        period = dt if dt is not None else (law.dt if law is not None and law.dt is not None else system_dt)
        if law is None:
            if period is None:
                raise ConfigurationError(
                    "SafetyFilter needs the control period to build its default law (the discrete invariance law, "
                    "which looks one step ahead): pass dt= (the control period in seconds, e.g. "
                    "SafetyFilter(constraints, dt=1e-3)), or a system with one (system=sf.CartesianSystem(dt=...)), "
                    "or a law with one (law=sf.DiscreteInvarianceLaw(dt=...)); law=sf.InvarianceLaw() is the "
                    "seed's continuous-time law (13), which needs none")
            law = DiscreteInvarianceLaw(period)
        if system is None:
            system = CartesianSystem(dt=period)
        check_dt(law, getattr(system, "dt", None), "the system's dt")
        if law.needs_step and getattr(system, "dt", None) is None:
            raise ConfigurationError(
                f"the {law.name!r} law needs the integration step to check its poles against it (dt * p1 <= 1, "
                f"dt * alpha <= 1; else linear rows penetrate on steps reported ok), and the system has no dt: "
                f"build the system with dt=... (e.g. sf.CartesianSystem(dt=1e-3)) and pass it as system=")
        if constraints.joint and getattr(system, "nq", None) is None:
            raise ConfigurationError("joint-space constraints need a system with joints (e.g. a Manipulator)")
        self.constraints, self.law, self.backend, self.system = constraints, law, backend, system
        # a private kinematics workspace: filters sharing a system (and threads) never share per-step buffers
        bind = getattr(system, "bind", None)
        workspace = bind() if callable(bind) else system
        self._kinematics = workspace.kinematics
        # a workspace that validates the state in its kinematics (the Cartesian one) saves a second call
        self._validate = None if getattr(workspace, "validates", False) is True else system.validate_state
        m, nu = constraints.size, system.input_dim
        self.input_dim = nu
        if not isinstance(check_braking, bool):
            raise TypeError(f"check_braking must be True or False, got {check_braking!r}")
        self.check_braking = check_braking
        # the workspace is a result's blocks: rows, law and the filter write into their views in place
        self._work = work = FilterResult(m, nu)
        self._buf, self._sl, self._checked_out = work._buf, work._sl, None
        self._bytes = memoryview(work._buf)
        self._u_nom, self._u, self._z_nom = work.u_nom, work.u, work.z_nom
        self._rows = constraints.allocate(nu, system.identity_jacobian, h=work.h, hdot=work.hdot)
        model = getattr(system, "model", None)
        for con in constraints.joint:  # rows of a robot's body must be on this very robot (its model, its base)
            if model is not None and hasattr(con, "_check_model"):
                con._check_model(model)
        self._kernel = law.bind(constraints.gamma, constraints.relative_degree, getattr(system, "dt", None),
                                out=LawResult(work.phi, work.active, work.binding, work.zhat, work.z_law),
                                violation_tol=constraints.violation_tol)
        self._solver = solver = backend.bind(m, nu)
        if check_braking:
            # right after allocate: prepare() has written the constant rows' A and b
            check_constant_rows(constraints, self._rows.A, self._rows.b, self._rows.identity_jacobian,
                                *self.input_bounds)
        # moving linear rows on the Cartesian system: b = -d_acceleration changes with update(); checked again on
        # the next step after one (their revisions), and while short every step's detail says so
        self._watched: tuple = ()
        self._braking_note: str | None = None
        if check_braking and any(x is not None for x in self.input_bounds) and self._rows.identity_jacobian:
            self._watched = tuple(con for con in constraints.task if isinstance(con, LinearPositionConstraint))
        self._seen = [con._revision for con in self._watched]
        self._slack = work.slack
        # the backend writes its command and slack straight into the workspace (BoundBackend contract); one
        # that replaces them instead is noticed after its solve and read from its own arrays, checked
        if type(solver.u) is np.ndarray and solver.u.shape == (nu,) and type(solver.slack) is np.ndarray \
                and solver.slack.shape == (m,):
            solver.u, solver.slack = self._u, self._slack
        self._u_shape = (nu,)
        # the rows the backend enforces and the filter checks: the rows themselves, or (a law that asks for
        # predictions, on a system that gives them) their copy with the predicted rows' sampled model
        self._pred: Prediction | None = None
        self._A, self._b = self._rows.A, self._rows.b
        if law.needs_prediction and getattr(system, "dt", None) is not None and hasattr(system, "predictor"):
            cons = prediction_constraints(constraints, system)
            if cons:
                self._pred = Prediction(constraints, system, self._rows, cons)
                self._A, self._b = self._pred.A, self._pred.b
        self._pred_miss: str | None = None
        self._problem = Problem(self._u_nom, self._A, self._b, self._z_nom, self._kernel.out)
        self._fallback: AnalyticBackend | None = None
        # this library's backends (their ok is u = u_nom; where they can, they measure their command's ``miss``)
        self._trusted = type(solver) in _TRUSTED
        # the backend's own tolerance where it has one (QPBackend's check_tol), else the statuses' 1e-6
        tol = getattr(solver, "tol", None) if self._trusted else None  # (a user backend's attribute may be anything)
        self._check_tol = max(INACCURATE_TOL, float(tol)) if isinstance(tol, float | int) else INACCURATE_TOL
        self._requested_engine = engine
        self.engine = _resolve_engine(engine, constraints, law, backend, system)
        """The engine that runs :meth:`step`: ``"compiled"`` or ``"numpy"`` (see :mod:`safetyfilter.engine`)."""
        self._core = _build_core(self, self._check_tol) if self.engine == "compiled" else None
        self._frame_step = type(system) is not CartesianSystem
        if self._core is not None:  # the one-call step: the state's arrays by these names, read anew every step
            names = ("q", "v") if self._frame_step else ("position", "quaternion", "twist")
            # (a recovering step's detail pending, as _compiled_detail leaves it: with input bounds, where the core
            # finds every row within their reach)
            bounded = self._solver.u_min is not None or self._solver.u_max is not None
            self._core.bind_fast(np.ndarray, JointState if self._frame_step else CartesianState, names, Status.OK,
                                 Status.CORRECTED, Status.RECOVERING, self._buf, self._kernel.out,
                                 self._core.fill_bound, self.constraints.labels, bounded)

    def __getstate__(self) -> dict:
        # Only the configuration: the per-step buffers are views into one another (rows, law and backend
        # outputs, the system's kinematics), which a pickle or a deep copy would turn into independent arrays
        # that the evaluation no longer writes. The copy is built anew from the copied parts (__setstate__).
        state = {"constraints": self.constraints, "law": self.law, "backend": self.backend, "system": self.system,
                 "check_braking": self.check_braking, "engine": self._requested_engine}
        if self._pred is not None:  # the prediction linearizes at the last command: the copy starts from it too
            state["last_u"] = self._u.copy()
        return state

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["constraints"], state["law"], state["backend"], state["system"],
                      check_braking=state.get("check_braking", True), engine=state.get("engine", "auto"))
        last = state.get("last_u")
        if last is not None and self._pred is not None:
            self._u[...] = last

    @property
    def labels(self) -> tuple[str, ...]:
        """The row labels of ``constraints``, one per row of a result, in row order (``constraints.labels``)."""
        return self.constraints.labels

    @property
    def dt(self) -> float | None:
        """The system's integration step in seconds (``system.dt``), or ``None`` if the system has none."""
        return getattr(self.system, "dt", None)

    @property
    def bound_backend(self) -> BoundBackend:
        """The backend compiled for this filter (``backend.bind(m, nu)``), for inspection.

        After a step it holds what the backend reported (``detail``, ``violation``, ``slack``) and, for a QP
        backend, its solver adapter (``solver``). The filter owns it: do not step or modify it.

        Returns
        -------
        safetyfilter.backends.BoundBackend
        """
        return self._solver

    @property
    def input_bounds(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """``(u_min, u_max)`` (nu,) the backend enforces, or ``(None, None)`` (e.g. the analytic backend)."""
        return self._solver.u_min, self._solver.u_max

    def enforced_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The rows the last :meth:`step` enforced, as copies: ``(A, b, hdot)``.

        The backend met ``A u + b <= zhat`` on these rows, and the law read ``(h, hdot, z_nom)`` with this
        ``hdot``. They are the rows of the step (``FilterResult.hdot``, and ``A``, ``b`` of
        ``ConstraintSet.evaluate_state``) except on the rows the discrete law's exact prediction models (see
        :mod:`safetyfilter.prediction`): there they are the sampled rate and the linearized sampled pseudo input.

        Returns
        -------
        tuple of numpy.ndarray
            ``A`` (m, nu), ``b`` (m,), ``hdot`` (m,).
        """
        hdot = self._rows.hdot if self._pred is None else self._pred.hdot
        return self._A.copy(), self._b.copy(), hdot.copy()

    def new_result(self) -> FilterResult:
        """An empty result of this filter's size, to fill with ``step(state, u_nom, out=result)``.

        Returns
        -------
        safetyfilter.FilterResult
        """
        return FilterResult(self.constraints.size, self.input_dim)

    @own_keywords  # (strict_keywords' check without its wrapper's call: this is the control loop's call)
    def step(self, state, u_nom, out: FilterResult | None = None, **unknown) -> FilterResult:
        """Filter one nominal command.

        Parameters
        ----------
        state : a state of the filter's system (e.g. :class:`CartesianState`).
        u_nom : the nominal command, a float array of shape exactly ``(nu,)``.
        out : optional result to fill in place (from :meth:`new_result`), for a loop that makes no new result per step.

        Returns
        -------
        FilterResult
            a new result (or ``out``); nothing else writes its arrays.

        Raises
        ------
        StateError
            ``u_nom`` of another shape, not numeric, a masked array, NaN or inf, or a state whose rows are not
            finite (the
            message names the rows and the culprit).
        ConfigurationError
            ``out`` is not a result of this filter's size, or an unknown keyword.
        """
        if unknown:
            refuse_keywords(unknown, SafetyFilter.step)
        if out is not self._checked_out and out is not None:
            self._check_out(out)
        if self._watched:
            self._check_motion()
        res = self._step_compiled(state, u_nom, out) if self._core is not None else self._step_numpy(state, u_nom, out)
        if self._braking_note is not None:
            res.detail = self._join(res.detail, self._braking_note)
        return res

    def _check_motion(self) -> None:
        """After an ``update()`` of a watched linear constraint: its rows' braking against the input bounds again,
        with the geometry's new acceleration (:func:`~safetyfilter.braking.moving_rows_short`)."""
        seen = self._seen
        changed = False
        for k, con in enumerate(self._watched):
            if con._revision != seen[k]:
                seen[k], changed = con._revision, True
        if changed:
            self._braking_note = moving_rows_short(self.constraints, self._rows.A, *self.input_bounds,
                                                   self._watched)

    # ---- the numpy engine: the step as docs/laws.md states it -------------------------------------------------
    # state -> rows (h, hdot, z = A u + b) -> law (active set, zhat, z_law) -> backend (u, status) -> the filter's
    # own checks of that command. Each stage is one short method below; the compiled core runs the same stages
    # fused (src/core/step.hpp), and the tests hold the two equal.

    def _step_numpy(self, state, u_nom, out: FilterResult | None) -> FilterResult:
        """:meth:`step` on the numpy engine: rows, law, backend, checks (the reference the compiled core follows)."""
        self._set_u_nom(u_nom)
        if self._validate is not None:
            self._validate(state)
        failed = self._evaluate_rows(self._kinematics(state))
        self._nominal_pseudo_input(self._rows.A, self._rows.b)
        if failed is not None:
            self._leave_out(failed)
        law, predicted, failed = self._evaluate_law(state, failed)
        self._check_finite(law)
        if failed is not None:
            return self._rows_failed(state, failed, out)
        return self._solve_and_check(state, self._rows, law, out, predicted)

    def _evaluate_rows(self, kin) -> list | None:
        """Every constraint writes its rows (``h``, ``hdot`` and ``A``, ``b`` of ``z = A u + b``) from the frame
        kinematics ``kin``. Returns the constraints that raised, as ``(constraint, job, exception)``, or ``None``:
        a row's error must not leave the robot without a command (the class docstring, "A row that raises")."""
        rows, failed = self._rows, None
        con = None
        try:
            for con, h, hdot, X, y in rows.jobs:
                con.evaluate(kin, h, hdot, X, y)
        except Exception as exc:
            failed = self._evaluate_rest(kin, con, exc)
        self.constraints._to_inputs(kin, rows)  # the rows' task-space gradients to the system's inputs
        return failed

    def _nominal_pseudo_input(self, A: np.ndarray, b: np.ndarray) -> None:
        """``z_nom = A u_nom + b``, the pseudo input of the nominal command on every row (summed as the core sums,
        see :func:`_product`)."""
        _product(A, self._u_nom, self._z_nom)
        self._z_nom += b

    def _evaluate_law(self, state, failed: list | None) -> tuple[LawResult, bool, list | None]:
        """The law on this step's rows: returns its result, whether the rows it read are the exact prediction's
        (then the backend's command is iterated, :meth:`_newton`), and the failed constraints (a row may also
        raise at the predicted pose).

        The discrete law's exact prediction (:mod:`safetyfilter.prediction`) is made near a predicted row's
        boundary and on every step where some row is active (a correction may push any row: all of them are then
        exact); elsewhere the rows as they are. A constraint that raised is not evaluated again to predict."""
        rows, pred, z_nom = self._rows, self._pred, self._z_nom
        self._pred_miss = None
        if pred is None or failed is not None:
            law = self._kernel.evaluate(rows.h, rows.hdot, z_nom)
            if pred is not None:
                pred.plain(rows)
            return law, False, failed
        predicted = pred.near(rows, z_nom)
        if not predicted:
            law = self._kernel.evaluate(rows.h, rows.hdot, z_nom)
            predicted = bool(law.active.any())
        if not predicted:
            pred.plain(rows)
            return law, False, None
        # linearize at the last command, or at u_nom if it is not finite (the core's choice too)
        u_lin = self._u if np.isfinite(self._u).all() else self._u_nom
        try:
            pred.start(state, rows, u_lin)
        except PredictedRowError as err:  # a row that raises at the predicted pose: left out, as at this one
            failed = [(err.constraint, self._job_of(err.constraint), err.error)]
            self._leave_out(failed)
            law = self._kernel.evaluate(rows.h, rows.hdot, z_nom)
            pred.plain(rows)
            return law, False, failed
        self._nominal_pseudo_input(pred.A, pred.b)  # the sampled rows' model
        return self._kernel.evaluate(rows.h, pred.hdot, z_nom), True, None

    def _check_finite(self, law: LawResult) -> None:
        """Refuse non-finite values before the backend runs: NaN or inf in ``u_nom``, ``A`` or ``b`` reaches
        ``z_nom``, and in ``h`` or ``hdot`` reaches ``phi``, so these two cover every input (the core checks the
        same two, element by element). :meth:`_refuse_nonfinite` names the culprit."""
        if not (np.isfinite(self._z_nom).all() and np.isfinite(law.phi).all()):
            self._refuse_nonfinite(self._rows)

    def _solve_and_check(self, state, rows, law, out: FilterResult | None, predicted: bool = False,
                         first=None) -> FilterResult:
        """The backend on this step's rows and law (``predicted``: with the exact prediction's model, iterated),
        then the filter's own checks of its command (both engines). ``first``: a QP the compiled core built and
        the solver solved, ``(x, error, rounds)``, resumed in Python (``_BoundQP.resume``).

        Shared by the compiled engine's QP hand-off, off its hot loop: the core completes the steps that need no
        solve and checks the solutions it takes; this runs only on the steps it hands back."""
        solver = self._solver
        t0 = time.perf_counter_ns()
        try:
            status = self._solve(first, predicted)
            t1 = time.perf_counter_ns()
            why = self._malformed(status)
            detail, violation = solver.detail, solver.violation
        except PredictedRowError as exc:  # a row that raises at a pose the exact prediction's iteration tried
            t1 = time.perf_counter_ns()
            why = str(exc)
        except Exception as exc:  # a user backend's error must not leave the robot without a command
            t1 = time.perf_counter_ns()
            why = f"the backend raised {type(exc).__name__}: {exc}"
        if why is not None:
            status, detail, violation = Status.FALLBACK, self._last_resort(state, why), None
        status, detail, violation = self._verdict(status, detail, violation, why)
        status, detail, pending = self._report(status, detail, law, rows)
        return self._result(out, status, (t1 - t0) * 1e-9, detail, violation, pending)

    def _solve(self, first, predicted: bool):
        """The backend's solve (or the resume of the compiled core's QP), then, on predicted rows, the prediction's
        iteration while the backend returned a command in its array."""
        solver = self._solver
        status = solver.solve(self._problem) if first is None else solver.resume(self._problem, *first)
        if predicted and isinstance(status, Status) and status is not Status.FALLBACK and solver.u is self._u:
            status = self._newton(status)
        return status

    def _malformed(self, status) -> str | None:
        """What is wrong with what the backend returned (the filter's own check, whatever the backend), or
        ``None``: a replaced command array, a status that is not a :class:`Status`, a command or slack with NaN
        or inf, a replaced slack array. Any of these makes the step ``fallback``."""
        solver, u = self._solver, self._u
        if solver.u is not u:  # a backend that replaced its array (the contract: write into it)
            why = self._take_command(solver.u)
            if why is not None:
                return why
        if not isinstance(status, Status):
            return self._check_status(status)
        if not np.isfinite(u).all():
            return (f"the backend returned a command with NaN or inf (status {status.value}; largest |u_nom| "
                    f"{float(np.abs(self._u_nom).max()):.3g})")
        if solver.slack is not self._slack:
            return self._take_slack(solver.slack, status)
        if status is Status.RELAXED and not np.isfinite(self._slack).all():
            return "the backend's slack has NaN or inf"
        return None

    def _verdict(self, status: Status, detail, violation, why: str | None) -> tuple[Status, str | None, float]:
        """The step's ``violation``, and ``inaccurate`` for a command that misses what its status claims.

        This library's backends are trusted for what they measured on ``u`` itself: their ``ok`` is
        ``u = u_nom`` (nothing binds, so every active row is met), and their ``miss`` (where they give one) is the
        measurement :meth:`_measure` would make. Every other command is measured here. A step of the exact
        prediction whose iteration did not converge is ``inaccurate`` (``detail`` says by how much)."""
        solver = self._solver
        if status is Status.OK and self._trusted:
            violation = 0.0
        elif why is None and self._trusted and (miss := solver.miss) is not None and not miss > self._check_tol:
            violation = violation if violation > miss else miss  # the larger: the backend's own figure, or on u
        else:
            status, detail, violation = self._measure(status, detail, violation)
        if self._pred_miss is not None and why is None and status in (Status.OK, Status.CORRECTED,
                                                                      Status.RECOVERING):
            status, detail = Status.INACCURATE, self._join(detail, self._pred_miss)
        return status, detail, violation

    def _report(self, status: Status, detail, law: LawResult, rows) -> tuple[Status, str | None, tuple | None]:
        """``recovering`` for a met step outside the set, and the step's ``detail``: ``None`` on ``ok`` and
        ``corrected`` (whatever a backend left there), else why. Without input bounds a recovering step's text
        is composed when first read (``pending``: the values it needs, kept now)."""
        if law.any_violated and status in (Status.OK, Status.CORRECTED):
            status = Status.RECOVERING
        if status is Status.RECOVERING and self._solver.u_min is None and self._solver.u_max is None:
            return status, None, (self.constraints.labels, law.violated.tobytes(), float(rows.h.max()), detail)
        if status in (Status.OK, Status.CORRECTED):
            return status, None, None
        return status, self._detail(status, detail), None

    def _result(self, out: FilterResult | None, status: Status, solve_time: float, detail, violation,
                pending=None) -> FilterResult:
        """The step's result: a copy of the workspace (a new result, or into ``out``) and its scalars."""
        if out is None:
            return FilterResult._wrap(self._buf.copy(), self._sl, status, solve_time, detail, violation, pending)
        np.copyto(out._buf, self._buf)
        out.status, out.solve_time, out._detail, out.violation, out._pending = (status, solve_time, detail,
                                                                                violation, pending)
        return out

    # ---- the compiled engine ----------------------------------------------------------------------------------

    def _step_compiled(self, state, u_nom, out: FilterResult | None) -> FilterResult:
        """:meth:`step` on the compiled core: the same rules, fused in C++; the details are composed here, from
        what the core wrote into this filter's workspace, only on the steps that have one."""
        core = self._core
        # one call: the state's and u_nom's arrays read in C++, and an ok/corrected step's result written into
        # out there (bindings.cpp); arguments it does not take (_UNTAKEN) come the way below, whose errors and
        # conversions are the reference
        code = core.step_fast(state, u_nom, out)
        if code == _DONE:
            return out
        if code == _UNTAKEN:
            code, u_nom = self._core_step(core, state, u_nom)
        return self._after_core(core, code, state, u_nom, out)

    def _core_step(self, core, state, u_nom) -> tuple[int, np.ndarray]:
        """The core's step on arguments its one-call path does not take (``step_fast``): any numeric ``u_nom``
        (validated and copied), state arrays of any strides, or of another size or type (``_SHAPE``)."""
        if not (type(u_nom) is np.ndarray and u_nom.dtype is _F64 and u_nom.shape == self._u_shape):
            self._set_u_nom(u_nom)  # validates (the errors of the numpy engine), then the core reads the copy
            u_nom = self._u_nom
        try:
            # (the one-call path took plain float arrays; what it did not take is checked as the numpy engine
            # checks it: masked arrays, bools, text refused, naming the array)
            if self._frame_step:  # a manipulator: the kinematics (Pinocchio's C++ library) in the core too
                self.system.validate_state(state)
                code = core.step_joint(state.q, state.v, u_nom)
            else:
                _unit_quaternion(state)
                code = core.step(state.position, state.quaternion, state.twist, u_nom)
        except TypeError:  # arrays the core cannot take (replaced by lists, 2-D, complex): the numpy engine's step
            code = _SHAPE
        return code, u_nom

    def _after_core(self, core, code: int, state, u_nom, out: FilterResult | None) -> FilterResult:
        """The compiled step after the core's call: the codes it hands to Python, the result and its detail."""
        if code == _SHAPE:  # (its errors, or its fallback, are the reference for such a state)
            self._kernel.adopt(self._kernel.out)
            return self._step_numpy(state, u_nom, out)
        if code < 0:
            self._compiled_refusal(state, core.note)
        if code == _NEEDS_SOLVE:  # a QP the core built: the solves through the solver's API, checked in the core
            code = self._qp_solve(core, out)  # (the exact prediction's iteration: as many as the core asks, <= 3)
            if code == _DONE:
                return out
            if code == _NEEDS_RESUME:  # not plainly met (infeasible, a solver error, inaccurate): Python's rules
                if not core.predicting:
                    return self._qp_resume(state, core, out)
                self._qp_first = None  # (a predicted step: the numpy engine's, from its start)
                code = core.abandon()
        if code == _NEEDS_BACKEND:  # a QP step: the rows and the law from the core, the solve through the solver's API
            law = self._kernel.out
            law.any_violated, law.any_binding, law._bound_ready, law._filler = (core.any_violated, core.any_binding,
                                                                                False, core.fill_bound)
            if self._pred is not None:  # (u_nom outside the bounds, nothing near a predicted row: the rows as they are)
                self._pred.plain(self._rows)
            res = self._solve_and_check(state, self._rows, law, out)
            _bind_qp(self)  # (a compacted QP that outgrew its block was rebuilt: the core writes the new arrays)
            return res
        if code == _NEEDS_NUMPY:  # a predicted step the core does not finish (see engine.py): the numpy engine's
            self._kernel.adopt(self._kernel.out)  # the core wrote its arrays: the kernel writes all of them anew
            res = self._step_numpy(state, u_nom, out)
            _bind_qp(self)  # (a compacted QP that outgrew its block was rebuilt: the core writes the new arrays)
            return res
        if self._pred is not None and not core.predicts:  # a step the core completed predicted nothing (a
            self._pred.plain(self._rows)  # manipulator: the enforced rows are the rows)
        status, violation, pending, detail = _STATUS_OF[code], core.violation, None, None
        if code > 1:  # neither ok nor corrected: the detail the numpy engine gives
            status, detail, violation, pending = self._compiled_detail(state, status, core)
        if out is None:
            return FilterResult._wrap(self._buf.copy(), self._sl, status, core.solve_time, detail, violation, pending)
        # the compiled step's hot loop: a memoryview copy costs a quarter of an ndarray assignment (_result)
        self._out_bytes[:] = self._bytes
        out.status, out.solve_time, out._detail, out.violation, out._pending = (status, core.solve_time, detail,
                                                                                violation, pending)
        return out

    def _qp_solve(self, core, out: FilterResult | None = None) -> int:
        """The solves of a QP the compiled core built (``qp.hpp``): the solver's own ``solve`` on the arrays the
        core wrote, the solution to the core (which checks it, and may add rows and ask for another solve; an
        ok/corrected step's result it writes into a bound ``out``: ``_DONE``)."""
        if self._pred is not None and not core.predicts:  # (a manipulator: the enforced rows are the rows)
            self._pred.plain(self._rows)
        bound = self._solver
        solve, A = bound.solver.solve, bound._Ac if bound.compact else self._A
        code = _NEEDS_SOLVE
        while code == _NEEDS_SOLVE:
            try:
                x = solve(A)
            except Exception as exc:  # (the fallback's detail names it: _BoundQP.resume)
                self._qp_first = (None, exc)
                return _NEEDS_RESUME
            try:
                code = core.qp_result_fast(x, out)
                if code == _UNTAKEN:  # (not a float64 vector of nu: the conversion, or the error, of qp_result)
                    code = core.qp_result(x)
            except TypeError:  # None, or not a float array the core takes: _BoundQP's checks say what it is
                code = _NEEDS_RESUME
        if code == _NEEDS_RESUME:
            self._qp_first = (x, None)
        return code

    def _qp_resume(self, state, core, out: FilterResult | None) -> FilterResult:
        """A compiled QP step whose solution the core did not take: ``_BoundQP`` resumes from the core's state."""
        law = self._kernel.out
        law.any_violated, law.any_binding, law._bound_ready, law._filler = (core.any_violated, core.any_binding,
                                                                            False, core.fill_bound)
        (x, error), self._qp_first = self._qp_first, None
        res = self._solve_and_check(state, self._rows, law, out, first=(x, error, core.qp_rounds))
        _bind_qp(self)
        return res

    def _compiled_refusal(self, state, note: int) -> None:
        """A state the compiled core refused: raise the numpy engine's error for it."""
        if note == _NOTE_NONUNIT:
            _unit_quaternion(state)
        if note == _NOTE_NONFINITE_STATE:
            self._validate(state)  # the system's StateError
        self._kernel.out.any_violated = False
        self._refuse_nonfinite(self._rows)
        raise StateError("the state gives NaN or inf on some row (the compiled core's check)")  # not reached

    def _compiled_detail(self, state, status: Status, core) -> tuple:
        """Status, detail, violation and pending text of a compiled step that is not plainly ok/corrected."""
        law = self._kernel.out
        law.any_violated, law.any_binding = core.any_violated, core.any_binding
        law._bound_ready = False
        law._filler = core.fill_bound  # the core's bound, for helpers that read it
        backend_detail = core.backend_detail or None
        note = core.note
        violation = core.violation
        if note == _NOTE_FALLBACK:
            claimed = _STATUS_OF[core.status_claimed]
            why = (f"the backend returned a command with NaN or inf (status {claimed.value}; largest |u_nom| "
                   f"{float(np.abs(self._u_nom).max()):.3g})")
            status, detail, violation = self._measure(Status.FALLBACK, self._last_resort(state, why), None)
        elif note == _NOTE_INACCURATE:
            claimed = _STATUS_OF[core.status_claimed]
            names = self._rows_missed(False)
            detail = self._join(backend_detail, f"the command misses the law's bounds by up to {core.measured:.3g} "
                                                f"(rows {names}; the backend said {claimed.value}): largest |u_nom| "
                                                f"{float(np.abs(self._u_nom).max()):.3g}")
        else:
            detail = backend_detail
        if core.prediction_failed and status is Status.INACCURATE and note not in (_NOTE_INACCURATE, _NOTE_FALLBACK):
            missed = [self.constraints.labels[i] for i in core.prediction_missed()]
            detail = self._join(detail, f"the exact prediction did not converge in {NEWTON_SOLVES} solves: two steps "
                                        f"ahead the command leaves rows {missed} above the model the backend met by "
                                        f"up to {core.prediction_miss:.3g}")
        # a recovering step's detail is composed when first read (the same text): without input bounds, or with
        # them where the core finds every row's bound within their reach (no row to name; else _detail names them)
        if status is Status.RECOVERING and ((self._solver.u_min is None and self._solver.u_max is None)
                                            or core.reach_clear()):
            return status, None, violation, (self.constraints.labels, law.violated.tobytes(),
                                              max(self._rows.h.tolist()), detail)
        return status, self._detail(status, detail), violation, None

    def _evaluate_rest(self, kin, failed_con, exc) -> list:
        """After ``failed_con`` raised ``exc``: evaluate the constraints after it (each may fail too); returns the
        failed ones as ``(constraint, job, exception)``."""
        failed, after = [], False
        for job in self._rows.jobs:
            con = job[0]
            if con is failed_con and not after:
                failed.append((con, job, exc))
                after = True
            elif after:
                try:
                    con.evaluate(kin, *job[1:])
                except Exception as later:
                    failed.append((con, job, later))
        return failed

    def _job_of(self, constraint) -> tuple:
        """The evaluation job (constraint and its views) of ``constraint`` in this filter's rows."""
        return next(job for job in self._rows.jobs if job[0] is constraint)

    def _leave_out(self, failed: list) -> None:
        """Rows of constraints that raised: zero in ``A``, ``b`` (and their own buffers, as at allocation), and a
        placeholder far inside the set for the law (``h = -1e6``, at rest, ``z_nom = 0``: inactive on every law),
        so that the command of last resort needs none of them."""
        rows = self._rows
        for con, job, _ in failed:
            sl = self.constraints.rows_of(con)
            job[3][...] = 0.0
            job[4][...] = 0.0
            rows.A[sl] = 0.0
            rows.b[sl] = 0.0
            rows.h[sl] = _PLACEHOLDER_H
            rows.hdot[sl] = 0.0
            self._z_nom[sl] = 0.0

    def _rows_failed(self, state, failed: list, out) -> FilterResult:
        """The step of a filter one of whose constraints raised: status ``fallback``, the command of last resort
        (which needs no row: ``system.brake`` with a ``dt``, else (14) over the other active rows), the failed
        rows reported as NaN (``h``, ``hdot``, ``phi``, ``z_nom``, ``z_law``) and inactive."""
        why = "; ".join(f"the constraint {con.name!r} raised {type(exc).__name__}: {exc}" for con, _, exc in failed)
        why += f" ({'its' if len(failed) == 1 else 'their'} rows are left out of this step)"
        detail = self._last_resort(state, why)
        status, detail, violation = self._measure(Status.FALLBACK, detail, None)
        work = self._work
        for con, job, _ in failed:
            sl = self.constraints.rows_of(con)
            for arr in (work.h, work.hdot, work.phi, work.z_nom, work.z_law):
                arr[sl] = np.nan
            work.active[sl] = work.binding[sl] = False
            work.zhat[sl] = np.inf
            con.prepare(job[3], job[4])  # the constant parts again, as at allocation (the buffers are zero)
        return self._result(out, status, 0.0, self._detail(status, detail), violation)

    def _newton(self, status: Status) -> Status:
        """The prediction's iteration (:mod:`safetyfilter.prediction`): predict at the command; while the true
        ``h`` two steps ahead exceeds the model the backend solved by more than ``PREDICTION_TOL``, install the
        model at the command and solve again (at most ``NEWTON_SOLVES`` solves in all). A miss left after them
        is kept for the step's ``inaccurate`` verdict."""
        pred, u, solver = self._pred, self._u, self._solver
        for solves in range(1, NEWTON_SOLVES + 1):
            if not np.isfinite(u).all():
                return status  # the filter's checks say what happened
            pred.evaluate_at(u)
            miss = pred.residual()
            if not miss > PREDICTION_TOL:
                return status
            if solves == NEWTON_SOLVES:
                break
            pred.install()
            self._nominal_pseudo_input(pred.A, pred.b)
            self._kernel.evaluate(self._rows.h, pred.hdot, self._z_nom)
            status = solver.solve(self._problem)
            if not isinstance(status, Status) or status is Status.FALLBACK or solver.u is not u:
                return status
        self._pred_miss = (f"the exact prediction did not converge in {NEWTON_SOLVES} solves: two steps ahead the "
                           f"command leaves rows {pred.labels_missed(self.constraints.labels)} above the model "
                           f"the backend met by up to {miss:.3g}")
        return status

    def _check_out(self, out) -> None:
        """Accept ``out`` if it is a result of this filter's size (remembered: the next call with it is free)."""
        m, nu = self._work.size
        if type(out) is not FilterResult:
            raise ConfigurationError(f"out must be a FilterResult (from filter.new_result()), got "
                                     f"{type(out).__name__}")
        if out.size != (m, nu) or out._buf.shape != self._buf.shape:
            raise ConfigurationError(f"out is a result for {out.size[0]} rows and {out.size[1]} inputs; this filter "
                                     f"has {m} rows and {nu} inputs: use filter.new_result()")
        self._checked_out = out
        self._out_bytes = memoryview(out._buf)  # (the compiled step copies its workspace into it through this)
        if self._core is not None and self._pred is None and not self._watched:
            # the core fills it on ok/corrected steps and recovering ones with a pending detail (those need
            # nothing from Python: no prediction's rows to copy, no braking note to join)
            self._core.bind_out(out, out._buf)

    def _detail(self, status: Status, detail: str | None) -> str | None:
        """Why a step is not ok (computed only on such steps: nothing on the normal path): the backend's reason;
        on a recovering step the rows the state violates; with input bounds, the rows whose bound is beyond
        their reach (a recovering step that met its rows names only rows out of reach, if any)."""
        if status is Status.RECOVERING:
            detail = _outside_detail(self.constraints.labels, self._kernel.out.violated.tobytes(),
                                     float(self._rows.h.max()), detail)
        elif detail is None:
            detail = f"the backend reported {status.value} without saying why"
        lo, hi = self.input_bounds
        if lo is None and hi is None:
            return detail
        reach = out_of_reach_detail(self.constraints.labels, self._A, self._b, self._kernel.out.zhat, lo, hi,
                                    report_none=status is not Status.RECOVERING)
        if reach is None:
            return detail
        return reach if not detail else f"{detail}; {reach}"

    def _set_u_nom(self, u_nom) -> None:
        """Copy ``u_nom`` into the workspace: exactly ``nu`` numbers, nothing broadcast, no mask dropped."""
        if isinstance(u_nom, np.ma.MaskedArray):  # np.asarray would drop the mask and read the masked values
            raise StateError(f"u_nom must be a plain array of {self.input_dim} numbers, got a masked array (its mask "
                             "would be dropped): fill it first, e.g. u_nom.filled(0.0)")
        try:
            arr = np.asarray(u_nom)
        except Exception as exc:
            raise StateError(f"u_nom must be an array of {self.input_dim} numbers, got {type(u_nom).__name__}") from exc
        if arr.dtype.kind not in "fiu":
            raise StateError(f"u_nom must be an array of numbers (shape ({self.input_dim},)), got an array of "
                             f"dtype {arr.dtype} holding {arr.ravel()[:3].tolist()}...")
        if arr.shape != self._u_shape:
            raise StateError(f"u_nom must have shape exactly ({self.input_dim},) (one value per input; nothing is "
                             f"broadcast), got shape {arr.shape}")
        self._u_nom[:] = arr

    def _refuse_nonfinite(self, rows) -> None:
        """Name the culprit: u_nom, the rows whose own values are not finite, or the rows whose products
        overflow (recomputed here, in the error path only). Returns if every value is finite after all (the
        check's dot product of large values overflowed)."""
        if not np.isfinite(self._u_nom).all():
            raise StateError(f"u_nom contains NaN or inf: {self._u_nom.tolist()}")
        labels = self.constraints.labels

        def names(mask) -> list[str]:
            return [lab for lab, is_bad in zip(labels, mask, strict=True) if is_bad]

        own = ~(np.isfinite(rows.h) & np.isfinite(rows.hdot) & np.isfinite(rows.b) & np.isfinite(rows.A).all(axis=1))
        if own.any():
            raise StateError(f"the state gives NaN or inf on the rows {names(own)}: check the state and the "
                             "constraints")
        with np.errstate(all="ignore"):
            z = self._A @ self._u_nom + self._b
            phi = self._work.phi
        bad = ~np.isfinite(z)
        if bad.any():
            raise StateError(f"z_nom = A u_nom + b overflows on the rows {names(bad)} (largest |u_nom| "
                             f"{float(np.abs(self._u_nom).max()):.3g}, largest |A| on them "
                             f"{float(np.abs(self._A[bad]).max()):.3g}): u_nom or the state is out of range")
        bad = ~np.isfinite(phi)
        if not bad.any():
            return  # large, finite values (the check's dot product overflowed)
        raise StateError(f"the law's Phi overflows on the rows {names(bad)} (h {rows.h[bad].tolist()}, hdot "
                         f"{rows.hdot[bad].tolist()}): the state is out of range")

    def _check_status(self, status) -> str | None:
        """A backend status that is not a Status member: accepted if it is a Status value, else refused."""
        try:
            Status(status)
        except ValueError:
            return f"the backend returned {status!r}, not a Status"
        return f"the backend returned the status {status!r} as a {type(status).__name__}, not a Status"

    def _take_command(self, su) -> str | None:
        """Read the command of a backend that replaced its ``u`` array: only a float array of shape (nu,)."""
        if type(su) is np.ndarray and su.shape == self._u_shape and su.dtype.kind == "f":
            self._u[:] = su
            return None
        shape = getattr(su, "shape", None)
        return (f"the backend's command is a {type(su).__name__}"
                f"{'' if shape is None else f' of shape {shape}'}, not a float array of shape {self._u_shape}")

    def _take_slack(self, slack, status: Status) -> str | None:
        if status is not Status.RELAXED:
            self._slack.fill(0.0)  # slack is zero unless relaxed (Status)
            return None
        if type(slack) is not np.ndarray or slack.shape != self._slack.shape:
            return (f"the backend's slack is a {type(slack).__name__} of shape {getattr(slack, 'shape', None)}, "
                    f"not a float array of shape {self._slack.shape}")
        self._slack[:] = slack
        return None

    def _last_resort(self, state, why: str) -> str:
        """The command of last resort (class docstring) into the workspace; returns the detail."""
        u = self._u
        self._slack.fill(0.0)  # the workspace's slack (a backend may have written into it)
        if self.dt is not None:
            try:
                self.system.brake(state, u)
                if np.isfinite(u).all():
                    return f"{why}; braking to rest in one step (system.brake)"
            except Exception as exc:  # fall through to (14)
                why = f"{why}; system.brake failed ({type(exc).__name__}: {exc})"
        if self._fallback is None:
            self._fallback = AnalyticBackend().bind(*self._work.size)
        self._fallback.solve(self._problem)
        u[:] = self._fallback.u
        if np.isfinite(u).all():
            return f"{why}; the closed-form correction (14) over the active rows instead"
        u.fill(0.0)
        return f"{why}; the closed form (14) is not finite either: u = 0"


    def _measure(self, status: Status, detail, violation) -> tuple[Status, str | None, float]:
        """The step's ``violation``, measured on the returned ``u`` (the backend's own figure is not taken on
        trust: a backend computes it on its correction, and ``u_nom + du`` can round away what it met): the
        largest excess of ``A u + b`` over the law's bound on the active rows, and of ``u`` over the input
        bounds, with the backend's figure if that is larger. A step reported ``ok`` or ``corrected`` whose
        command misses by more than the check tolerance becomes ``inaccurate``, with ``detail`` saying so."""
        relaxed = status is Status.RELAXED
        measured = self._row_violation(relaxed)
        lo, hi = self._solver.u_min, self._solver.u_max
        if lo is not None or hi is not None:
            u = self._u
            if hi is not None:
                measured = max(measured, float((u - hi).max()))
            if lo is not None:
                measured = max(measured, float((lo - u).max()))
        if violation is not None and type(violation) is not float:
            try:
                violation = float(violation)
            except (TypeError, ValueError):
                detail = self._join(detail, f"the backend's violation {violation!r} is not a number")
                violation = None
        if violation is None or not violation >= 0.0:  # None, NaN or negative (rows met with room to spare)
            violation = measured
        else:
            violation = max(violation, measured)
        law = self._kernel.out
        # a backend's "recovering" inside the set is a claim to have met every row, as "corrected" is
        claims_met = status in (Status.OK, Status.CORRECTED) or (status is Status.RECOVERING
                                                                 and not law.any_violated)
        if measured > self._check_tol and (claims_met or relaxed):
            names = self._rows_missed(relaxed)
            beyond = " beyond its slack" if relaxed else ""
            detail = self._join(detail, f"the command misses the law's bounds{beyond} by up to {measured:.3g} "
                                        f"(rows {names}; the backend said {status.value}): largest |u_nom| "
                                        f"{float(np.abs(self._u_nom).max()):.3g}")
            status = Status.INACCURATE
        if detail is not None and type(detail) is not str:
            detail = str(detail)
        return status, detail, violation

    @staticmethod
    def _join(detail, more: str) -> str:
        return more if not detail else f"{detail}; {more}"

    def _rows_missed(self, relaxed: bool = False) -> list[str]:
        """The active rows whose bound (plus the slack, on a relaxed step) the command misses by more than the
        check tolerance."""
        work = self._work
        with np.errstate(all="ignore"):
            r = self._A @ work.u + self._b - work.zhat - (work.slack if relaxed else 0.0)
        missed = work.active & (r > self._check_tol) & ~self._kernel.out.violated
        return [self.constraints.labels[i] for i in np.flatnonzero(missed).tolist()]

    def _row_violation(self, relaxed: bool = False) -> float:
        """Largest violation of the law's bounds ``A u + b <= zhat`` on the active rows by the command (0 if
        none; ``zhat`` is ``+inf`` on the other rows); on a relaxed step, of ``A u + b <= zhat + slack``.
        Outside the set, on the held rows only: a violated row is brought back as far as the held rows and the
        input bounds allow (``recovering``), not met."""
        law = self._kernel.out
        held = law.active & ~law.violated  # (on the other rows zhat is +inf, or the row is not met but returned)
        if not held.any():
            return 0.0
        with np.errstate(all="ignore"):  # (a huge u: A u may overflow; the excess is then inf)
            excess = self._A.dot(self._u) + self._b - law.zhat
            if relaxed:
                excess -= self._slack
        v = float(excess[held].max())
        return v if v > 0.0 else 0.0


_STATUS_OF = (Status.OK, Status.CORRECTED, Status.OVERCONSTRAINED, Status.RELAXED, Status.INACCURATE, Status.FALLBACK,
              Status.RECOVERING)
"""Status by the compiled core's code (``sfcore::Status``)."""
_NEEDS_BACKEND, _NEEDS_NUMPY, _NEEDS_SOLVE, _NEEDS_RESUME = 7, 8, 9, 10
"""The compiled core's codes for a step it hands to Python: the backend (a QP it does not build), the numpy
engine, the solve of the QP it built (``qp.hpp``), the backend's rules from the core's state."""
_NOTE_NONUNIT, _NOTE_NONFINITE, _NOTE_INACCURATE, _NOTE_FALLBACK, _NOTE_NONFINITE_STATE = 1, 2, 3, 4, 5
_SHAPE = -2
"""The compiled core's code for state arrays it cannot take (another size): the step is the numpy engine's."""
_UNTAKEN, _DONE = -3, 11
"""``step_fast``'s codes: arguments it does not read (Python's conversions then), and a step whose result it wrote
into the bound ``out`` (ok, corrected, or recovering with its detail pending)."""

_TRUSTED = (_BoundAnalytic, _BoundQP)
"""Bound backends of this library: their ``ok`` means ``u = u_nom`` (finite: the filter checked ``z_nom``)."""


def _check_dt_values(a: float | None, b: float | None, what_a: str, what_b: str) -> None:
    """Refuse two steps that are both given and differ (to a relative 1e-9), naming both.

    Parameters
    ----------
    a, b : float or None
        The steps (``None``: nothing to compare).
    what_a, what_b : str
        What each is, for the message.

    Raises
    ------
    safetyfilter.ConfigurationError
        Both given and not equal.
    """
    if a is None or b is None:
        return
    if not math.isclose(a, b, rel_tol=_DT_RTOL, abs_tol=0.0):
        raise ConfigurationError(f"{what_a} ({a:g} s) differs from {what_b} ({b:g} s): the filter, its law and its "
                                 "system must share one control period")


def _product(A: np.ndarray, x: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``A x`` into ``out``, summed over the columns in order.

    Not for speed: for agreement. The compiled core sums in this order; a BLAS product may sum in another, and
    a row at a tie of its law (``z_nom`` at round-off of a bound) would then go either way on the two engines.
    Keep the order (the tests compare the engines to 1e-12)."""
    np.multiply(A[:, 0], x[0], out=out)
    for j in range(1, A.shape[1]):
        out += A[:, j] * x[j]
    return out


def check_dt(law: Law, dt: float | None, what: str) -> None:
    """Refuse a law whose ``dt`` differs from the integrator's step ``dt``.

    Parameters
    ----------
    law : safetyfilter.laws.Law
    dt : float or None
        The integrator's step (``None``: nothing to compare).
    what : str
        What ``dt`` is, for the message (e.g. ``"the system's dt"``).

    Raises
    ------
    safetyfilter.ConfigurationError
        Both steps given and not equal (to a relative 1e-9).
    """
    if law.dt is None or dt is None:
        return
    if not math.isclose(law.dt, dt, rel_tol=_DT_RTOL, abs_tol=0.0):
        raise ConfigurationError(f"the law's dt ({law.dt:g} s) differs from {what} ({dt:g} s): the law predicts one "
                         "integrator step ahead and is only correct at the step it is integrated with")
