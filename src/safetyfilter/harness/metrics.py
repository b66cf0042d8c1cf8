"""Metrics of a run (docs/scenarios.md, Metrics). Each is a function of arrays, defined in its docstring;
:func:`~safetyfilter.harness.evaluate` applies them all to a :class:`~safetyfilter.harness.Trajectory`.
"""

from __future__ import annotations

import numpy as np

from .._validation import strict_keywords
from ..problem import VIOLATION_TOL
from ..systems.base import INPUT_GROUPS

METRIC_NAMES = ("switches", "tv_u", "hfc", "overshoot", "overshoot_actual", "violation_time", "intervention",
                "step_us_median", "step_us_p99", "step_us_max", "failures", "relaxed", "recovering", "unmet",
                "max_unmet")
"""The keys of :func:`~safetyfilter.harness.evaluate`, in report order."""

VIOLATION_TOLERANCE = VIOLATION_TOL
"""The default tolerance of the violation metrics, 1e-9 in each row's unit (m, rad, rad/s).

``h`` above it counts as a violation (round-off while sliding along a boundary is below it).
:func:`~safetyfilter.harness.evaluate` and the per-row and
per-group overshoots take each row's own tolerance from the run's constraints (:func:`row_tolerance`,
:attr:`safetyfilter.Constraint.violation_tol`), the one the filter's status ``recovering`` uses."""

WARMUP_STEPS = 100
"""Filter steps left out of the step-time statistics (caches, first allocations, solver set-up)."""

FAILURE_STATUSES = ("overconstrained", "inaccurate", "fallback", "failed", "error")
"""Statuses whose command does not meet every row the backend was asked to enforce."""

RELAXED_STATUSES = ("relaxed",)
"""Statuses :func:`relaxed` counts."""
RECOVERING_STATUSES = ("recovering",)
"""Statuses :func:`recovering` counts."""

UNMET_TOLERANCE = 1e-6
"""Relative tolerance of :func:`unmet`: an excess below ``1e-6 max(1, |zhat|)`` is round-off."""


def switches(binding) -> int:
    """Flips of the per-row "correction binds" flag (``z != z_nom``) between consecutive steps, summed over rows.

    ``binding`` (N, m) bool. A row that binds for one stretch contributes 2 (on, off); chattering many.

    Parameters
    ----------
    binding : array_like
        (N, m) or (N,) bool, per step and row.

    Returns
    -------
    int
    """
    b = np.asarray(binding, dtype=bool)
    if b.ndim == 1:
        b = b[:, None]
    return int(np.count_nonzero(b[1:] != b[:-1]))


def total_variation(u, duration: float) -> float:
    """``tv_u``: total variation of the command per second, ``sum_k |u_{k+1} - u_k|_1 / duration``.

    ``u`` (N, nu); ``duration`` the run's length (``N dt``). Units: those of ``u`` per second, summed over the
    inputs given: pass inputs of one unit (:func:`command_by_group` does, per group of inputs).

    Parameters
    ----------
    u : array_like
        (N, nu) or (N,) commands.
    duration : float
        The run's length in seconds, > 0.

    Returns
    -------
    float

    Raises
    ------
    ValueError
        ``duration <= 0``.
    """
    u = np.asarray(u, dtype=float)
    if u.ndim == 1:
        u = u[:, None]
    if duration <= 0:
        raise ValueError(f"duration must be > 0, got {duration!r}")
    return float(np.abs(np.diff(u, axis=0)).sum() / duration)


def hfc(u, dt: float) -> float:
    """High-frequency content of the command: ``sum_f f (2/N) |FFT(u - mean u)(f)|``, summed over inputs.

    One-sided spectrum of the ``N`` samples at spacing ``dt``, frequencies ``f_k = k / (N dt)``, ``k = 1 .. N//2``;
    ``(2/N) |U_k|`` is the amplitude of the component at ``f_k``. So a sinusoid of amplitude ``A`` at ``f``
    (an integer number of periods) scores ``A f``: fast oscillations weigh more than slow ones of the same size.
    After Pizarro Bejarano et al., CDC 2023. Units: those of ``u`` per second (inputs of one unit:
    :func:`command_by_group`).

    Parameters
    ----------
    u : array_like
        (N, nu) or (N,) commands.
    dt : float
        Sample spacing in seconds.

    Returns
    -------
    float
        0 for fewer than 2 samples.
    """
    u = np.asarray(u, dtype=float)
    if u.ndim == 1:
        u = u[:, None]
    n = u.shape[0]
    if n < 2:
        return 0.0
    spectrum = np.abs(np.fft.rfft(u - u.mean(axis=0), axis=0)) * (2.0 / n)
    f = np.fft.rfftfreq(n, d=dt)
    return float((f[:, None] * spectrum).sum())


def overshoot(h, tolerance=VIOLATION_TOLERANCE) -> float:
    """The deepest penetration: the largest ``h_i`` over the steps where it exceeds the row's ``tolerance``, or 0
    if no row is ever violated (every ``h_i <= tolerance_i``), in the row's unit (m for position rows, rad for
    the cone).

    Parameters
    ----------
    h : array_like
        Row values, any shape (N, m).
    tolerance : float or array_like
        ``h`` above it counts as a violation: a scalar, or one value per row (m,) (the last axis of ``h``);
        default 1e-9.

    Returns
    -------
    float
        0 for an empty ``h``.
    """
    h = np.asarray(h, dtype=float)
    if not h.size:
        return 0.0
    over = h > np.asarray(tolerance, dtype=float)
    return float(h[over].max()) if over.any() else 0.0


