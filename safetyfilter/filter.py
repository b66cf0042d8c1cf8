"""The safety filter: constraint rows, a law and a backend, wired for a fast control loop."""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from .backends.analytic import AnalyticBackend
from .backends.base import Backend, Problem, Status
from .braking import check_constant_rows, out_of_reach_detail
from .constraints.base import Constraint
from .constraints.set import ConstraintSet
from .laws import InvarianceLaw, Law
from .systems.cartesian import CartesianSystem

_DT_RTOL = 1e-9


@dataclass(eq=False)
class FilterResult:
    """Everything one :meth:`SafetyFilter.step` decided.

    ``u`` the command; ``u_nom`` the nominal one; per row ``h``, ``hdot``, ``phi``, ``active``, ``binding``,
    ``z_nom = A u_nom + b``, ``zhat`` (upper bound, ``+inf`` on inactive rows), ``z`` (the law's target) and
    ``slack`` (relaxation of each row, zero unless ``status == "relaxed"``); ``status`` (:class:`Status`),
    ``solve_time`` (seconds in the backend) and ``detail``: ``None`` on ``ok``/``corrected`` steps, otherwise
    why (the backend's reason; with input bounds, also the rows whose bound no bounded command reaches,
    "cannot brake rows [...]").

    The arrays belong to the filter and are overwritten by the next step (no allocation in the loop): call
    :meth:`copy` to keep one.
    """

    u: np.ndarray
    u_nom: np.ndarray
    h: np.ndarray
    hdot: np.ndarray
    phi: np.ndarray
    active: np.ndarray
    binding: np.ndarray
    z_nom: np.ndarray
    zhat: np.ndarray
    z: np.ndarray
    slack: np.ndarray
    status: Status = Status.OK
    solve_time: float = 0.0
    detail: str | None = None

    def copy(self) -> FilterResult:
        arrays = {k: getattr(self, k).copy() for k in
                  ("u", "u_nom", "h", "hdot", "phi", "active", "binding", "z_nom", "zhat", "z", "slack")}
        return FilterResult(**arrays, status=self.status, solve_time=self.solve_time, detail=self.detail)

    @property
    def ok(self) -> bool:
        """True when the command meets every row the backend was asked to enforce."""
        return self.status in (Status.OK, Status.CORRECTED)


