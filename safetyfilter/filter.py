"""The safety filter: constraint rows, a law and a backend, wired for a fast control loop."""

from __future__ import annotations

import math
import time
from collections.abc import Iterable

import numpy as np

from .backends.analytic import AnalyticBackend
from .backends.base import Backend, Problem, Status
from .constraints.base import Constraint
from .constraints.set import ConstraintSet
from .errors import ConfigurationError, StateError
from .fields import INPUT_FIELDS, ROW_FIELDS, ROW_FLAGS
from .laws import InvarianceLaw, Law, LawResult
from .systems.cartesian import CartesianSystem

_DT_RTOL = 1e-9


class FilterResult:
    """Everything one :meth:`SafetyFilter.step` decided.

    Arrays (the names of :data:`~safetyfilter.fields.STEP_FIELDS`): ``u`` the command; ``u_nom`` the nominal
    one; per row ``h``, ``hdot``, ``phi``, ``z_nom = A u_nom + b``, ``zhat`` (upper bound, ``+inf`` on
    inactive rows), ``z_law`` (the law's target: ``min(z_nom, zhat)`` on active rows, ``z_nom`` elsewhere),
    ``slack`` (relaxation of each row, zero unless ``status == "relaxed"``), ``active`` and ``binding``
    (bool). Scalars: ``status`` (:class:`Status`), ``detail`` (``None``, or why the step is not plainly ``ok``
    / ``corrected``: the solver's verdict or the failed check, in words), ``violation`` (the largest violation
    of the backend's own rows and bounds by ``u``; for the analytic backend its rows are the active rows'
    targets) and ``solve_time`` (seconds in the backend).

    A result belongs to whoever holds it: :meth:`SafetyFilter.step` returns a new one each call, or fills the
    one given as ``out=`` (see :meth:`empty` and :meth:`SafetyFilter.new_result`); nothing else writes it.
    The arrays are views of three blocks (inputs (2, nu), row values (7, m), row flags (2, m)), so that a
    result costs three array copies.
    """

    __slots__ = ("_flags", "_inputs", "_values", "detail", "solve_time", "status", "violation")

    def __init__(self, inputs: np.ndarray, values: np.ndarray, flags: np.ndarray, status: Status = Status.OK,
                 solve_time: float = 0.0, detail: str | None = None, violation: float = 0.0):
        """Wrap blocks laid out as :mod:`safetyfilter.fields` says (use :meth:`empty` to make one).

        Parameters
        ----------
        inputs : float64 array (2, nu), the rows of :data:`~safetyfilter.fields.INPUT_FIELDS`.
        values : float64 array (7, m), the rows of :data:`~safetyfilter.fields.ROW_FIELDS`.
        flags : bool array (2, m), the rows of :data:`~safetyfilter.fields.ROW_FLAGS`.

        Raises
        ------
        ConfigurationError
            if a block has another type, dtype or shape.
        """
        for blk, name, rows, dtype in ((inputs, "inputs", len(INPUT_FIELDS), np.float64),
                                       (values, "values", len(ROW_FIELDS), np.float64),
                                       (flags, "flags", len(ROW_FLAGS), np.bool_)):
            if type(blk) is not np.ndarray or blk.ndim != 2 or blk.shape[0] != rows or blk.dtype != dtype:
                raise ConfigurationError(f"{name} must be a {np.dtype(dtype).name} array of shape ({rows}, n), got "
                                         f"{type(blk).__name__} {getattr(blk, 'shape', '')}")
        if values.shape[1] != flags.shape[1]:
            raise ConfigurationError(f"values and flags must have one row count, got {values.shape[1]} and "
                                     f"{flags.shape[1]}")
        self._inputs, self._values, self._flags = inputs, values, flags
        self.status, self.solve_time, self.detail, self.violation = status, solve_time, detail, violation

    @classmethod
    def empty(cls, m: int, nu: int) -> FilterResult:
        """A result for a filter with ``m`` rows and ``nu`` inputs, to pass as ``step(..., out=)``.

        Parameters
        ----------
        m : number of constraint rows (``SafetyFilter.constraints.size``).
        nu : number of inputs (``SafetyFilter.input_dim``).

        Returns
        -------
        FilterResult
            zeros, ``zhat = +inf``, status ``ok``.
        """
        values = np.zeros((len(ROW_FIELDS), int(m)))
        values[_ZHAT] = np.inf
        return cls(np.zeros((len(INPUT_FIELDS), int(nu))), values, np.zeros((len(ROW_FLAGS), int(m)), bool))

    @property
    def size(self) -> tuple[int, int]:
        """``(m, nu)``: rows and inputs."""
        return self._values.shape[1], self._inputs.shape[1]

    def copy(self) -> FilterResult:
        """An independent copy (arrays and scalars)."""
        return FilterResult(self._inputs.copy(), self._values.copy(), self._flags.copy(), self.status,
                            self.solve_time, self.detail, self.violation)

    @property
    def ok(self) -> bool:
        """True when the command meets every row the backend was asked to enforce."""
        return self.status in (Status.OK, Status.CORRECTED)

    def __repr__(self) -> str:
        m, nu = self.size
        return (f"FilterResult(status={self.status.value!r}, m={m}, nu={nu}, u={self.u.tolist()}, "
                f"violation={self.violation:.3g}, detail={self.detail!r})")