def violation_time(h, dt: float, tolerance=VIOLATION_TOLERANCE) -> float:
    """Seconds during which any row has ``h_i > tolerance_i`` (default 1e-9): steps counted times ``dt``.

    With the rows' own tolerances (:func:`~safetyfilter.harness.evaluate` passes :func:`row_tolerance`) and the
    library's backends, on a run without measurement noise (the filter saw this ``h``), these are the steps
    reported ``recovering``, and those of them reported ``relaxed``, ``inaccurate``, ``fallback`` or
    ``overconstrained`` instead (a failed step keeps its status).

    Parameters
    ----------
    h : array_like
        (N, m) or (N,) row values.
    dt : float
        The step in seconds.
    tolerance : float or array_like
        ``h`` above it counts as a violation: a scalar, or one value per row (m,).

    Returns
    -------
    float
    """
    h = np.asarray(h, dtype=float)
    if h.ndim == 1:
        h = h[:, None]
    return float(np.count_nonzero((h > np.asarray(tolerance, dtype=float)).any(axis=1)) * dt)


def row_tolerance(traj) -> np.ndarray:
    """Each row's violation tolerance in a run (m,), in the row's unit: its constraints' ``violation_tol``
    (``ConstraintSet.violation_tol``, what the filter flagged ``recovering`` with), or
    :data:`VIOLATION_TOLERANCE` on every row of a run without constraints.

    Parameters
    ----------
    traj : safetyfilter.harness.Trajectory
        A run.

    Returns
    -------
    numpy.ndarray
        (m,), in the order of ``traj.labels``.
    """
    cons = getattr(traj, "constraints", None)
    tol = getattr(cons, "violation_tol", None)
    if tol is None or np.shape(tol) != (len(traj.labels),):
        return np.full(len(traj.labels), VIOLATION_TOLERANCE)
    return np.asarray(tol, dtype=float)


def intervention(u, u_nom) -> float:
    """Mean over steps of ``|u - u_nom|_2``: how much the filter changed the command (0 if never), in the unit
    of ``u`` (inputs of one unit: :func:`command_by_group`).

    Parameters
    ----------
    u, u_nom : array_like
        (N, nu) or (N,) applied and nominal commands.

    Returns
    -------
    float
    """
    d = np.asarray(u, dtype=float) - np.asarray(u_nom, dtype=float)
    if d.ndim == 1:
        d = d[:, None]
    return float(np.sqrt((d * d).sum(axis=1)).mean())


def step_times(step_ns, warmup: int = WARMUP_STEPS) -> dict[str, float]:
    """Median, 99th percentile and maximum of the filter's step time, in microseconds.

    ``step_ns`` (N,) from ``perf_counter_ns`` around ``SafetyFilter.step``; the first ``warmup`` steps are left
    out (all are kept if the run is not longer than that).

    Parameters
    ----------
    step_ns : array_like
        (N,) step times in nanoseconds.
    warmup : int
        Steps left out at the start.

    Returns
    -------
    dict
        ``step_us_median``, ``step_us_p99``, ``step_us_max`` (all 0 when there is no step).
    """
    s = np.asarray(step_ns, dtype=float)
    if s.shape[0] > warmup:
        s = s[warmup:]
    if s.size == 0:
        return {"step_us_median": 0.0, "step_us_p99": 0.0, "step_us_max": 0.0}
    us = s * 1e-3
    return {"step_us_median": float(np.median(us)), "step_us_p99": float(np.percentile(us, 99)),
            "step_us_max": float(us.max())}


def _count(status, legend, names) -> int:
    status = np.asarray(status)
    if status.dtype.kind in "iu":  # integer codes into a legend
        if legend is None:
            raise ValueError("integer status codes need their legend")
        codes = [i for i, name in enumerate(legend) if name in names]
        return int(np.isin(status, codes).sum()) if codes else 0
    return int(np.isin(status.astype(str), [str(n) for n in names]).sum())


def failures(status, legend=None) -> int:
    """Steps whose status says the command does not meet every row it was asked to (:data:`FAILURE_STATUSES`:
    ``overconstrained`` analytic steps, ``inaccurate`` solver output, ``fallback`` after a solver failure).
    ``status`` (N,): status names (``Trajectory.status``), or integer codes into ``legend``.

    Parameters
    ----------
    status : array_like
        (N,) status names, or integer codes.
    legend : sequence of str, optional
        The status name of each code (``Trajectory.status_legend``); needed for integer codes.

    Returns
    -------
    int

    Raises
    ------
    ValueError
        Integer codes without ``legend``.
    """
    return _count(status, legend, FAILURE_STATUSES)


def relaxed(status, legend=None) -> int:
    """Steps solved only with slack on the rows (status ``relaxed``).

    Parameters
    ----------
    status : array_like
        (N,) status names, or integer codes.
    legend : sequence of str, optional
        The status name of each code; needed for integer codes.

    Returns
    -------
    int

    Raises
    ------
    ValueError
        Integer codes without ``legend``.
    """
    return _count(status, legend, RELAXED_STATUSES)


def recovering(status, legend) -> int:
    """Steps that started outside the set (status ``recovering``: some row had ``h`` above its tolerance, 1e-9 in
    its unit by default).

    Parameters
    ----------
    status : array_like
        (N,) status names, or integer codes.
    legend : sequence of str or None
        The status name of each code; needed for integer codes.

    Returns
    -------
    int

    Raises
    ------
    ValueError
        Integer codes with ``legend=None``.
    """
    return _count(status, legend, RECOVERING_STATUSES)