class SafetyFilter:
    """Supervises a nominal command and corrects it only when needed to stay in the admissible set.

    Each :meth:`step`: the system gives the frame kinematics; the constraint set stacks every row into
    ``h, hdot`` and ``z = A u + b``; the law turns ``(h, hdot, z_nom)`` into the active set and the bound
    ``zhat``; the backend returns ``u`` and a status.

    ``constraints``: a :class:`ConstraintSet` or constraints. ``law``: default :class:`InvarianceLaw` (the
    seed's (13)). ``backend``: default :class:`AnalyticBackend` (14). ``system``: default a
    :class:`CartesianSystem` with the law's ``dt``. A law with a ``dt`` must match the system's step (the
    laws look one integrator step ahead): a mismatch is refused.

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
    ``check_braking=False`` skips the check, for users who accept that risk knowingly. Rows whose gradient
    depends on the state (spheres, the cone, a manipulator's task rows) cannot be checked once: see
    :func:`~safetyfilter.braking_capacity` and the ``detail`` of steps that cannot brake them.
    """

    def __init__(self, constraints: ConstraintSet | Iterable[Constraint] | Constraint, law: Law | None = None,
                 backend: Backend | None = None, system=None, *, check_braking: bool = True):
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
            raise ValueError("joint-space constraints need a system with joints (e.g. a Manipulator)")
        self.constraints, self.law, self.backend, self.system = constraints, law, backend, system
        # a private kinematics workspace: filters sharing a system (and threads) never share per-step buffers
        bind = getattr(system, "bind", None)
        self._kinematics = bind().kinematics if callable(bind) else system.kinematics
        m, nu = constraints.size, system.input_dim
        self.input_dim = nu
        if not isinstance(check_braking, bool):
            raise TypeError(f"check_braking must be True or False, got {check_braking!r}")
        self.check_braking = check_braking
        self._rows = constraints.allocate(nu, system.identity_jacobian)
        self._kernel = law.bind(constraints.gamma, constraints.relative_degree, getattr(system, "dt", None))
        self._solver = backend.bind(m, nu)
        if check_braking:
            # right after allocate: prepare() has written the constant rows' A and b
            check_constant_rows(constraints, self._rows.A, self._rows.b, self._rows.identity_jacobian,
                                *self.input_bounds)
        self._u_nom = np.zeros(nu)
        self._z_nom = np.zeros(m)
        rows, lr = self._rows, self._kernel.out
        self._problem = Problem(self._u_nom, rows.A, rows.b, self._z_nom, lr)
        self._result = FilterResult(self._solver.u, self._u_nom, rows.h, rows.hdot, lr.phi, lr.active,
                                    lr.binding, self._z_nom, lr.zhat, lr.z, self._solver.slack)

    def __getstate__(self) -> dict:
        # Only the configuration: the per-step buffers are views into one another (rows, law and backend
        # outputs, the system's kinematics), which a pickle or a deep copy would turn into independent arrays
        # that the evaluation no longer writes. The copy is built anew from the copied parts (__setstate__).
        return {"constraints": self.constraints, "law": self.law, "backend": self.backend, "system": self.system,
                "check_braking": self.check_braking}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["constraints"], state["law"], state["backend"], state["system"],
                      check_braking=state.get("check_braking", True))

    @property
    def labels(self) -> tuple[str, ...]:
        return self.constraints.labels

    @property
    def dt(self) -> float | None:
        return getattr(self.system, "dt", None)

    @property
    def input_bounds(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """``(u_min, u_max)`` (nu,) the backend enforces, or ``(None, None)`` (e.g. the analytic backend)."""
        return self._solver.u_min, self._solver.u_max

    def step(self, state, u_nom) -> FilterResult:
        """Filter one nominal command. The result's arrays are reused by the next call (see FilterResult)."""
        self._set_u_nom(u_nom)
        self.system.validate_state(state)
        rows = self.constraints.evaluate(self._kinematics(state), self._rows)
        z_nom = self._z_nom
        rows.A.dot(self._u_nom, out=z_nom)
        z_nom += rows.b
        # NaN or inf in u_nom, A or b reaches every z_nom, and in h or hdot reaches phi: two checks cover all
        if not math.isfinite(z_nom.dot(z_nom)):
            self._refuse_nonfinite(rows)
        law = self._kernel.evaluate(rows.h, rows.hdot, z_nom)
        if not math.isfinite(law.phi.dot(law.phi)):
            self._refuse_nonfinite(rows)
        t0 = time.perf_counter_ns()
        status = self._solver.solve(self._problem)
        res = self._result
        res.solve_time = (time.perf_counter_ns() - t0) * 1e-9
        if status is not Status.OK and not math.isfinite(self._solver.u.dot(self._solver.u)):
            # cannot happen with finite inputs; never hand NaN to a robot
            self.system.brake(state, self._solver.u)
            status = Status.FALLBACK
        if law.any_violated and (status is Status.OK or status is Status.CORRECTED):
            status = Status.RECOVERING
        res.status = status
        if status is Status.OK or status is Status.CORRECTED:
            res.detail = None
        else:
            res.detail = self._detail(status)
        return res

    def _detail(self, status: Status) -> str | None:
        """Why a step is not ok: the backend's reason, and the rows whose bound is beyond the input bounds'
        reach (computed only on such steps: nothing on the normal path). A recovering step that met its rows
        names only rows out of reach, if any."""
        detail = getattr(self._solver, "detail", None)
        rows = self._rows
        reach = out_of_reach_detail(self.constraints.labels, rows.A, rows.b, self._kernel.out.zhat,
                                    *self.input_bounds, report_none=status is not Status.RECOVERING)
        if reach is None:
            return detail
        return reach if not detail else f"{detail}; {reach}"

    def _set_u_nom(self, u_nom) -> None:
        u = self._u_nom
        try:
            u[:] = u_nom
        except (ValueError, TypeError) as exc:
            raise ValueError(f"u_nom must have shape ({self.input_dim},), got {np.shape(u_nom)}") from exc
        if np.ndim(u_nom) != 1:
            raise ValueError(f"u_nom must have shape ({self.input_dim},), got {np.shape(u_nom)}")

    def _refuse_nonfinite(self, rows) -> None:
        if not np.isfinite(self._u_nom).all():
            raise ValueError(f"u_nom contains NaN or inf: {self._u_nom.tolist()}")
        bad = ~(np.isfinite(rows.h) & np.isfinite(rows.hdot) & np.isfinite(rows.b) & np.isfinite(rows.A).all(axis=1))
        names = [lab for lab, is_bad in zip(self.constraints.labels, bad, strict=True) if is_bad]
        raise ValueError(f"the state gives NaN or inf on the rows {names}: check the state and the constraints")


def check_dt(law: Law, dt: float | None, what: str) -> None:
    """Refuse a law whose ``dt`` differs from the integrator's step ``dt``."""
    if law.dt is None or dt is None:
        return
    if not math.isclose(law.dt, dt, rel_tol=_DT_RTOL, abs_tol=0.0):
        raise ValueError(f"the law's dt ({law.dt:g} s) differs from {what} ({dt:g} s): the law predicts one "
                         "integrator step ahead and is only correct at the step it is integrated with")
