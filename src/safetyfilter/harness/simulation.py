"""Running a scenario: nominal control, safety filter, explicit Euler, tracking robot, recorded in arrays.

One control step ``k`` (time ``t_k = k T_A``), in this order:

1. the nominal controller computes ``u_nom`` at the desired state ``x_k`` under the human wrench ``w_k``;
2. the safety filter returns ``u`` (timed with ``perf_counter_ns`` around ``SafetyFilter.step`` only);
   with ``input_bounds`` the applied command is ``u`` clipped to them (actuator limits);
3. everything of step ``k`` is recorded: ``x_k``, the actual robot's ``y_k``, the rows on both, the law's
   decisions and the realized pseudo input ``z = A u + b``;
4. explicit Euler: ``x_{k+1} = x_k + T_A f(x_k, u)`` (``system.step(x, u, out=x)``, in place);
5. the robot advances towards ``x_{k+1}`` under ``w_k`` (``plant.step``).

Before step 1, the scenario's ``motions`` move its geometry to time ``t_k`` (``motion.apply(t_k)``; the first, at
``t = 0``, also before the run's warm-up step).

Step 5 feeds nothing back into steps 1-4: when no row needs the actual state during the run (the rows on it are
evaluated after the run, or the plant is exact), the library's plants
(:class:`~safetyfilter.harness.PDDoubleIntegrator`, :class:`~safetyfilter.harness.ComputedTorquePlant`,
:class:`~safetyfilter.harness.PerfectTracking`) take their steps after the loop, along the recorded desired
trajectory, commands and wrenches: the same steps on the same values (the trajectory is the same to the bit),
without the per-step calls. A plant whose class overrides ``step``, or that has its own ``step`` assigned on the
instance, is stepped in the loop, by that ``step``; likewise a system's own ``step``.
Step 4 does not check the state again (the filter has just checked it; with ``noise``, where the filter checks
the measured state, it does).

A perturbed scenario (:mod:`safetyfilter.harness.perturbations`) changes two signals of this loop: with ``noise`` the
nominal (1) and the filter (2) get the desired state plus noise, and with ``delay`` steps 4 and 5 use the
command of step ``k - delay`` (zero before the first arrives); everything else is the same code.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validation import strict_keywords
from ..backends import Backend, Status
from ..backends import backend as make_backend
from ..backends.registry import ANALYTIC_OPTIONS, QP_OPTIONS
from ..constraints import ConstraintSet
from ..constraints.batch import h_along, h_along_joint_states, joint_rows_along
from ..errors import ConfigurationError
from ..fields import INPUT_FIELDS, ROW_FIELDS, ROW_FLAGS, STEP_FIELDS
from ..filter import SafetyFilter, check_dt
from ..laws import LAW_NAMES, LAW_OPTIONS, Law, make_law
from ..systems import CartesianSystem
from .plants.base import Plant, state_fields
from .scenarios.base import Scenario

STATUS_LEGEND = tuple(str(s) for s in Status)
"""Every status name, in :class:`~safetyfilter.Status` order (``Trajectory.status_legend``)."""
STATUS_DTYPE = "<U15"
"""The dtype of ``Trajectory.status``: the status names as strings (``Status`` is a ``str`` enum, so
``traj.status == sf.Status.RELAXED`` compares element-wise)."""


@dataclass(eq=False)
class Trajectory:
    """One recorded run: arrays over the ``steps`` control steps (row ``k`` is time ``t[k] = k dt``).

    Made by :func:`~safetyfilter.harness.simulate`; ``N`` is the number of steps, ``m`` of constraint rows,
    ``nu`` of inputs. Compare ``status`` with :class:`~safetyfilter.Status` members or their names:
    ``(traj.status == sf.Status.RELAXED).sum()``.

    Parameters
    ----------
    t : numpy.ndarray
        (N,) times ``k dt`` (s).
    dt : float
        The control period ``T_A`` (s).
    desired : dict
        The desired (filtered) state, field name -> array (N, ...): for the Cartesian system ``position``
        (N, 3), ``quaternion`` (N, 4), ``twist`` (N, 6) and its views ``velocity``, ``angular_velocity``; for
        a manipulator ``q``, ``v``.
    actual : dict
        The tracking robot's state, keyed as ``desired`` (the very same dict for a perfectly tracking plant).
    u_nom : numpy.ndarray
        (N, nu) the nominal command.
    u : numpy.ndarray
        (N, nu) the filter's command, clipped to the scenario's input bounds if it has them.
    h : numpy.ndarray
        (N, m) the rows' values, in the order of ``labels`` (with noise: on the true desired state).
    hdot : numpy.ndarray
        (N, m) their time derivatives.
    phi : numpy.ndarray
        (N, m) the law's ``phi``.
    active : numpy.ndarray
        (N, m) bool: the row is active.
    binding : numpy.ndarray
        (N, m) bool: the law's correction binds (``z_law != z_nom``).
    z_nom : numpy.ndarray
        (N, m) the nominal pseudo input ``A u_nom + b``.
    zhat : numpy.ndarray
        (N, m) the bound (``inf`` on inactive rows).
    z_law : numpy.ndarray
        (N, m) the law's target.
    z : numpy.ndarray
        (N, m) the pseudo input ``A u + b`` the applied command realizes (``A u_applied + b`` in a delayed
        run).
    b : numpy.ndarray
        (N, m) its drift and curvature part.
    slack : numpy.ndarray
        (N, m) the backend's slack per row (zero where none was needed).
    h_actual : numpy.ndarray
        (N, m) the rows evaluated on the actual state.
    status : numpy.ndarray
        (N,) the status of every step, as strings (dtype ``"<U15"``).
    status_legend : tuple
        Every status name, in :class:`~safetyfilter.Status` order, then any a backend added.
    step_ns : numpy.ndarray
        (N,) int64 wall time of ``SafetyFilter.step`` (ns).
    saturated : numpy.ndarray
        (N,) bool: the plant's actuators saturated in the plant step that led to row ``k``'s actual state.
    wrench : numpy.ndarray
        (N, 6) the human wrench ``[force; torque]``.
    labels : tuple
        The rows' labels (e.g. ``"box.x_max"``, ``"cone.angle"``).
    gamma : numpy.ndarray
        (m,) the rows' ``gamma``.
    relative_degree : numpy.ndarray
        (m,) the rows' relative degree.
    constraints : safetyfilter.ConstraintSet or None
        The rows themselves.
    meta : dict
        Scenario, law, backend, nominal, plant and their parameters, for report headers; ``engine``, the engine
        that ran the filter's steps (``"compiled"`` or ``"numpy"``, the filter's ``engine``);
        ``not_applied`` lists
        the scenario defaults the law or backend does not take; ``perturbation`` in a perturbed run.
    torque_ratio : numpy.ndarray or None
        (N,) the plant's largest actuator load ``max_i |tau_cmd_i| / tau_max_i`` (above 1: saturated) in the
        same plant step as ``saturated``; NaN for plants without a ``max_torque_ratio``.
    u_applied : numpy.ndarray or None
        (N, nu) the command that reached the integrator and the robot (``u`` delayed by
        ``meta["perturbation"]``; the very array ``u`` without delay).
    h_seen : numpy.ndarray or None
        (N, m) with measurement noise, the rows the filter evaluated on the state it measured; ``None``
        without noise.
    input_groups : tuple of str or None
        (nu,) the group of each input, a key of :data:`~safetyfilter.systems.base.INPUT_GROUPS` (``lin`` and ``rot``
        for the Cartesian system's linear and angular accelerations, ``joint`` for a revolute joint's), from
        the system's ``input_groups``; ``None`` when the system has none (every input is then ``other``).
        :func:`~safetyfilter.harness.metrics.command_by_group` measures the command per group with it.
    """

    t: np.ndarray
    dt: float
    desired: dict[str, np.ndarray]
    actual: dict[str, np.ndarray]
    u_nom: np.ndarray
    u: np.ndarray
    h: np.ndarray
    hdot: np.ndarray
    phi: np.ndarray
    active: np.ndarray
    binding: np.ndarray
    z_nom: np.ndarray
    zhat: np.ndarray
    z_law: np.ndarray
    z: np.ndarray
    b: np.ndarray
    slack: np.ndarray
    h_actual: np.ndarray
    status: np.ndarray
    status_legend: tuple[str, ...]
    step_ns: np.ndarray
    saturated: np.ndarray
    wrench: np.ndarray
    labels: tuple[str, ...]
    gamma: np.ndarray
    relative_degree: np.ndarray
    constraints: ConstraintSet | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    torque_ratio: np.ndarray | None = None
    u_applied: np.ndarray | None = None
    h_seen: np.ndarray | None = None
    input_groups: tuple[str, ...] | None = None

    @property
    def steps(self) -> int:
        """Number of recorded control steps, ``len(t)``."""
        return self.t.shape[0]

    @property
    def duration(self) -> float:
        """Simulated time, ``steps * dt``."""
        return self.steps * self.dt

    def row(self, label: str) -> int:
        """Index of the row ``label`` (e.g. ``"box.x_max"``, ``"cone.angle"``).

        Parameters
        ----------
        label
            A row's label, one of ``labels``.

        Returns
        -------
        int
            Its column in the (N, m) row arrays.

        Raises
        ------
        KeyError
            For a label not in ``labels``, listing them.
        """
        try:
            return self.labels.index(label)
        except ValueError:
            raise KeyError(f"no row {label!r}; rows: {list(self.labels)}") from None

    def status_names(self) -> np.ndarray:
        """The status of every step as strings (an object array, a copy of ``status``).

        Returns
        -------
        numpy.ndarray
            (N,) object array of the status names.
        """
        return self.status.astype(object)

    def status_counts(self) -> dict[str, int]:
        """How many steps had each status (statuses that never occurred are left out), in legend order.

        Returns
        -------
        dict
            Status name -> number of steps, in ``status_legend`` order (then any other name, sorted).
        """
        names, counts = np.unique(self.status, return_counts=True)
        found = dict(zip(names.tolist(), counts.tolist(), strict=True))
        order = [*self.status_legend, *sorted(set(found) - set(self.status_legend))]
        return {name: int(found[name]) for name in order if name in found}


def _with_views(fields: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    if "twist" in fields and fields["twist"].shape[1:] == (6,):
        fields.setdefault("velocity", fields["twist"][:, :3])
        fields.setdefault("angular_velocity", fields["twist"][:, 3:])
    return fields


def _resolve_law(law, scenario: Scenario, law_params: Mapping | None, skipped: list[str]) -> Law:
    if isinstance(law, str):
        if law not in LAW_NAMES:
            raise ConfigurationError(f"unknown law {law!r}; choose one of {', '.join(LAW_NAMES)}")
        takes = LAW_OPTIONS[law]
        # the scenario's law_params are defaults for any law: only those this law takes; the caller's are strict
        params = {k: v for k, v in scenario.law_params.items() if k in takes}
        skipped += [f"law_params.{k}" for k in scenario.law_params if k not in takes]
        return make_law(law, dt=scenario.dt, **{**params, **dict(law_params or {})})
    if not isinstance(law, Law):
        raise TypeError(f"law must be a name ({', '.join(LAW_NAMES)}) or a Law, got {type(law).__name__}")
    if law_params:
        raise ConfigurationError("law_params apply to a law given by name; set them on the Law object instead")
    skipped += [f"law_params.{k}" for k in scenario.law_params]
    check_dt(law, scenario.dt, f"the T_A of scenario {scenario.name!r}")
    return law


def _resolve_backend(backend, scenario: Scenario, options: Mapping | None, skipped: list[str]) -> Backend:
    defaults = dict(scenario.backend_options)
    if scenario.input_bounds is not None:
        defaults.update(u_min=scenario.input_bounds[0], u_max=scenario.input_bounds[1])
    if isinstance(backend, str):
        # the scenario's options are defaults for any backend: only those this one takes; the caller's are strict
        takes = ANALYTIC_OPTIONS if backend == "analytic" else QP_OPTIONS
        skipped += [f"backend_options.{k}" for k in defaults if k not in takes]
        opts = {k: v for k, v in defaults.items() if k in takes}
        return make_backend(backend, **{**opts, **dict(options or {})})
    if not isinstance(backend, Backend):
        raise TypeError(f"backend must be a name (e.g. 'analytic') or a Backend, got {type(backend).__name__}")
    if options:
        raise ConfigurationError("backend_options apply to a backend given by name")
    skipped += [f"backend_options.{k}" for k in defaults]
    return backend


def _wrench_array(wrench, times: np.ndarray) -> np.ndarray:
    n = times.shape[0]
    if isinstance(wrench, np.ndarray):
        W = np.asarray(wrench, dtype=float)
        if W.shape != (n, 6):
            raise ValueError(f"a wrench array must have shape (steps, 6) = ({n}, 6), got {W.shape}")
    elif hasattr(wrench, "sample"):
        W = np.asarray(wrench.sample(times), dtype=float)
    elif callable(wrench):
        W = np.array([np.asarray(wrench(t), dtype=float).reshape(6) for t in times.tolist()]).reshape(n, 6)
    else:
        raise TypeError(f"wrench must be a profile, a callable wrench(t) or an array, got {type(wrench).__name__}")
    if W.shape != (n, 6) or not np.isfinite(W).all():
        raise ValueError(f"the wrench must be finite with shape ({n}, 6), got {W.shape}")
    return np.ascontiguousarray(W)


class _Recorder:
    """The per-step record: one ``np.concatenate`` writes every recorded array of a step into a row of one
    float buffer (bools included); :meth:`columns` splits it by name afterwards.

    ``fixed`` are arrays that live as long as the filter (its reused result, our buffers), each named, or a
    block of several named columns: ``name -> (array, {column: slice of the array})`` (the filter result's
    float and bool blocks: two copies per step instead of one per field); the states' arrays are looked up
    again each step only if the system or the plant replaces them (``refresh``).
    """

    def __init__(self, steps: int, fixed: dict, desired: dict, actual: dict | None):
        self.slices: dict[str, slice] = {}
        width = 0
        arrays = []
        for name, entry in fixed.items():
            arr, parts = entry if isinstance(entry, tuple) else (entry, None)
            for col, sl in (parts or {name: slice(0, arr.size)}).items():
                self.slices[col] = slice(width + sl.start, width + sl.stop)
            arrays.append(arr)
            width += arr.size
        for prefix, fields in (("desired", desired), ("actual", actual or {})):
            for k, arr in fields.items():
                self.slices[f"{prefix}.{k}"] = slice(width, width + arr.size)
                width += arr.size
        self.fixed = tuple(arrays)
        self.buffer = np.zeros((steps, width))
        self.rows = list(self.buffer)
        self.desired_shapes = {k: a.shape for k, a in desired.items()}
        self.actual_shapes = None if actual is None else {k: a.shape for k, a in actual.items()}

    def sources(self, desired_state, actual_state) -> tuple:
        out = self.fixed + tuple(state_fields(desired_state).values())
        return out if self.actual_shapes is None else out + tuple(state_fields(actual_state).values())

    def columns(self) -> dict[str, np.ndarray]:
        return {name: self.buffer[:, sl] for name, sl in self.slices.items()}

    def states(self, col: dict, prefix: str) -> dict[str, np.ndarray]:
        shapes = self.desired_shapes if prefix == "desired" else self.actual_shapes
        return _with_views({k: col[f"{prefix}.{k}"].reshape((-1, *shape)) for k, shape in shapes.items()})


def _result_blocks(res) -> dict:
    """The filter result's float block (``INPUT_FIELDS``, then ``ROW_FIELDS``) and bool block (``ROW_FLAGS``)
    as recorder entries: ``name -> (array, {field: slice})`` (views of its one buffer, which ``step(out=res)``
    rewrites in place every step)."""
    floats = res._buf[: 8 * res._sl[-1].stop].view(np.float64)
    flags = res._buf[8 * res._sl[-1].stop:].view(np.bool_)
    n_float = len(INPUT_FIELDS) + len(ROW_FIELDS)
    names = (*INPUT_FIELDS, *ROW_FIELDS)
    # (the result's own u_nom and u are recorded under other names: the run records its nominal and applied ones)
    float_parts = {(f"result.{k}" if k in INPUT_FIELDS else k): res._sl[i] for i, k in enumerate(names)}
    flag_parts = {k: res._sl[n_float + i] for i, k in enumerate(ROW_FLAGS)}
    for name in STEP_FIELDS:  # the layout the blocks assume: every field of the result a view of its block
        arr = getattr(res, name)
        block, parts = (flags, flag_parts) if name in ROW_FLAGS else (floats, float_parts)
        sl = parts[f"result.{name}" if name in INPUT_FIELDS else name]
        if not (np.shares_memory(arr, block) and arr.size == sl.stop - sl.start):
            raise RuntimeError(f"the filter result's {name} is not where the record expects it")
    return {"result.floats": (floats, float_parts), "result.flags": (flags, flag_parts)}


def _tracker(plant: Plant):
    """The plant's ``_track`` (its steps along a whole desired trajectory, after the run), or ``None`` if it has
    none or its ``step`` is not the one ``_track`` replays (its class overrides it, or the instance has its own,
    e.g. a wrapper assigned to ``plant.step``)."""
    track = getattr(type(plant), "_track", None)
    if track is None or getattr(track, "step", None) is not getattr(plant.step, "__func__", None):
        return None
    return plant._track


def _advancer(system):
    """The system's ``_advance(state, u, T, out)`` (its ``step`` after the checks) and its step ``T``, or
    ``None`` if it has none or its ``step`` is not the library's (its class overrides it, or the instance has its
    own, e.g. a wrapper assigned to ``system.step``)."""
    module = sys.modules.get("safetyfilter.systems.manipulator")  # (loaded with Pinocchio: no import here)
    for base in (CartesianSystem, getattr(module, "Manipulator", None)):
        if base is not None and isinstance(system, base) and getattr(system.step, "__func__", None) is base.step:
            return system._advance, system._step_size(None)
    return None


def _status_array(statuses: list) -> tuple[np.ndarray, tuple[str, ...]]:
    """Statuses as a string array and the legend: :data:`STATUS_LEGEND`, then any status a backend adds."""
    legend = list(STATUS_LEGEND)
    names = {st: str(st) for st in set(statuses)}
    legend += sorted(set(names.values()) - set(legend))
    return np.array([names[st] for st in statuses], dtype=STATUS_DTYPE), tuple(legend)


@strict_keywords
def simulate(scenario: Scenario | str, law: str | Law = "reduced", backend: str | Backend = "analytic", *,
             law_params: Mapping | None = None, backend_options: Mapping | None = None,
             plant: Plant | None = None, duration: float | None = None, engine: str = "auto") -> Trajectory:
    """Run ``scenario`` (an object or a registered name) with a law and a backend (names or objects).

    ``law_params`` override the scenario's for a law given by name; ``backend_options`` go to a backend
    given by name (with the scenario's ``input_bounds`` as ``u_min``, ``u_max``). The scenario's own
    ``law_params``, ``backend_options`` and ``input_bounds`` are defaults: each goes only to a law or backend
    that takes it, and ``meta["not_applied"]`` lists those that did not (e.g. ``backend_options.u_min`` for
    ``analytic``, which has no bounds: the applied command is still clipped to them); the caller's
    ``law_params`` and ``backend_options`` are strict (an option the law or backend does not take is a
    ConfigurationError). ``plant`` replaces the
    scenario's tracking robot, ``duration`` its length. A law whose ``dt`` differs from the scenario's
    ``T_A`` is refused: the laws look one Euler step of exactly that length ahead. The filter gets the
    scenario's ``check_braking`` (a row whose ``gamma`` the backend's input bounds cannot deliver is refused
    unless the scenario opts out). ``engine`` goes to the filter (:class:`~safetyfilter.SafetyFilter`'s
    ``engine``) and ``meta["engine"]`` records the engine that ran its steps (``"compiled"`` or ``"numpy"``).
    The library's plants take their steps after the loop when no row needs the actual state during it (the
    trajectory is the same to the bit; a plant whose class overrides ``step`` is stepped in the loop): see the
    module ``safetyfilter.harness.simulation``.

    Parameters
    ----------
    scenario
        A :class:`~safetyfilter.harness.scenarios.Scenario`, or a registered name
        (:func:`safetyfilter.harness.scenarios.names`).
    law
        A law name (``safetyfilter.laws.LAW_NAMES``) or a :class:`~safetyfilter.laws.Law` whose ``dt`` is the
        scenario's ``T_A``.
    backend
        A backend name (e.g. ``"analytic"``, ``"qp:daqp"``) or a :class:`~safetyfilter.backends.Backend`.
    law_params
        Options of a law given by name, over the scenario's (strict: each must be one the law takes).
    backend_options
        Options of a backend given by name, over the scenario's (strict).
    plant
        The tracking robot, instead of the scenario's.
    duration
        Simulated seconds, instead of the scenario's.
    engine
        ``"auto"`` (default), ``"compiled"`` or ``"numpy"``: the filter's engine (``safetyfilter.engine``).

    Returns
    -------
    safetyfilter.harness.Trajectory
        The recorded run; ``meta["not_applied"]`` lists the scenario defaults that were not applied,
        ``meta["engine"]`` the engine that ran the filter (``"compiled"`` or ``"numpy"``).

    Raises
    ------
    TypeError
        For a ``scenario``, ``law`` or ``backend`` that is neither a name nor an object of its kind.
    ImportError
        For a registered scenario whose optional dependencies are not installed (e.g. ``panda-box``).
    ConfigurationError
        For an unknown law or backend name, an option the law or backend does not take, ``law_params`` or
        ``backend_options`` with an object instead of a name, a law whose ``dt`` is not the scenario's, or rows
        the backend's input bounds cannot brake (``check_braking``), an ``engine`` not among ``"auto"``,
        ``"compiled"``, ``"numpy"``, or ``"compiled"`` for a filter with a part the compiled core does not run.
    ValueError
        For an unknown scenario name, a wrench of the wrong shape or not finite, or an invalid initial state.
    """
    if isinstance(scenario, str):
        from . import scenarios

        scenario = scenarios.get(scenario)
    if not isinstance(scenario, Scenario):
        raise TypeError(f"scenario must be a Scenario or a registered name, got {type(scenario).__name__}")
    if duration is not None:
        scenario = scenario.replace(duration=duration)
    skipped: list[str] = []
    law_obj = _resolve_law(law, scenario, law_params, skipped)
    backend_obj = _resolve_backend(backend, scenario, backend_options, skipped)
    plant = scenario.plant if plant is None else plant
    filt = SafetyFilter(scenario.constraints, law=law_obj, backend=backend_obj, system=scenario.system,
                        check_braking=scenario.check_braking, engine=engine)
    traj = _run(scenario, filt, plant)
    # the scenario's defaults this law or backend does not take (u_min/u_max: the input bounds, which the run
    # still applies by clipping the command)
    traj.meta["not_applied"] = sorted(set(skipped))
    return traj


def _run(scenario: Scenario, filt: SafetyFilter, plant: Plant) -> Trajectory:
    system, cons, nominal = scenario.system, scenario.constraints, scenario.nominal
    n, dt = scenario.steps, scenario.dt
    times = np.arange(n) * dt
    W = _wrench_array(scenario.wrench, times)
    x = scenario.initial_state.copy()
    system.validate_state(x)
    nominal.reset(times)
    plant.reset(x)
    exact = bool(getattr(plant, "exact", False))
    m, nu = cons.size, filt.input_dim
    motions = scenario.motions
    for motion in motions:  # the geometry at t = 0, whatever a previous run left (reruns are identical)
        motion.apply(0.0)
    res = filt.new_result()  # filled in place every step (step(..., out=res)): the recorder reads its arrays
    filt.step(x, np.zeros(nu), out=res)  # a first step, discarded, warms up
    pert = scenario.perturbation
    delay = 0 if pert is None else pert.delay
    noisy = pert is not None and pert.noise > 0
    if noisy:
        from .perturbations import NoisyMeasurement

        measurement = NoisyMeasurement(x, n, pert.noise, pert.noise_seed)
        measure = measurement.measure
        # the rows on the true desired state, beside the filter's (on the measured one): after the run where
        # the library evaluates them along a trajectory, else step by step
        rows_true = None if _along(system, cons, motions) else cons.allocate(filt.input_dim, system.identity_jacobian)
    # the rows the backend enforced this step (the discrete law's prediction replaces some), for the realized
    # pseudo input z = A u + b
    A, b = filt._A, filt._b
    # rows on the actual state: after the run, vectorized, where the library knows how (Cartesian poses; a
    # manipulator's frame poses and joint limits)
    batch = not exact and _along(system, cons, motions)
    rows_actual = None if exact or batch else cons.allocate(nu, system.identity_jacobian)
    # no row needs the actual state during the run: the plant steps after it, along the recorded desired
    # trajectory (the same steps on the same values; plants that know how do it without the per-step calls)
    track = _tracker(plant) if rows_actual is None else None
    # the system's step without its checks, on the state the filter has just checked (not on a noisy run: the
    # filter checks the measured state there)
    advance = None if noisy else _advancer(system)
    bounds = scenario.input_bounds
    u_apply, z_real, u_nom = np.zeros(nu), np.zeros(m), np.zeros(nu)
    u = u_apply if bounds is not None else res.u
    # with a delay, u_cmd (what the integrator and the robot get) is read from a ring of the last commands
    u_cmd = np.zeros(nu) if delay else u
    ring = list(np.zeros((delay, nu)))

    # the filter's fields (fields.STEP_FIELDS, two blocks of its result), the applied command and the realized
    # pseudo input
    fixed = _result_blocks(res)
    fixed.update(u_nom=u_nom, u=u, z=z_real, b=b)
    if rows_actual is not None:
        fixed["h_actual"] = rows_actual.h
    if delay:
        fixed["u_applied"] = u_cmd
    if noisy and rows_true is not None:
        fixed["h_true"] = rows_true.h
    desired, actual = state_fields(x), state_fields(plant.state)
    in_loop = track is None and not exact  # the actual state recorded step by step
    rec = _Recorder(n, fixed, desired, actual if in_loop else None)
    sources, refresh = rec.sources(x, plant.state), False
    record_rows, wrench_rows, tlist = rec.rows, list(W), times.tolist()
    step_ns, statuses, saturated, ratios = [], [], [], []
    has_ratio = hasattr(plant, "max_torque_ratio")

    fstep, sstep, pstep, command = filt.step, system.step, plant.step, nominal.command
    step_plant = track is None
    concatenate, clock = np.concatenate, time.perf_counter_ns
    kinematics, evaluate = system.kinematics, cons.evaluate
    lo, hi = bounds if bounds is not None else (None, None)
    if advance is not None:
        advance, T = advance
    for k in range(n):
        w = wrench_rows[k]
        for motion in motions:
            motion.apply(tlist[k])
        seen = measure(k, x) if noisy else x
        command(tlist[k], seen, w, u_nom)
        t0 = clock()
        fstep(seen, u_nom, res)  # out positionally: a keyword costs the strict-keyword check every step
        t1 = clock()
        if lo is not None:  # two ufuncs: np.clip's wrapper costs more than both on short arrays
            np.minimum(res.u, hi, out=u_apply)
            np.maximum(u_apply, lo, out=u_apply)
        if delay:  # u_cmd = the command of step k - delay (zero before), then this step's takes its slot
            slot = ring[k % delay]  # a preallocated row
            u_cmd[:] = slot
            slot[:] = u
        A.dot(u_cmd, out=z_real)
        z_real += b
        if rows_actual is not None:
            evaluate(kinematics(plant.state), rows_actual)
        if noisy and rows_true is not None:
            evaluate(kinematics(x), rows_true)
        if refresh:
            sources = rec.sources(x, plant.state)
        concatenate(sources, out=record_rows[k])
        step_ns.append(t1 - t0)
        statuses.append(res.status)
        if step_plant:
            saturated.append(plant.saturated)
            if has_ratio:
                ratios.append(plant.max_torque_ratio)
        x = sstep(x, u_cmd, out=x) if advance is None else advance(x, u_cmd, T, x)
        if step_plant:
            pstep(x, u_cmd, w)
        if k == 0:  # did the system and the plant write into the arrays found at the start?
            refresh = not (_in_place(x, desired) and (not in_loop or _in_place(plant.state, actual)))

    tracked = None
    if track is not None:
        system.validate_state(x)  # (the last desired state, which no filter step checked)
        tracked = _track_along(track, rec, x, W, delay)
        saturated, ratios = tracked[1], tracked[2]
    return _trajectory(scenario, filt, plant, rec, times, W, step_ns, statuses, saturated, exact, batch,
                       ratios if has_ratio and ratios is not None else None, delay, noisy,
                       None if tracked is None else tracked[0])


def _track_along(track, rec: _Recorder, x_end, W: np.ndarray, delay: int) -> tuple:
    """The plant's ``_track`` along the run: the desired state at the end of each step (the recorded ones from
    the second on, then ``x_end``), the applied commands and the wrenches."""
    col = rec.columns()
    ends = {k: np.concatenate([col[f"desired.{k}"][1:], arr.reshape(1, -1)]).reshape((-1, *arr.shape))
            for k, arr in state_fields(x_end).items()}
    accel = col["u_applied"] if delay else col["u"]
    actual, saturated, ratios = track(ends, accel, W)
    return _with_views(actual), saturated, ratios


def _along(system, cons: ConstraintSet, motions: tuple = ()) -> bool:
    """Whether the rows' ``h`` on recorded states can be evaluated after the run, along the whole trajectory
    (:mod:`safetyfilter.constraints.batch`): Cartesian poses among still geometry, or a manipulator's states with
    joint limits and body rows (moving geometry replayed state by state: :func:`_h_along`)."""
    return (isinstance(system, CartesianSystem) and not cons.joint and not motions) or (
        _is_manipulator(system) and joint_rows_along(cons))


def _h_along(system, cons: ConstraintSet, states: dict[str, np.ndarray], motions: tuple = (),
             times: np.ndarray | None = None) -> np.ndarray:
    """``h`` (N, m) along recorded states (a set :func:`_along` takes). With ``motions`` the geometry is moved to
    each step's time before its rows are evaluated (``motion.apply(t_k)``, as the run did: it ends where the run
    left it, at the last step's time)."""
    if isinstance(system, CartesianSystem):
        return h_along(cons, states["position"], states["quaternion"])

    def before_state(k: int) -> None:
        for motion in motions:
            motion.apply(times[k])

    return h_along_joint_states(cons, system, states["q"], states["v"], before_state if motions else None)