def _excess(z, zhat, active) -> np.ndarray:
    z, zhat = np.asarray(z, dtype=float), np.asarray(zhat, dtype=float)
    bounded = np.asarray(active, dtype=bool) & np.isfinite(zhat)
    excess = np.where(bounded, z - np.where(bounded, zhat, 0.0), 0.0)
    scale = np.where(bounded, np.maximum(1.0, np.abs(np.where(bounded, zhat, 0.0))), 1.0)
    return np.maximum(excess, 0.0), scale


def unmet(z, zhat, active, tolerance: float = UNMET_TOLERANCE) -> int:
    """Steps where the *applied* command does not meet the law: an active row's realized pseudo input
    ``z = A u + b`` exceeds its bound ``zhat`` by more than ``tolerance max(1, |zhat|)``.

    ``z`` (N, m) realized, ``zhat`` (N, m) the law's bounds (``inf`` on inactive rows), ``active`` (N, m). This
    is what the statuses cannot always say: a least-squares (``overconstrained``) step, a ``relaxed`` QP, an
    ``inaccurate`` solver, and a command clipped to the input bounds after the filter (the analytic backend does
    not know them) all show here.

    Parameters
    ----------
    z, zhat, active : array_like
        (N, m) each (see above).
    tolerance : float
        Relative tolerance.

    Returns
    -------
    int
        The number of such steps.
    """
    excess, scale = _excess(z, zhat, active)
    return int(np.count_nonzero((excess > tolerance * scale).any(axis=1)))


def max_unmet(z, zhat, active) -> float:
    """The largest excess of a realized pseudo input over the law's bound on an active row (0 if never), in the
    row's unit of ``hddot`` (m/s^2, rad/s^2).

    Parameters
    ----------
    z, zhat, active : array_like
        (N, m) each: realized pseudo inputs, the law's bounds and the active rows.

    Returns
    -------
    float
    """
    excess, _ = _excess(z, zhat, active)
    return float(excess.max()) if excess.size else 0.0


@strict_keywords
def evaluate(traj) -> dict[str, float | int]:
    """All metrics of a run, keyed by :data:`.METRIC_NAMES` (the definitions are the functions of this module).

    ``overshoot`` is taken on the desired (filtered) trajectory, ``overshoot_actual`` on the tracking robot's;
    both, and ``violation_time``, count a row only where its ``h`` exceeds its tolerance
    (:func:`~safetyfilter.harness.metrics.row_tolerance`, the one behind the status ``recovering``). Both are
    maxima over *all* rows, whatever their unit (m or rad), and so is ``max_unmet``:
    :func:`~safetyfilter.harness.metrics.overshoot_by_group` and
    :func:`~safetyfilter.harness.metrics.max_unmet_by_group` split them by unit (the bench reports those).
    ``tv_u``, ``hfc`` and ``intervention`` sum or combine *all* the command's components in their SI units:
    on a manipulator with revolute joints only, one unit (rad/s^2), but on the Cartesian system they add
    m/s^2 and rad/s^2; :func:`~safetyfilter.harness.metrics.command_by_group` takes them per group of inputs
    of one unit (the bench reports those).

    Parameters
    ----------
    traj : safetyfilter.harness.Trajectory
        A run.

    Returns
    -------
    dict
        Metric name to value (int for counts, float otherwise).

    Raises
    ------
    ValueError
        A run of zero duration; integer status codes without their legend.
    """
    tol = row_tolerance(traj)
    out = {
        "switches": switches(traj.binding),
        "tv_u": total_variation(traj.u, traj.duration),
        "hfc": hfc(traj.u, traj.dt),
        "overshoot": overshoot(traj.h, tol),
        "overshoot_actual": overshoot(traj.h_actual, tol),
        "violation_time": violation_time(traj.h, traj.dt, tol),
        "intervention": intervention(traj.u, traj.u_nom),
        **step_times(traj.step_ns),
        "failures": failures(traj.status, traj.status_legend),
        "relaxed": relaxed(traj.status, traj.status_legend),
        "recovering": recovering(traj.status, traj.status_legend),
        "unmet": unmet(traj.z, traj.zhat, traj.active),
        "max_unmet": max_unmet(traj.z, traj.zhat, traj.active),
    }
    return {name: out[name] for name in METRIC_NAMES}


def overshoot_by_row(traj) -> dict[str, tuple[float, float]]:
    """Per row label: ``(overshoot, overshoot_actual)``, each the row's largest ``h`` over the steps where it
    exceeds the row's tolerance (:func:`row_tolerance`), else 0, in the row's unit.

    Parameters
    ----------
    traj : safetyfilter.harness.Trajectory
        A run.

    Returns
    -------
    dict
        Row label to a tuple of two floats.
    """
    tol = row_tolerance(traj)

    def deepest(h):
        h = np.asarray(h, dtype=float)
        return np.where(h > tol, h, 0.0).max(axis=0) if h.shape[0] else np.zeros(len(traj.labels))

    des, act = deepest(traj.h), deepest(traj.h_actual)
    return {lab: (float(d), float(a)) for lab, d, a in zip(traj.labels, des, act, strict=True)}