def _view(block: str, index: int, doc: str) -> property:
    def get(self):
        return getattr(self, block)[index]

    return property(get, doc=doc)


for _i, _name in enumerate(INPUT_FIELDS):
    setattr(FilterResult, _name, _view("_inputs", _i, f"``{_name}`` (nu,), see the class docstring"))
for _i, _name in enumerate(ROW_FIELDS):
    setattr(FilterResult, _name, _view("_values", _i, f"``{_name}`` (m,), see the class docstring"))
for _i, _name in enumerate(ROW_FLAGS):
    setattr(FilterResult, _name, _view("_flags", _i, f"``{_name}`` (m,) bool, see the class docstring"))
_ZHAT = ROW_FIELDS.index("zhat")


class SafetyFilter:
    """Supervises a nominal command and corrects it only when needed to stay in the admissible set.

    Each :meth:`step`: the system gives the frame kinematics; the constraint set stacks every row into
    ``h, hdot`` and ``z = A u + b``; the law turns ``(h, hdot, z_nom)`` into the active set, the bound
    ``zhat`` and the target ``z_law``; the backend returns ``u`` and a status, which the filter checks.

    ``constraints``: a :class:`ConstraintSet` or constraints. ``law``: default :class:`InvarianceLaw` (the
    seed's (13)). ``backend``: default :class:`AnalyticBackend` (14). ``system``: default a
    :class:`CartesianSystem` with the law's ``dt``. A law with a ``dt`` must match the system's step (the
    laws look one integrator step ahead): a mismatch is refused.

    **The filter's own check** (whatever the backend): a backend that raises, returns something that is not
    a :class:`Status`, or leaves a command that is not a finite float array of shape ``(nu,)``, gives status
    ``fallback`` with ``detail`` saying what happened, and ``u`` is the last resort: with a ``dt`` (the
    system's), the system's brake to rest in one step (``system.brake``); without one (the conventional law
    on a system built without ``dt``), the closed-form correction (14) over the active rows (what
    :class:`AnalyticBackend` computes; finite for the finite rows the filter has checked), or ``u = 0`` if
    even that is not finite.
    """

    def __init__(self, constraints: ConstraintSet | Iterable[Constraint] | Constraint, law: Law | None = None,
                 backend: Backend | None = None, system=None):
        if not isinstance(constraints, ConstraintSet):
            constraints = ConstraintSet(constraints)
        law = InvarianceLaw() if law is None else law
        backend = AnalyticBackend() if backend is None else backend
        if not isinstance(law, Law):
            raise TypeError(f"law must be a Law (e.g. sf.InvarianceLaw()), got {type(law).__name__}")
        if not isinstance(backend, Backend):
            raise TypeError(f"backend must be a Backend (e.g. sf.AnalyticBackend()), got {type(backend).__name__}")
        if system is None:
            system = CartesianSystem(dt=law.dt)
        check_dt(law, getattr(system, "dt", None), "the system's dt")
        if constraints.joint and getattr(system, "nq", None) is None:
            raise ConfigurationError("joint-space constraints need a system with joints (e.g. a Manipulator)")
        self.constraints, self.law, self.backend, self.system = constraints, law, backend, system
        m, nu = constraints.size, system.input_dim
        self.input_dim = nu
        # the workspace is a result's blocks: rows, law and the filter write into their views in place
        self._work = work = FilterResult.empty(m, nu)
        self._u_nom, self._u, self._z_nom = work.u_nom, work.u, work.z_nom
        self._rows = constraints.allocate(nu, system.identity_jacobian, h=work.h, hdot=work.hdot)
        self._kernel = law.bind(constraints.gamma, constraints.relative_degree,
                                out=LawResult(work.phi, work.active, work.binding, work.zhat, work.z_law))
        self._solver = backend.bind(m, nu)
        self._slack, self._slack_set = work.slack, False
        self._u_shape = (nu,)
        self._problem = Problem(self._u_nom, self._rows.A, self._rows.b, self._z_nom, self._kernel.out)
        self._fallback: AnalyticBackend | None = None

    @property
    def labels(self) -> tuple[str, ...]:
        return self.constraints.labels

    @property
    def dt(self) -> float | None:
        return getattr(self.system, "dt", None)

    def new_result(self) -> FilterResult:
        """An empty result of this filter's size, to fill with ``step(state, u_nom, out=result)``."""
        return FilterResult.empty(self.constraints.size, self.input_dim)

    def step(self, state, u_nom, out: FilterResult | None = None) -> FilterResult:
        """Filter one nominal command.

        Parameters
        ----------
        state : a state of the filter's system (e.g. :class:`CartesianState`).
        u_nom : the nominal command, a float array of shape exactly ``(nu,)``.
        out : optional result to fill in place (from :meth:`new_result`), for a loop that allocates nothing.

        Returns
        -------
        FilterResult
            a new result (or ``out``); nothing else writes its arrays.

        Raises
        ------
        StateError
            ``u_nom`` of another shape, not numeric, NaN or inf, or a state whose rows are not finite (the
            message names the rows and the culprit).
        ConfigurationError
            ``out`` is not a result of this filter's size.
        """
        if out is not None and (type(out) is not FilterResult or out._values.shape != self._work._values.shape
                                or out._inputs.shape != self._work._inputs.shape):
            self._refuse_out(out)
        self._set_u_nom(u_nom)
        self.system.validate_state(state)
        rows = self.constraints.evaluate(self.system.kinematics(state), self._rows)
        z_nom = self._z_nom
        rows.A.dot(self._u_nom, out=z_nom)
        z_nom += rows.b
        # NaN or inf in u_nom, A or b reaches every z_nom, and in h or hdot reaches phi: two checks cover all
        if not math.isfinite(z_nom.dot(z_nom)):
            self._refuse_nonfinite(rows, "z_nom")
        law = self._kernel.evaluate(rows.h, rows.hdot, z_nom)
        if not math.isfinite(law.phi.dot(law.phi)):
            self._refuse_nonfinite(rows, "phi")
        solver = self._solver
        t0 = time.perf_counter_ns()
        try:
            status = solver.solve(self._problem)
        except Exception as exc:  # a user backend's error must not leave the robot without a command
            status, why = None, f"the backend raised {type(exc).__name__}: {exc}"
        else:
            why = None
        solve_time = (time.perf_counter_ns() - t0) * 1e-9
        u, su = self._u, solver.u
        if why is None:
            if type(su) is np.ndarray and su.shape == self._u_shape:
                u[:] = su
                if status.__class__ is not Status:
                    why = self._check_status(status)
                elif not math.isfinite(u.dot(u)):
                    why = f"the backend returned a command with NaN or inf (status {status.value})"
            else:
                why = self._take_command(su)
        if why is None and status is Status.RELAXED:  # the only status with slack (Status)
            why = self._take_slack(solver.slack)
        elif self._slack_set:
            self._slack.fill(0.0)
            self._slack_set = False
        if why is None:
            detail, violation = getattr(solver, "detail", None), getattr(solver, "violation", None)
        else:
            status, detail, violation = Status.FALLBACK, self._last_resort(state, why), None
        work = self._work
        if violation is None:
            violation = self._row_violation()
        if out is None:
            return FilterResult(work._inputs.copy(), work._values.copy(), work._flags.copy(), status, solve_time,
                                detail, violation)
        np.copyto(out._inputs, work._inputs)
        np.copyto(out._values, work._values)
        np.copyto(out._flags, work._flags)
        out.status, out.solve_time, out.detail, out.violation = status, solve_time, detail, violation
        return out

    def _refuse_out(self, out) -> None:
        m, nu = self._work.size
        if not isinstance(out, FilterResult):
            raise ConfigurationError(f"out must be a FilterResult (from filter.new_result()), got "
                                     f"{type(out).__name__}")
        raise ConfigurationError(f"out is a result for {out.size[0]} rows and {out.size[1]} inputs; this filter has "
                                 f"{m} rows and {nu} inputs: use filter.new_result()")

    def _set_u_nom(self, u_nom) -> None:
        u = self._u_nom
        if type(u_nom) is np.ndarray and u_nom.shape == self._u_shape and u_nom.dtype.kind in "fiu":
            u[:] = u_nom  # the fast path: no conversion
            return
        try:
            arr = np.asarray(u_nom)
        except Exception as exc:
            raise StateError(f"u_nom must be an array of {self.input_dim} numbers, got {type(u_nom).__name__}") from exc
        if arr.dtype.kind not in "fiub":
            raise StateError(f"u_nom must be an array of numbers (shape ({self.input_dim},)), got an array of "
                             f"dtype {arr.dtype} holding {arr.ravel()[:3].tolist()}...")
        if arr.shape != self._u_shape:
            raise StateError(f"u_nom must have shape exactly ({self.input_dim},) (one value per input; nothing is "
                             f"broadcast), got shape {arr.shape}")
        u[:] = arr

    def _refuse_nonfinite(self, rows, where: str) -> None:
        """Name the culprit: u_nom, the rows whose own values are not finite, or the rows whose products
        overflow (recomputed here, in the error path only)."""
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
            z = rows.A @ self._u_nom + rows.b
            phi = self._work.phi
        if where == "z_nom":
            bad = ~np.isfinite(z)
            raise StateError(f"z_nom = A u_nom + b overflows on the rows {names(bad)} (largest |u_nom| "
                             f"{float(np.abs(self._u_nom).max()):.3g}, largest |A| on them "
                             f"{float(np.abs(rows.A[bad]).max()):.3g}): u_nom or the state is out of range")
        bad = ~np.isfinite(phi)
        raise StateError(f"the law's Phi overflows on the rows {names(bad)} (h {rows.h[bad].tolist()}, hdot "
                         f"{rows.hdot[bad].tolist()}): the state is out of range")

    def _check_status(self, status) -> str | None:
        """A backend status that is not a Status member: accepted if it is a Status value, else refused."""
        try:
            Status(status)
        except ValueError:
            return f"the backend returned {status!r}, not a Status"
        return f"the backend returned the status {status!r} as a {type(status).__name__}, not a Status"

    def _take_command(self, su) -> str:
        shape = getattr(su, "shape", None)
        return (f"the backend's command is a {type(su).__name__}"
                f"{'' if shape is None else f' of shape {shape}'}, not a float array of shape {self._u_shape}")

    def _take_slack(self, slack) -> str | None:
        self._slack_set = True
        try:
            if type(slack) is not np.ndarray or slack.shape != self._slack.shape:
                raise ValueError(f"shape {getattr(slack, 'shape', None)}")
            self._slack[:] = slack
        except (TypeError, ValueError) as exc:
            return f"the backend's slack is not a float array of shape {self._slack.shape} ({exc})"
        return None

    def _last_resort(self, state, why: str) -> str:
        """The command of last resort (class docstring) into the workspace; returns the detail."""
        u = self._u
        self._slack.fill(0.0)
        if self.dt is not None:
            try:
                self.system.brake(state, u)
                if math.isfinite(u.dot(u)):
                    return f"{why}; braking to rest in one step (system.brake)"
            except Exception as exc:  # fall through to (14)
                why = f"{why}; system.brake failed ({type(exc).__name__}: {exc})"
        if self._fallback is None:
            self._fallback = AnalyticBackend().bind(*self._work.size)
        self._fallback.solve(self._problem)
        u[:] = self._fallback.u
        if math.isfinite(u.dot(u)):
            return f"{why}; the closed-form correction (14) over the active rows instead"
        u.fill(0.0)
        return f"{why}; the closed form (14) is not finite either: u = 0"


    def _row_violation(self) -> float:
        """Largest violation of the law's bounds ``A u + b <= zhat`` on the active rows by the command."""
        rows, work = self._rows, self._work
        if not work.active.any():
            return 0.0
        with np.errstate(all="ignore"):
            r = (rows.A @ work.u + rows.b - work.zhat)[work.active]
        return max(0.0, float(r.max()))


def check_dt(law: Law, dt: float | None, what: str) -> None:
    """Refuse a law whose ``dt`` differs from the integrator's step ``dt``."""
    if law.dt is None or dt is None:
        return
    if not math.isclose(law.dt, dt, rel_tol=_DT_RTOL, abs_tol=0.0):
        raise ConfigurationError(f"the law's dt ({law.dt:g} s) differs from {what} ({dt:g} s): the law predicts one "
                         "integrator step ahead and is only correct at the step it is integrated with")
