"""The two engines of a :class:`~safetyfilter.SafetyFilter` step: the compiled core and the numpy reference.

``engine="numpy"`` runs the step as the Python modules read (constraints -> law -> backend -> the filter's
checks). ``engine="compiled"`` runs the same step fused in C++ (``safetyfilter._core``, built by
``pip install .``): the same rows, laws, backend and checks, held equal to the numpy engine by property tests.
``engine="auto"`` (the default) takes the compiled core when it runs every part of the filter, and numpy
otherwise. :func:`unsupported` names the parts the core does not run.

The compiled engine runs, on the :class:`~safetyfilter.CartesianSystem`: :class:`~safetyfilter.CartesianBox`,
:class:`~safetyfilter.HalfSpace`, :class:`~safetyfilter.Sphere` and :class:`~safetyfilter.OrientationCone` rows;
the laws :class:`~safetyfilter.InvarianceLaw`, :class:`~safetyfilter.ChatteringReduction` (both variants),
:class:`~safetyfilter.DiscreteInvarianceLaw`, :class:`~safetyfilter.ExponentialCBF` and
:class:`~safetyfilter.DiscreteCBF`; the :class:`~safetyfilter.AnalyticBackend` in full; with a
:class:`~safetyfilter.QPBackend` (or :class:`~safetyfilter.backends.CvxpyBackend`) the core evaluates the rows
and the law and completes the steps on which nothing binds (the QP's own ``ok``); on a step that needs the QP
(inequality mode) the core builds it in the backend's arrays (the rows with a bound, gathered into the compacted
block above 32 rows; the bounds in the solver adapter's own layout where it has one, daqp's), the solver solves
it through its persistent API from Python, and the core checks the solution as the numpy engine does. A step
whose solution is not plainly met (infeasible, a solver error, an inaccurate or malformed solution) is handed
back to the backend in Python from that point (the recovery QP, the slack problem, the fallback), and equality
mode runs in Python throughout. The discrete law's exact prediction
(:mod:`safetyfilter.prediction`) runs in the core on the Cartesian system and on a manipulator whose kinematics the
core computes (the configurations ``q+``, ``q++`` through Pinocchio on the core's own prediction ``Data``: the task
rows mapped by the frame Jacobian at ``q++``, the body rows at the predicted body points), with the analytic backend
and with a QP backend (the core iterates it: after each solve it predicts at the command and, while the model
misses, builds the QP on the new model for another solve through the solver's API, at most
``prediction.NEWTON_SOLVES``). A predicted QP step whose solution Python would resume (infeasible, a solver error,
an inaccurate solution, a compacted block too small) is the numpy engine's step, from its start. Subclasses of
these are not taken for them (they may change what a step computes): they run on numpy.

On a :class:`~safetyfilter.Manipulator` the core computes the kinematics too, with Pinocchio's C++ library on its
own copy of the robot's model (handed over once by ``model.saveToString()``; ``src/core/kinematics.hpp``), and runs
the same rows plus the joint limits and the whole-arm rows (``ArmClearance``, ``SelfClearance``: the body spheres'
points in ``src/core/body.hpp``); the step makes no Pinocchio call from Python. That needs the Pinocchio the core
was built against (``_core.pinocchio_version``) to be the one this process runs: otherwise :func:`unsupported`
names both versions and a manipulator's filter runs on numpy.
"""

from __future__ import annotations

import numpy as np

from .backends.analytic import AnalyticBackend
from .backends.cvxpy_backend import CvxpyBackend
from .backends.qp import QPBackend, _BoundQP
from .constraints.cartesian import CartesianBox, HalfSpace, Sphere
from .constraints.joint import JointPositionLimits, JointVelocityLimits
from .constraints.orientation import OrientationCone
from .errors import ConfigurationError
from .laws import ChatteringReduction, DiscreteInvarianceLaw, InvarianceLaw
from .laws.cbf import DiscreteCBF, ExponentialCBF
from .prediction import WINDOW, prediction_constraints
from .systems.cartesian import CartesianSystem

ENGINES = ("auto", "compiled", "numpy")
"""The values of ``SafetyFilter(..., engine=...)``."""

try:
    from . import _core
except ImportError as exc:  # a source tree without the built extension
    _core = None
    _IMPORT_ERROR = f"{type(exc).__name__}: {exc}"
else:
    _IMPORT_ERROR = None
# the Pinocchio the core was built against (None: a core without it); a manipulator's model goes to the core
# only when the process runs that very version (the core links Pinocchio's C++ library, whose ABI is the
# version's: another one would read the model with another layout)
_CORE_PINOCCHIO = getattr(_core, "pinocchio_version", None)

try:  # the whole-arm rows (the body spheres)
    from .constraints.body import ArmClearance, BoxObstacle, SelfClearance