ROW_GROUPS = {
    "pos": ("m", "mm", 1e3, "task-space position rows (box faces, half-spaces, spheres)"),
    "rot": ("rad", "mrad", 1e3, "orientation rows (cone angles)"),
    "joint": ("rad", "mrad", 1e3, "joint position rows (revolute joints: radians)"),
    "jvel": ("rad/s", "mrad/s", 1e3, "joint velocity rows"),
    "body": ("m", "mm", 1e3, "whole-arm rows (body spheres against obstacles, a table, each other)"),
    "other": ("", "", 1.0, "rows of other kinds (a user's function rows), each in its own unit"),
}
"""Rows grouped by their unit, so that no figure mixes metres and radians. Per group the SI unit of ``h``, the
unit reports show it in, the factor from one to the other, and which rows it holds (:func:`row_groups`)."""


def row_groups(traj) -> tuple[str, ...]:
    """The :data:`ROW_GROUPS` key of each row of a run (in the order of ``traj.labels``), from its constraint's
    kind: ``pos`` (m), ``rot`` (rad), ``joint`` (rad), ``jvel`` (rad/s), ``body`` (m:
    :class:`~safetyfilter.ArmClearance`, :class:`~safetyfilter.SelfClearance`), ``other`` (rows whose unit the
    package does not know: :class:`~safetyfilter.FunctionConstraint` and a user's own classes).

    Parameters
    ----------
    traj : safetyfilter.harness.Trajectory
        A run (``traj.constraints`` ``None``: every row is ``other``).

    Returns
    -------
    tuple of str
        One group per row.

    Raises
    ------
    ValueError
        The run's constraints and labels have different numbers of rows.
    """
    from ..constraints import JointPositionLimits, JointVelocityLimits, OrientationCone, Sphere
    from ..constraints.body import ArmClearance, SelfClearance
    from ..constraints.cartesian import LinearPositionConstraint

    kinds = ((LinearPositionConstraint, "pos"), (Sphere, "pos"), (OrientationCone, "rot"),
             (JointPositionLimits, "joint"), (JointVelocityLimits, "jvel"), (ArmClearance, "body"),
             (SelfClearance, "body"))
    cons = traj.constraints
    if cons is None:
        return ("other",) * len(traj.labels)
    out = []
    for con in cons:
        group = next((g for cls, g in kinds if isinstance(con, cls)), "other")
        out += [group] * con.size
    if len(out) != len(traj.labels):  # a set whose sizes do not add up would mislabel every unit: refuse
        raise ValueError(f"the run's constraints give {len(out)} rows, its labels {len(traj.labels)}")
    return tuple(out)


PSEUDO_INPUT_UNITS = {"pos": "m/s^2", "rot": "rad/s^2", "joint": "rad/s^2", "jvel": "rad/s^2", "body": "m/s^2",
                      "other": ""}
"""Per group of rows (:data:`ROW_GROUPS`), the unit of the rows' pseudo input ``z`` (``h_dd``; ``h_dot`` for the
joint velocity rows, of relative degree 1) and so of :func:`max_unmet` on them."""


def max_unmet_by_group(traj) -> dict[str, float]:
    """Per group of rows present in the run (:data:`ROW_GROUPS`), :func:`max_unmet` over the group's rows, in
    the group's unit of ``z`` (:data:`PSEUDO_INPUT_UNITS`).

    Parameters
    ----------
    traj : safetyfilter.harness.Trajectory
        A run.

    Returns
    -------
    dict
        Group to the largest excess (0 if none), only the groups the run has.

    Raises
    ------
    ValueError
        See :func:`row_groups`.
    """
    groups = np.asarray(row_groups(traj))
    z, zhat, active = (np.asarray(a) for a in (traj.z, traj.zhat, traj.active))
    out = {}
    for g in ROW_GROUPS:
        idx = np.flatnonzero(groups == g)
        if idx.size:
            out[g] = max_unmet(z[:, idx], zhat[:, idx], active[:, idx])
    return out


def input_groups(traj) -> tuple[str, ...]:
    """The :data:`~safetyfilter.systems.base.INPUT_GROUPS` key of each input of a run (``traj.input_groups``, from
    its system): ``lin`` (m/s^2) and ``rot`` (rad/s^2) for the Cartesian system, ``joint`` (rad/s^2) for a
    revolute joint, ``prismatic`` (m/s^2), ``other`` (inputs whose unit the system does not name).

    Parameters
    ----------
    traj : safetyfilter.harness.Trajectory
        A run (``traj.input_groups`` ``None``: every input is ``other``).

    Returns
    -------
    tuple of str
        One group per input (``nu``).

    Raises
    ------
    ValueError
        The run's input groups do not match its number of inputs, or name an unknown group.
    """
    nu = np.asarray(traj.u).reshape(len(traj.u), -1).shape[1]
    groups = getattr(traj, "input_groups", None)
    if groups is None:
        return ("other",) * nu
    groups = tuple(groups)
    if len(groups) != nu:  # a mislabelled input would put its unit in another group's figure: refuse
        raise ValueError(f"the run's input groups name {len(groups)} inputs, its command has {nu}")
    unknown = sorted(set(groups) - set(INPUT_GROUPS))
    if unknown:
        raise ValueError(f"unknown input groups {unknown}; the groups are {', '.join(INPUT_GROUPS)}")
    return groups


COMMAND_METRICS = ("tv_u", "hfc", "intervention")
"""The metrics of the command that :func:`command_by_group` takes per group of inputs."""