def _is_manipulator(system) -> bool:
    # (a Manipulator exists only once its module, which loads Pinocchio, is imported: no import here)
    module = sys.modules.get("safetyfilter.systems.manipulator")
    return module is not None and isinstance(system, module.Manipulator)


def _in_place(state, fields: dict[str, np.ndarray]) -> bool:
    """Whether ``state`` still holds the very arrays ``fields`` (then the record needs no new look-up)."""
    now = state_fields(state)
    return len(now) == len(fields) and all(now.get(name) is arr for name, arr in fields.items())


def _trajectory(scenario, filt, plant, rec: _Recorder, times, W, step_ns, statuses, saturated, exact: bool,
                batch: bool, ratios: list | None, delay: int = 0, noisy: bool = False,
                tracked: dict | None = None) -> Trajectory:
    col = rec.columns()
    des = rec.states(col, "desired")
    act = des if exact else (tracked if tracked is not None else rec.states(col, "actual"))
    status, legend = _status_array(statuses)
    cons, motions = scenario.constraints, scenario.motions
    h_seen = None
    if noisy:  # the metrics measure the true desired state; the filter's view stays as h_seen
        h_seen = col["h"]
        col["h"] = col["h_true"] if "h_true" in col else _h_along(scenario.system, cons, des, motions, times)
    if exact:
        h_actual = col["h"]
    elif batch:
        h_actual = _h_along(scenario.system, cons, act, motions, times)
    else:
        h_actual = col["h_actual"]
    meta = {**scenario.describe(), "description": scenario.description, **filt.law.describe(),
            **filt.backend.describe(), "nominal_params": scenario.nominal.describe(),
            "plant_params": plant.describe() if hasattr(plant, "describe") else {"plant": type(plant).__name__},
            "input_bounds": None if scenario.input_bounds is None else [b.tolist() for b in scenario.input_bounds],
            "steps": len(times), "engine": filt.engine}
    if scenario.perturbation is not None:
        meta["perturbation"] = scenario.perturbation.describe()
    records = {name: col[name] for name in (*INPUT_FIELDS, *ROW_FIELDS, "z", "b")}
    u_applied = col["u_applied"] if delay else records["u"]
    records.update({name: col[name] != 0 for name in ROW_FLAGS})
    return Trajectory(
        t=times, dt=scenario.dt, desired=des, actual=act, **records, h_actual=h_actual, status=status,
        status_legend=legend,
        step_ns=np.asarray(step_ns, dtype=np.int64), saturated=np.asarray(saturated, dtype=bool), wrench=W,
        labels=tuple(cons.labels), gamma=cons.gamma.copy(), relative_degree=cons.relative_degree.copy(),
        constraints=cons, meta=meta, u_applied=u_applied, h_seen=h_seen, input_groups=_input_groups(scenario.system),
        torque_ratio=np.full(len(times), np.nan) if ratios is None else np.asarray(ratios, dtype=float))


def _input_groups(system) -> tuple[str, ...] | None:
    groups = getattr(system, "input_groups", None)
    return None if groups is None else tuple(str(g) for g in groups)