except ImportError:  # (not in this tree yet)
    ArmClearance = BoxObstacle = SelfClearance = None
_BODY_ROWS = tuple(cls for cls in (ArmClearance, SelfClearance) if cls is not None)

_ROWS = (CartesianBox, HalfSpace, Sphere, OrientationCone, JointPositionLimits, JointVelocityLimits, *_BODY_ROWS)
_BACKENDS = (AnalyticBackend, QPBackend, CvxpyBackend)
_LAWS = (InvarianceLaw, ChatteringReduction, DiscreteInvarianceLaw, ExponentialCBF, DiscreteCBF)


def is_manipulator(system) -> bool:
    """Whether ``system`` is a :class:`~safetyfilter.Manipulator` (not a subclass), without importing Pinocchio.

    Parameters
    ----------
    system : object

    Returns
    -------
    bool
    """
    cls = type(system)
    return cls.__name__ == "Manipulator" and cls.__module__ == "safetyfilter.systems.manipulator"


def available() -> bool:
    """Whether the compiled core is importable here (``safetyfilter._core``, built by ``pip install .``).

    Returns
    -------
    bool
    """
    return _core is not None


def unsupported(constraints, law, backend, system) -> list[str]:
    """The parts of a filter the compiled core does not run (empty: it runs all of them).

    Parameters
    ----------
    constraints : safetyfilter.ConstraintSet
    law : safetyfilter.laws.Law
    backend : safetyfilter.backends.Backend
    system : object
        The filter's system.

    Returns
    -------
    list of str
        One entry per part, e.g. ``"constraint 'wall' (FunctionConstraint)"``.
    """
    parts = []
    if _core is None:
        parts.append(f"the compiled core itself (not built: {_IMPORT_ERROR})")
    if type(system) is not CartesianSystem and not is_manipulator(system):
        parts.append(f"the system ({type(system).__name__})")
    elif _core is not None and is_manipulator(system):
        why = _pinocchio_mismatch()
        if why is not None:
            parts.append(f"the manipulator's kinematics ({why})")
    for con in constraints:
        if type(con) not in _ROWS:
            parts.append(f"constraint {con.name!r} ({type(con).__name__})")
        elif _BODY_ROWS and type(con) in _BODY_ROWS:
            why = _body_mismatch(con, system)
            if why is not None:
                parts.append(f"constraint {con.name!r} ({type(con).__name__}: {why})")
    if type(law) not in _LAWS:
        parts.append(f"the law ({type(law).__name__})")
    if type(backend) not in _BACKENDS:
        parts.append(f"the backend ({type(backend).__name__})")
    return parts


def _pinocchio_mismatch() -> str | None:
    """Why the core may not compute a manipulator's kinematics in this process (``None``: it may)."""
    import pinocchio  # (loaded already: the manipulator was built with it)

    running = getattr(pinocchio, "__version__", None)
    if _CORE_PINOCCHIO is None:
        return "this build of the compiled core has no Pinocchio: reinstall safetyfilter (pip install .) to build it"
    if running != _CORE_PINOCCHIO:
        return (f"the compiled core was built against Pinocchio {_CORE_PINOCCHIO} and this process runs Pinocchio "
                f"{running}: install pin=={_CORE_PINOCCHIO}, or reinstall safetyfilter to build it against this one")
    return None


def _body_mismatch(con, system) -> str | None:
    """Why the core may not run a body row on ``system`` (its frames are read in the system's model)."""
    if not is_manipulator(system):
        return "body rows need a Manipulator"
    try:
        con._check_model(system.model)  # (the numpy engine's check, which it makes on the first step)
    except ConfigurationError as exc:
        return str(exc)
    return None


def resolve(engine, constraints, law, backend, system) -> str:
    """``"compiled"`` or ``"numpy"`` for a requested ``engine``.

    Parameters
    ----------
    engine : str
        One of ``ENGINES``.
    constraints, law, backend, system
        The filter's parts.

    Returns
    -------
    str

    Raises
    ------
    safetyfilter.ConfigurationError
        An ``engine`` not in ``ENGINES``, or ``"compiled"`` with a part the core does not run (named).
    """
    if not isinstance(engine, str) or engine not in ENGINES:
        raise ConfigurationError(f"engine must be one of {ENGINES}, got {engine!r}")
    if engine == "numpy":
        return "numpy"
    missing = unsupported(constraints, law, backend, system)
    if not missing:
        return "compiled"
    if engine == "compiled":
        raise ConfigurationError(f"engine='compiled' does not run {', '.join(missing)}: use engine='auto' (numpy "
                                 "for such filters) or engine='numpy'")
    return "numpy"