def command_by_group(traj) -> dict[str, dict[str, float]]:
    """Per group of inputs present in the run (:data:`~safetyfilter.systems.base.INPUT_GROUPS`), the metrics of the
    command on that group's inputs only: ``{group: {"tv_u": ..., "hfc": ..., "intervention": ...}}``.

    ``tv_u`` (:func:`total_variation`) and ``hfc`` (:func:`hfc`) are in the group's unit per second (m/s^3 for
    ``lin``, rad/s^3 for ``rot`` and ``joint``), ``intervention`` (:func:`intervention`, the norm over the
    group's inputs) in the group's unit (m/s^2, rad/s^2). ``tv_u`` and ``hfc`` of the groups add up to
    :func:`~safetyfilter.harness.evaluate`'s; ``intervention`` does not (a norm of the parts, not of the whole).

    Parameters
    ----------
    traj : safetyfilter.harness.Trajectory
        A run.

    Returns
    -------
    dict
        Only the groups the run has, in :data:`~safetyfilter.systems.base.INPUT_GROUPS` order.

    Raises
    ------
    ValueError
        See :func:`input_groups`; a run of zero duration.
    """
    groups = np.asarray(input_groups(traj))
    u = np.asarray(traj.u, dtype=float).reshape(len(traj.u), -1)
    u_nom = np.asarray(traj.u_nom, dtype=float).reshape(u.shape)
    out = {}
    for g in INPUT_GROUPS:
        idx = np.flatnonzero(groups == g)
        if idx.size:
            out[g] = {"tv_u": total_variation(u[:, idx], traj.duration), "hfc": hfc(u[:, idx], traj.dt),
                      "intervention": intervention(u[:, idx], u_nom[:, idx])}
    return out


def overshoot_by_group(traj) -> dict[str, dict[str, tuple[float, str]]]:
    """Per group of rows present in the run (:data:`ROW_GROUPS`), the deepest penetration and the row it comes
    from: ``{group: {"desired": (value, row), "actual": (value, row)}}``.

    ``value`` is the largest ``h_i`` over the group's rows and the steps where it exceeds the row's tolerance
    (:func:`overshoot_by_row`), else 0, in the group's SI unit (m, rad, rad/s), on the desired (filtered)
    trajectory and on the tracking robot's; ``row`` is the label of the row that gives it (empty when no row of
    the group is ever violated, the value then 0).

    Parameters
    ----------
    traj : safetyfilter.harness.Trajectory
        A run.

    Returns
    -------
    dict
        Only the groups the run has.

    Raises
    ------
    ValueError
        See :func:`row_groups`.
    """
    groups = np.asarray(row_groups(traj))
    by_row = overshoot_by_row(traj)
    labels = list(traj.labels)
    out = {}
    for g in ROW_GROUPS:
        idx = np.flatnonzero(groups == g)
        if idx.size == 0:
            continue
        entry = {}
        for k, which in enumerate(("desired", "actual")):
            vals = np.array([by_row[labels[i]][k] for i in idx])
            j = int(np.argmax(vals))
            entry[which] = (float(vals[j]), labels[idx[j]] if vals[j] > 0 else "")
        out[g] = entry
    return out


BODY_GROUPINGS = ("link", "constraint")
"""How :func:`body_clearance_by_group` groups the whole-arm rows: by the link of each sphere, or by constraint."""


def body_rows(traj) -> list[tuple[int, str, tuple[str, ...]]]:
    """The run's whole-arm rows (:class:`~safetyfilter.ArmClearance`, :class:`~safetyfilter.SelfClearance`):
    ``(row index, constraint name, links)`` for each, ``links`` the link of the row's sphere (``body.links``;
    an arm row's sphere is its index within its obstacle row: the rows are obstacle-row-major) or, for a self
    row, the links of both spheres.

    Parameters
    ----------
    traj : safetyfilter.harness.Trajectory
        A run (``traj.constraints`` ``None``: no rows).

    Returns
    -------
    list of tuple
        In the order of ``traj.labels``; empty without whole-arm rows.
    """
    from ..constraints.body import ArmClearance, SelfClearance

    out, start = [], 0
    for con in traj.constraints or ():
        if isinstance(con, ArmClearance):
            links, n = con.body.links, con.body.size
            out += [(start + r, con.name, (links[r % n],)) for r in range(con.size)]
        elif isinstance(con, SelfClearance):
            links = con.body.links
            out += [(start + r, con.name, (links[i], links[j])) for r, (i, j) in enumerate(con.pairs.tolist())]
        start += con.size
    return out


def body_clearance_by_group(traj, by: str = "link", actual: bool = False) -> dict[str, dict]:
    """The whole arm's minimum clearance per group: per link (``by="link"``: the rows of the link's spheres, a
    self row in both its links' groups) or per constraint (``by="constraint"``: e.g. ``arm``, ``table``,
    ``self``).

    The clearance of a row is ``-h`` (m): the distance between the sphere's surface and the obstacle's, the
    table's or the other sphere's; negative is a penetration that deep. Per group, the least over its rows and
    the run's steps, on the desired (filtered) trajectory or with ``actual=True`` on the tracking robot's.

    Parameters
    ----------
    traj : safetyfilter.harness.Trajectory
        A run.
    by : str
        ``"link"`` or ``"constraint"`` (:data:`BODY_GROUPINGS`).
    actual : bool
        On ``h_actual`` instead of ``h``.

    Returns
    -------
    dict
        Group name to ``{"clearance": m, "row": label, "t": s, "rows": count}`` (the least clearance, the row and
        the time it comes from, the group's number of rows), in the order the groups first appear; empty
        without whole-arm rows.

    Raises
    ------
    ValueError
        An unknown ``by`` (the message names the choices).
    """
    if by not in BODY_GROUPINGS:
        raise ValueError(f"by must be one of {BODY_GROUPINGS}, got {by!r}")
    rows = body_rows(traj)
    if not rows or traj.h.shape[0] == 0:
        return {}
    h = traj.h_actual if actual else traj.h
    idx = np.array([r for r, _, _ in rows])
    worst = h[:, idx].max(axis=0)  # the least clearance of each row over the run
    members: dict[str, list[int]] = {}
    for k, (_, con, links) in enumerate(rows):
        for g in (links if by == "link" else (con,)):
            members.setdefault(g, []).append(k)
    out = {}
    for g, ks in members.items():
        k = ks[int(np.argmax(worst[ks]))]
        out[g] = {"clearance": float(-worst[k]), "row": traj.labels[idx[k]],
                  "t": float(traj.t[int(np.argmax(h[:, idx[k]]))]), "rows": len(ks)}
    return out


