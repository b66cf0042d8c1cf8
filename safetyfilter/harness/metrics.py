"""Metrics of a run (docs/scenarios.md, Metrics). Each is a function of arrays, defined in its docstring;
:func:`~safetyfilter.harness.evaluate` applies them all to a :class:`~safetyfilter.harness.Trajectory`.
"""

from __future__ import annotations

import numpy as np

METRIC_NAMES = ("switches", "tv_u", "hfc", "overshoot", "overshoot_actual", "violation_time", "intervention",
                "step_us_median", "step_us_p99", "step_us_max", "failures", "relaxed", "recovering", "unmet",
                "max_unmet")
"""The keys of :func:`~safetyfilter.harness.evaluate`, in report order."""

VIOLATION_TOLERANCE = 1e-9
"""``h`` above this counts as a violation in :func:`violation_time` (round-off while sliding is below it)."""

WARMUP_STEPS = 100
"""Filter steps left out of the step-time statistics (caches, first allocations, solver set-up)."""

FAILURE_STATUSES = ("overconstrained", "inaccurate", "fallback", "failed", "error")
"""Statuses whose command does not meet every row the backend was asked to enforce."""

RELAXED_STATUSES = ("relaxed",)
RECOVERING_STATUSES = ("recovering",)

UNMET_TOLERANCE = 1e-6
"""Relative tolerance of :func:`unmet`: an excess below ``1e-6 max(1, |zhat|)`` is round-off."""


def switches(binding) -> int:
    """Flips of the per-row "correction binds" flag (``z != z_nom``) between consecutive steps, summed over rows.

    ``binding`` (N, m) bool. A row that binds for one stretch contributes 2 (on, off); chattering many.
    """
    b = np.asarray(binding, dtype=bool)
    if b.ndim == 1:
        b = b[:, None]
    return int(np.count_nonzero(b[1:] != b[:-1]))


def total_variation(u, duration: float) -> float:
    """``tv_u``: total variation of the command per second, ``sum_k |u_{k+1} - u_k|_1 / duration``.

    ``u`` (N, nu); ``duration`` the run's length (``N dt``). Units: those of ``u`` per second, summed over inputs
    (m/s^3 and rad/s^3 for the Cartesian system).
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
    After Pizarro Bejarano et al., CDC 2023. Units: those of ``u`` per second.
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


def overshoot(h) -> float:
    """``max_k max_i h_i``, or 0 if no row is ever violated: the deepest penetration, in the row's unit (m for
    position rows, rad for the cone)."""
    h = np.asarray(h, dtype=float)
    return max(0.0, float(h.max())) if h.size else 0.0


def violation_time(h, dt: float, tolerance: float = VIOLATION_TOLERANCE) -> float:
    """Seconds during which any row has ``h_i > tolerance`` (default 1e-9): steps counted times ``dt``."""
    h = np.asarray(h, dtype=float)
    if h.ndim == 1:
        h = h[:, None]
    return float(np.count_nonzero((h > tolerance).any(axis=1)) * dt)


def intervention(u, u_nom) -> float:
    """Mean over steps of ``|u - u_nom|_2``: how much the filter changed the command (0 if never)."""
    d = np.asarray(u, dtype=float) - np.asarray(u_nom, dtype=float)
    if d.ndim == 1:
        d = d[:, None]
    return float(np.sqrt((d * d).sum(axis=1)).mean())


def step_times(step_ns, warmup: int = WARMUP_STEPS) -> dict[str, float]:
    """Median, 99th percentile and maximum of the filter's step time, in microseconds.

    ``step_ns`` (N,) from ``perf_counter_ns`` around ``SafetyFilter.step``; the first ``warmup`` steps are left
    out (all are kept if the run is not longer than that).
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
    ``status`` (N,): status names (``Trajectory.status``), or integer codes into ``legend``."""
    return _count(status, legend, FAILURE_STATUSES)


def relaxed(status, legend=None) -> int:
    """Steps solved only with slack on the rows (status ``relaxed``)."""
    return _count(status, legend, RELAXED_STATUSES)


def recovering(status, legend) -> int:
    """Steps that started outside the set (status ``recovering``: some row had ``h > 1e-9``)."""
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
    """
    excess, scale = _excess(z, zhat, active)
    return int(np.count_nonzero((excess > tolerance * scale).any(axis=1)))


def max_unmet(z, zhat, active) -> float:
    """The largest excess of a realized pseudo input over the law's bound on an active row (0 if never), in the
    row's unit of ``hddot`` (m/s^2, rad/s^2)."""
    excess, _ = _excess(z, zhat, active)
    return float(excess.max()) if excess.size else 0.0