def _live(arr: np.ndarray) -> np.ndarray:
    """A constraint's live array itself (``update()`` writes it in place; the core reads it by pointer): it must
    already be float64 and C-contiguous, as the constraints store it (a converted copy would go stale)."""
    if arr.dtype != np.float64 or not arr.flags.c_contiguous:  # pragma: no cover (the constraints store them so)
        raise ConfigurationError("a moving row's array is not float64 C-contiguous: the core cannot read it live")
    return arr


def _bodies(constraints) -> list:
    """The distinct body-sphere sets of the whole-arm rows, in the order of first use."""
    out: list = []
    for con in constraints:
        if _BODY_ROWS and isinstance(con, _BODY_ROWS) and not any(con.body is b for b in out):
            out.append(con.body)
    return out


def _obstacle(obs) -> tuple:
    """One obstacle of an ArmClearance as the core reads it: its live geometry and motion arrays (by pointer)."""
    if isinstance(obs, Sphere):
        return ("in" if obs.keep == "in" else "out", _live(obs.center), _live(obs.velocity), _live(obs.acceleration),
                np.ascontiguousarray(obs.radius, dtype=float))
    if isinstance(obs, BoxObstacle):
        return ("box", _live(obs.lower), _live(obs.upper), _live(obs.velocity), _live(obs.acceleration))
    return ("linear", np.ascontiguousarray(obs.S, dtype=float), _live(obs.d), _live(obs.d_velocity),
            _live(obs.d_acceleration))


def _block(con, bodies: list | None = None) -> tuple:
    if _BODY_ROWS and isinstance(con, _BODY_ROWS):
        body = next(i for i, b in enumerate(bodies) if b is con.body)
        if SelfClearance is not None and isinstance(con, SelfClearance):
            return ("self", body, float(con.margin), np.ascontiguousarray(con.pairs, np.int64))
        return ("arm", body, float(con.margin), [_obstacle(obs) for obs in con.obstacles])
    if isinstance(con, (CartesianBox, HalfSpace)):
        return ("linear", np.ascontiguousarray(con.S, dtype=float), _live(con.d), _live(con.d_velocity),
                _live(con.d_acceleration))
    if isinstance(con, Sphere):
        return ("sphere", _live(con.center), np.ascontiguousarray(con.radius, dtype=float), float(con._sign),
                np.ascontiguousarray(con.center_zone, dtype=float), _live(con.velocity), _live(con.acceleration))
    if isinstance(con, (JointPositionLimits, JointVelocityLimits)):
        return ("joint", np.ascontiguousarray(con._gather, np.int64), np.ascontiguousarray(con._col, np.int64),
                np.ascontiguousarray(con._sign, float), np.ascontiguousarray(con._offset, float),
                isinstance(con, JointVelocityLimits))
    if isinstance(con, OrientationCone):
        return ("cone", np.asarray(con._axis, dtype=float), np.asarray(con._reference, dtype=float),
                np.asarray(con._across, dtype=float), float(con.max_angle), float(con.axis_zone),
                bool(con.through_axis))
    raise ConfigurationError(f"the compiled core has no rows for {type(con).__name__}")  # resolve() checked


def _robot(system, bodies: list) -> tuple | None:
    """What the core needs to compute a manipulator's kinematics: its model (by Pinocchio's own serialization:
    the core has its own copy and Data), the controlled frame, and the body spheres' frames, offsets, radii."""
    if not is_manipulator(system):
        return None
    spheres = [(np.ascontiguousarray(b.frame_ids, np.int64), np.ascontiguousarray(b.offsets, float),
                np.ascontiguousarray(b.radii, float)) for b in bodies]
    return (system.model.saveToString(), int(system.frame_id), spheres)


def _law_params(law, dt: float | None) -> dict:
    p = {"kind": law.name, "dt": 0.0, "recovery": True, "n": 10, "g": 0.5, "gamma_min": -200.0, "k0": 0.0,
         "k1": 0.0, "alpha": 0.0, "p1": 1.0}
    if isinstance(law, InvarianceLaw):
        p.update(kind="conventional", dt=0.0 if dt is None else float(dt), recovery=law.recovery)
    elif isinstance(law, ChatteringReduction):
        p.update(kind="reduced-paper" if law.variant == "paper" else "reduced", dt=law.dt, n=law.n, g=law.g,
                 gamma_min=law.gamma_min)
    elif isinstance(law, DiscreteInvarianceLaw):
        p.update(kind="discrete", dt=law.dt, gamma_min=law.gamma_min)
    elif isinstance(law, ExponentialCBF):
        p.update(kind="cbf", k0=law.k0, k1=law.k1, alpha=law.alpha, p1=law.p1)
    elif isinstance(law, DiscreteCBF):
        T, g1, g2 = law.dt, law.gamma1, law.gamma2
        p.update(kind="cbf", k0=g1 * g2 / (T * T), k1=(g1 + g2) / T, alpha=g1 / T, p1=max(g1, g2) / T)
    return p