def body_summary(traj) -> dict[str, float | int | str]:
    """The whole arm's figures of a run: ``body_rows`` (count), ``body_clearance`` (m, the least clearance
    ``-h`` of any whole-arm row on the desired trajectory) and ``body_clearance_row``, ``body_penetration`` (m,
    the deepest ``h`` above its row's tolerance, else 0: :func:`overshoot` over these rows) and
    ``body_violation_time`` (s, :func:`violation_time` over these rows).

    Parameters
    ----------
    traj : safetyfilter.harness.Trajectory
        A run.

    Returns
    -------
    dict
        Empty without whole-arm rows.
    """
    rows = body_rows(traj)
    if not rows:
        return {}
    idx = np.array([r for r, _, _ in rows])
    h, tol = traj.h[:, idx], row_tolerance(traj)[idx]
    worst = h.max(axis=0)
    j = int(np.argmax(worst))
    return {"body_rows": len(rows), "body_clearance": float(-worst[j]), "body_clearance_row": traj.labels[idx[j]],
            "body_penetration": overshoot(h, tol), "body_violation_time": violation_time(h, traj.dt, tol)}


def set_summary(traj, actual: bool = False) -> str:
    """In words: whether a run left the set, how deep and for how long (the summary line of ``safetyfilter run``).

    On the desired (filtered) trajectory, or with ``actual=True`` on the tracking robot's (``h_actual``). A row
    counts as outside where its ``h`` exceeds its tolerance (:func:`row_tolerance`), as for ``violation_time``
    and the overshoot columns. Per group of rows (:data:`ROW_GROUPS`), in the group's report unit (mm for
    positions, mrad for angles, mrad/s for joint velocities):

    - ``"left the set: 0.21 mm deep (box.x_max), 0.31 mrad (cone.angle), for 0.12 s"``: each violated group's
      deepest penetration and its row, then the time outside (:func:`violation_time`);
    - ``"stayed in the set (largest h -2.5e-13 m, -0.0012 rad)"``: the largest ``h`` of each group, in its SI
      unit (at most the tolerance; ``h`` between 0 and the tolerance is round-off on the boundary, then the
      text adds ``"; within the tolerance 1e-09"``).

    Parameters
    ----------
    traj : safetyfilter.harness.Trajectory
        A run.
    actual : bool
        The tracking robot's trajectory instead of the desired one.

    Returns
    -------
    str

    Raises
    ------
    ValueError
        See :func:`row_groups`.
    """
    h = np.asarray(traj.h_actual if actual else traj.h, dtype=float).reshape(len(traj.t), -1)
    tol = row_tolerance(traj)
    groups = np.asarray(row_groups(traj))
    labels = list(traj.labels)
    over = h > tol
    if over.any():
        parts = []
        for g in ROW_GROUPS:
            idx = np.flatnonzero((groups == g) & over.any(axis=0))
            if idx.size == 0:
                continue
            deep = np.where(over[:, idx], h[:, idx], -np.inf).max(axis=0)
            j = int(np.argmax(deep))
            _, unit, factor, _ = ROW_GROUPS[g]
            value = f"{deep[j] * factor:.3g} {unit}".rstrip() if unit else f"{deep[j]:.3g} (the row's unit)"
            parts.append(f"{value}{' deep' if not parts else ''} ({labels[idx[j]]})")
        return f"left the set: {', '.join(parts)}, for {violation_time(h, traj.dt, tol):.3g} s"
    if not h.size:
        return "stayed in the set (no step)"
    parts = []
    for g in ROW_GROUPS:
        idx = np.flatnonzero(groups == g)
        if idx.size:
            unit = ROW_GROUPS[g][0]
            parts.append(f"{float(h[:, idx].max()):.2g} {unit}".rstrip())
    text = f"stayed in the set (largest h {', '.join(parts)}"
    if float(h.max()) > 0.0:
        tols = sorted(set(tol[(h > 0.0).any(axis=0)].tolist()))
        text += f"; within the tolerance {', '.join(f'{t:.3g}' for t in tols)}"
    return text + ")"