def evaluate(traj) -> dict[str, float | int]:
    """All metrics of a run, keyed by :data:`.METRIC_NAMES` (the definitions are the functions of this module).

    ``overshoot`` is taken on the desired (filtered) trajectory, ``overshoot_actual`` on the tracking robot's;
    both are maxima over *all* rows, whatever their unit (m or rad):
    :func:`~safetyfilter.harness.metrics.overshoot_by_group` splits them by unit and names the row (the bench reports
    those). ``tv_u``, ``hfc`` and ``intervention`` sum or combine
    the command's components in their SI units (m/s^2 and rad/s^2 for the Cartesian system, rad/s^2 for a
    manipulator's joints).
    """
    out = {
        "switches": switches(traj.binding),
        "tv_u": total_variation(traj.u, traj.duration),
        "hfc": hfc(traj.u, traj.dt),
        "overshoot": overshoot(traj.h),
        "overshoot_actual": overshoot(traj.h_actual),
        "violation_time": violation_time(traj.h, traj.dt),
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
    """Per row label: ``(overshoot, overshoot_actual)``, each ``max(0, max_k h)`` in the row's unit."""
    des = np.maximum(traj.h.max(axis=0), 0.0)
    act = np.maximum(traj.h_actual.max(axis=0), 0.0)
    return {lab: (float(d), float(a)) for lab, d, a in zip(traj.labels, des, act, strict=True)}


ROW_GROUPS = {
    "pos": ("m", "mm", 1e3, "task-space position rows (box faces, half-spaces, spheres)"),
    "rot": ("rad", "mrad", 1e3, "orientation rows (cone angles)"),
    "joint": ("rad", "mrad", 1e3, "joint position rows (revolute joints: radians)"),
    "jvel": ("rad/s", "mrad/s", 1e3, "joint velocity rows"),
    "other": ("", "", 1.0, "rows of other kinds (a user's function rows), each in its own unit"),
}
"""Rows grouped by their unit, so that no figure mixes metres and radians. Per group the SI unit of ``h``, the
unit reports show it in, the factor from one to the other, and which rows it holds (:func:`row_groups`)."""


def row_groups(traj) -> tuple[str, ...]:
    """The :data:`ROW_GROUPS` key of each row of a run (in the order of ``traj.labels``), from its constraint's
    kind: ``pos`` (m), ``rot`` (rad), ``joint`` (rad), ``jvel`` (rad/s), ``other`` (rows whose unit the
    package does not know: :class:`~safetyfilter.FunctionConstraint` and a user's own classes)."""
    from ..constraints import JointPositionLimits, JointVelocityLimits, OrientationCone, Sphere
    from ..constraints.cartesian import LinearPositionConstraint

    kinds = ((LinearPositionConstraint, "pos"), (Sphere, "pos"), (OrientationCone, "rot"),
             (JointPositionLimits, "joint"), (JointVelocityLimits, "jvel"))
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


def overshoot_by_group(traj) -> dict[str, dict[str, tuple[float, str]]]:
    """Per group of rows present in the run (:data:`ROW_GROUPS`), the deepest penetration and the row it comes
    from: ``{group: {"desired": (value, row), "actual": (value, row)}}``.

    ``value`` is ``max(0, max_k max_i h_i)`` over the group's rows, in the group's SI unit (m, rad, rad/s),
    on the desired (filtered) trajectory and on the tracking robot's; ``row`` is the label of the row that
    gives it (empty when no row of the group is ever violated, the value then 0).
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
    """(N, m) bool: steps with ``Phi >= 0`` (eq. (6)) and the step before each (where the law detects it)."""
    h, hdot = np.asarray(h, dtype=float), np.asarray(hdot, dtype=float)
    a = np.abs(np.asarray(gamma, dtype=float))
    near = h + np.maximum(hdot, 0.0) ** 2 / (2.0 * a) >= 0.0
    near[:-1] |= near[1:]
    return near


def contact_speed(h, hdot, gamma) -> np.ndarray:
    """Per row, the largest ``hdot`` near the boundary (see :func:`near_boundary`), 0 if never near."""
    near = near_boundary(h, hdot, gamma)
    return np.where(near, np.maximum(np.asarray(hdot, dtype=float), 0.0), 0.0).max(axis=0)


def trajectory_penetration_bound(traj) -> np.ndarray:
    """:func:`penetration_bound` of a run's rows, from its recorded ``h``, ``hdot``, ``z``, ``b`` and the rows'
    relative degrees."""
    return penetration_bound(traj.h, traj.hdot, traj.z, traj.gamma, traj.dt, traj.b, traj.relative_degree)


TRACKING_TOLERANCE = 1e-9
"""A tracking robot whose state is within this of the desired one (every field, max abs) tracks it exactly."""

LOOKBACK = 0.5
"""Seconds before a violation episode searched for the saturation that caused it (:func:`violation_episodes`)."""


def violation_episodes(traj, tolerance: float = VIOLATION_TOLERANCE, lookback: float = LOOKBACK) -> list[dict]:
    """The actual robot's violations, one entry per episode, each with the actuator saturation that caused it.

    An episode is a maximal run of steps with any row of ``h_actual`` above ``tolerance``. Its *window* starts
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
    """
    h = np.asarray(traj.h_actual, dtype=float)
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