def bind_qp(filt, core=None) -> None:
    """Give the compiled core the arrays of the filter's QP backend (``_BoundQP.core_arrays``), so that it builds
    each step's QP and checks its solution (``qp.hpp``); again after the backend rebuilt them (a compacted QP
    that outgrew its block). Nothing for other backends, equality mode, or arrays the core has.

    Parameters
    ----------
    filt : safetyfilter.SafetyFilter
    core : safetyfilter._core.Filter, optional
        The filter's core (default ``filt._core``).
    """
    core = filt._core if core is None else core
    bound = filt._solver
    if core is None or type(bound) is not _BoundQP or filt._qp_rows == bound.rows:
        return
    layout = bound.core_arrays()
    if layout is None:
        return
    core.set_qp(*layout)
    filt._qp_rows = bound.rows


def build(filt, check_tol: float):
    """The compiled core of a filter, writing into the filter's own workspace (its result block, rows, law flags).

    Parameters
    ----------
    filt : safetyfilter.SafetyFilter
        A filter whose parts :func:`resolve` accepted.
    check_tol : float
        The tolerance of the filter's check of the command.

    Returns
    -------
    safetyfilter._core.Filter
    """
    work, rows, law_out = filt._work, filt._rows, filt._kernel.out
    ws = {"u_nom": work.u_nom, "u": work.u, "h": work.h, "hdot": work.hdot, "phi": work.phi, "z_nom": work.z_nom,
          "zhat": work.zhat, "z_law": work.z_law, "slack": work.slack, "active": work.active,
          "binding": work.binding, "violated": law_out.violated, "A": rows.A, "b": rows.b, "bound": law_out.bound,
          "G": rows.G, "c": rows.c, "task_rows": filt.constraints.task_size,
          "identity_jacobian": bool(rows.identity_jacobian), "nq": int(getattr(filt.system, "nq", 0))}
    bodies = _bodies(filt.constraints)
    blocks = [_block(con, bodies) for con in filt.constraints]
    nq, nv = ws["nq"], filt.input_dim
    for con, block in zip(filt.constraints, blocks, strict=True):
        if block[0] == "joint" and ((block[1].max() >= (nv if block[5] else nq)) or block[2].max() >= nv):
            raise ConfigurationError(f"{con.name}: joint indices {block[1].tolist()} out of range for a system with "
                                     f"nq = {nq}, nv = {nv}")
    dt = filt.dt
    external = type(filt.backend) is not AnalyticBackend
    lo, hi = filt.input_bounds
    lo = np.full(nv, -np.inf) if lo is None else np.broadcast_to(np.asarray(lo, float), (nv,)).copy()
    hi = np.full(nv, np.inf) if hi is None else np.broadcast_to(np.asarray(hi, float), (nv,)).copy()
    rcond = float(filt.backend.rcond) if not external else 1e-10
    core = _core.Filter(blocks, _law_params(filt.law, dt), np.ascontiguousarray(filt.constraints.gamma, float),
                        np.ascontiguousarray(filt.constraints.relative_degree, np.int64),
                        np.ascontiguousarray(filt._kernel._tol, float), rcond,
                        0.0 if dt is None else float(dt), float(check_tol), ws, external, lo, hi,
                        _robot(filt.system, bodies))
    filt._qp_rows = None
    bind_qp(filt, core)
    pred = filt._pred
    if pred is not None:  # the discrete law's exact prediction, in the core (prediction.hpp)
        core.set_prediction_window(np.ascontiguousarray(pred.idx, np.int64), np.ascontiguousarray(pred._a, float),
                                   float(pred.T), float(WINDOW))
        predicted = {id(con) for con in prediction_constraints(filt.constraints, filt.system)}
        cons = [(k, con) for k, con in enumerate(filt.constraints) if id(con) in predicted]
        blocks = np.asarray([k for k, _ in cons], np.int64)
        starts = np.asarray([filt.constraints.rows_of(con).start for _, con in cons], np.int64)
        idx = np.ascontiguousarray(pred.idx, np.int64)
        if type(filt.system) is CartesianSystem:
            core.set_prediction(float(pred.T), idx, blocks, starts, pred.A, pred.b, pred.hdot)
        elif is_manipulator(filt.system):  # (its kinematics in the core: their own prediction Data)
            sizes = np.asarray([con.size for _, con in cons], np.int64)
            task = np.asarray([con.space == "task" for _, con in cons], np.int64)
            core.set_manipulator_prediction(float(pred.T), idx, blocks, starts, sizes, task, pred.A, pred.b,
                                            pred.hdot)
    return core