def penetration_bound(h, hdot, z, gamma, dt: float, curvature=None, relative_degree=None) -> np.ndarray:
    """Per row, a bound on the desired trajectory's penetration ``max_k h`` under explicit Euler at ``dt``.

    For a relative-degree-2 row that starts in the invariant set (``Phi <= 0``, eq. (6)) and is driven by the
    conventional law (13) or the corrected reduction (with ``gamma_min`` low enough to brake as it asks):

        B = T v (3/2 + Z/a) + T^2 (a + Z + Z^2/a) / 2 + T^2 c (v / (T a) + 2) / 2

    with ``a = |gamma|`` and, over the steps where it matters (those with ``Phi >= 0`` and the step before
    each: detection and braking), ``v`` the largest ``hdot``, ``Z`` the largest realized pseudo input ``z`` and
    ``c`` the largest drift (curvature) term ``b`` of the row, each at least 0 (``c = 0`` for rows linear in
    the position). A row whose ``Phi`` stays negative has ``h <= Phi < 0``: ``B = 0``.

    Derivation (linear row, ``h+ = h + T hdot``, ``hdot+ = hdot + T z``; the position moves on the *old*
    velocity). (i) Detection is one step late: from an inactive step (``h + v^2/(2a) < 0``) with ``z <= Z``,
    ``Phi+ < T v + ((v + T Z)^2 - v^2)/(2a) = T v (1 + Z/a) + T^2 Z^2/(2a)``. (ii) On an active step with
    ``hdot >= 0`` both laws ask ``z <= gamma`` or land on ``Phi+ = 0``, and braking at ``gamma`` gives
    ``Phi+ = Phi + T^2 a/2`` (again the old velocity), for at most ``(v + T Z)/(T a) + 1`` steps; with
    ``hdot < 0``, ``z <= 0`` and ``h`` decreases. Since ``h <= Phi``, the sum bounds the penetration: about
    ``1.5 T hdot`` at contact, plus ``T hdot Z/a`` for a nominal still accelerating into the boundary. (iii) A
    nonlinear row (the cone) also gains ``T^2 b/2`` per Euler step over the law's model (the second-order term
    of ``h`` along the step), on the detection step and every braking step. The corrected reduction lands on
    ``Phi = 0`` where it can and returns within ``n`` steps from ``|h| < T hdot`` (its case (22)); in a search
    over 10^5 random 1-D runs both laws stay below ``B`` (worst ratios 0.99 and 0.96), the printed reduction
    does not (1.44).

    *Manipulator rows.* A task row on a manipulator, ``h(q)``, is nonlinear in the joint position, and the Euler
    step moves ``q`` along the straight line ``q + s v``, ``s`` in ``[0, T]``, on which ``d^2 h / ds^2 = v^T
    (d^2 h / dq^2) v = Jdot_h v``: exactly the row's drift term ``b``. So (iii) applies as it stands, with ``c``
    the largest ``b`` (the recorded ``Trajectory.b``). Neglected: the third-order term of ``h`` along the step and
    the ``O(T^2)`` error of the rate update, ``hdot_{k+1} - hdot_k - T z_k = O(T^2 |v| (|u| + |v|^2))``, which
    adds about ``N^2 T^3 e / 2`` over ``N`` braking steps (a fraction of a micrometre on the Panda; measured in
    docs/manipulators.md). Joint position rows are linear in ``q``: ``b = 0``, the bound is the linear one.

    *Relative-degree-1 rows* (``relative_degree`` (m,) given; joint velocity limits): ``h_{k+1} = h_k + T z_k``
    for a linear row, so from an inactive step (``h_k < 0``) ``h_{k+1} < T Z``, and an active one does not
    increase ``h`` (the conventional law asks ``z <= gamma < 0``, the reduced and the discrete ones
    ``z <= -h / T``): ``B = T Z``, ``Z`` the largest realized ``z`` near the boundary (``h >= 0`` and the step
    before). Without ``relative_degree`` every row is taken as relative degree 2.

    The bound assumes the law's pseudo input is realized. An applied command clipped to input bounds (a
    scenario's ``input_bounds`` with a backend that ignores them) may brake less than the law asked, and then
    penetrate further. Arrays ``h``, ``hdot``, ``z`` (and ``curvature``) (N, m); ``gamma`` (m,).

    Parameters
    ----------
    h, hdot, z : array_like
        (N, m): the rows' values, rates and realized pseudo inputs.
    gamma : array_like
        (m,) the rows' braking (< 0).
    dt : float
        The Euler step ``T`` in seconds.
    curvature : array_like, optional
        (N, m) the rows' drift terms ``b``; ``None``: 0 (linear rows).
    relative_degree : array_like, optional
        (m,) 1 or 2; ``None``: every row relative degree 2.

    Returns
    -------
    numpy.ndarray
        (m,) the bound ``B`` per row.
    """
    T = float(dt)
    a = np.abs(np.asarray(gamma, dtype=float))
    near = near_boundary(h, hdot, gamma)

    def top(x):
        return np.where(near, np.maximum(np.asarray(x, dtype=float), 0.0), 0.0).max(axis=0)

    v, Z = top(hdot), top(z)
    c = 0.0 if curvature is None else top(curvature)
    bound = T * v * (1.5 + Z / a) + 0.5 * T * T * (a + Z + Z * Z / a) + 0.5 * T * T * c * (v / (T * a) + 2.0)
    if relative_degree is not None:
        bound = np.where(np.asarray(relative_degree) == 1, T * Z, bound)
    return np.where(near.any(axis=0), bound, 0.0)


def near_boundary(h, hdot, gamma) -> np.ndarray:
    """(N, m) bool: steps with ``Phi >= 0`` (eq. (6)) and the step before each (where the law detects it).

    Parameters
    ----------
    h, hdot : array_like
        (N, m) the rows' values and rates.
    gamma : array_like
        (m,) the rows' braking (< 0).

    Returns
    -------
    numpy.ndarray
        (N, m) bool.
    """
    h, hdot = np.asarray(h, dtype=float), np.asarray(hdot, dtype=float)
    a = np.abs(np.asarray(gamma, dtype=float))
    near = h + np.maximum(hdot, 0.0) ** 2 / (2.0 * a) >= 0.0
    near[:-1] |= near[1:]
    return near


def contact_speed(h, hdot, gamma) -> np.ndarray:
    """Per row, the largest ``hdot`` near the boundary (see :func:`near_boundary`), 0 if never near.

    Parameters
    ----------
    h, hdot : array_like
        (N, m) the rows' values and rates.
    gamma : array_like
        (m,) the rows' braking (< 0).

    Returns
    -------
    numpy.ndarray
        (m,).
    """
    near = near_boundary(h, hdot, gamma)
    return np.where(near, np.maximum(np.asarray(hdot, dtype=float), 0.0), 0.0).max(axis=0)


def trajectory_penetration_bound(traj) -> np.ndarray:
    """:func:`penetration_bound` of a run's rows, from its recorded ``h``, ``hdot``, ``z``, ``b`` and the rows'
    relative degrees.

    Parameters
    ----------
    traj : safetyfilter.harness.Trajectory
        A run.

    Returns
    -------
    numpy.ndarray
        (m,) the bound per row.
    """
    return penetration_bound(traj.h, traj.hdot, traj.z, traj.gamma, traj.dt, traj.b, traj.relative_degree)


TRACKING_TOLERANCE = 1e-9
"""A tracking robot whose state is within this of the desired one (every field, max abs) tracks it exactly."""

LOOKBACK = 0.5
"""Seconds before a violation episode searched for the saturation that caused it (:func:`violation_episodes`)."""


def violation_episodes(traj, tolerance=None, lookback: float = LOOKBACK) -> list[dict]:
    """The actual robot's violations, one entry per episode, each with the actuator saturation that caused it.

    An episode is a maximal run of steps with any row of ``h_actual`` above its ``tolerance``. Its *window* starts
    at the later of (a) the last step before it at which the actual state equalled the desired one (within
    :data:`TRACKING_TOLERANCE` on every state field: the robot tracked exactly, nothing had gone wrong yet) and
    (b) ``lookback`` seconds before it, and ends with it. Per episode:

    - ``start``, ``end`` (s), ``steps``; ``rows``: the labels violated; ``worst``: the row of the largest
      violation and ``max_violation`` its ``h_actual`` (in its unit); ``desired_max``: the largest ``h`` of the
      desired trajectory on that row during the episode (``<= 0`` when only the actual robot left);
    - ``saturated``: whether the plant saturated in the window, ``saturated_steps``, and ``max_torque_ratio``:
      the largest ``max_i |tau_cmd_i| / tau_max_i`` in it (``nan`` for plants that do not report it);
    - ``tracked_before``: whether (a) was found (the actual robot tracked exactly before the episode).

    With a plant that tracks exactly unless it saturates (:class:`~safetyfilter.harness.ComputedTorquePlant`), an
    episode without saturation in its window is a violation the desired trajectory made itself.

    Parameters
    ----------
    traj : safetyfilter.harness.Trajectory
        A run.
    tolerance : float or array_like, optional
        ``h_actual`` above it counts as a violation: a scalar or one per row (m,); default each row's own
        (:func:`row_tolerance`, 1e-9 in its unit unless the constraint sets another).
    lookback : float
        Seconds before an episode searched for saturation.

    Returns
    -------
    list of dict
        One dict per episode, in time order (empty when the actual robot never left the set).
    """
    h = np.asarray(traj.h_actual, dtype=float)
    tolerance = row_tolerance(traj) if tolerance is None else np.asarray(tolerance, dtype=float)
    bad = (h > tolerance).any(axis=1)
    if not bad.any():
        return []
    n = h.shape[0]
    if traj.actual is traj.desired:
        exact = np.ones(n, dtype=bool)
    else:
        err = np.zeros(n)
        for name, des in traj.desired.items():
            act = traj.actual.get(name)
            if act is not None and act.shape == des.shape:
                err = np.maximum(err, np.abs(act - des).reshape(n, -1).max(axis=1))
        exact = err <= TRACKING_TOLERANCE
    ratio = traj.torque_ratio if getattr(traj, "torque_ratio", None) is not None else np.full(n, np.nan)
    sat = np.asarray(traj.saturated, dtype=bool)
    back = max(0, round(lookback / traj.dt))
    idx = np.flatnonzero(bad)
    out = []
    for ep in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1):
        k0, k1 = int(ep[0]), int(ep[-1])
        before = np.flatnonzero(exact[:k0])
        tracked = before.size > 0
        w0 = max(int(before[-1]) if tracked else 0, k0 - back)
        seg = h[k0:k1 + 1]
        worst = int(np.unravel_index(np.argmax(seg), seg.shape)[1])
        r = ratio[w0:k1 + 1]
        out.append({
            "start": k0 * traj.dt, "end": k1 * traj.dt, "steps": k1 - k0 + 1,
            "rows": [traj.labels[i] for i in np.flatnonzero((seg > tolerance).any(axis=0))],
            "worst": traj.labels[worst], "max_violation": float(seg[:, worst].max()),
            "desired_max": float(np.asarray(traj.h)[k0:k1 + 1, worst].max()),
            "saturated": bool(sat[w0:k1 + 1].any()), "saturated_steps": int(sat[w0:k1 + 1].sum()),
            "max_torque_ratio": float(np.nanmax(r)) if np.isfinite(r).any() else float("nan"),
            "tracked_before": tracked})
    return out
