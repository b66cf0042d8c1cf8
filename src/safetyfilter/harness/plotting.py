"""Figures of runs, as the seed's Figs. 4-9: each constrained coordinate and angle with its bounds, desired and
actual, beside its pseudo input (the nominal and the applied one of the desired trajectory, and the actual
robot's, by finite differences). On a manipulator (joint state) the frame's coordinates are read from the box
rows themselves (``x = x_max + h`` or ``x_min - h``), and a last row shows the actuators' load (the largest
torque ratio, saturated above 1) beside the joint rows' closest approach to their limits.

Every y-label names the quantity and its unit; one legend below the axes names every line (bounds included),
so that no legend covers data. Uses matplotlib's object API (no pyplot, no display needed): functions return a
``Figure`` and save it when given a path.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..constraints import CartesianBox, JointPositionLimits, JointVelocityLimits, OrientationCone
from .metrics import ROW_GROUPS, row_groups

_AXES = "xyz"


def _quantities(traj) -> list[dict]:
    """What to draw for a run: every box axis with a finite bound, every orientation cone."""
    out = []
    cons = traj.constraints
    if cons is None:
        return out
    groups = row_groups(traj)
    for con in cons:
        if isinstance(con, CartesianBox):
            for i, ax in enumerate(_AXES):
                lo, hi = float(con.lower[i]), float(con.upper[i])
                if not (np.isfinite(lo) or np.isfinite(hi)):
                    continue
                rows = [traj.row(f"{con.name}.{ax}_{end}") for end, b in (("min", lo), ("max", hi)) if np.isfinite(b)]
                out.append({"kind": "position", "axis": i, "label": f"{con.name} {ax} position [m]", "bounds": (lo, hi),
                            "rows": rows, "name": f"{con.name}.{ax}"})
        elif isinstance(con, OrientationCone):
            row = traj.row(f"{con.name}.angle")
            out.append({"kind": "angle", "label": f"{con.name} angle [deg]",
                        "bounds": (None, np.rad2deg(con.max_angle)),
                        "rows": [row], "name": f"{con.name}.angle", "max_angle": con.max_angle})
        elif con.space == "task":  # half-spaces, spheres, a user's rows: h itself against its bound 0
            for label in con.labels:
                r = traj.row(label)
                unit = ROW_GROUPS[groups[r]][0] or "row unit"
                out.append({"kind": "row", "label": f"{label}: h [{unit}]", "bounds": (None, 0.0),
                            "rows": [r], "name": label, "unit": unit})
    joints = {"position": [], "velocity": []}
    for con in cons:
        if isinstance(con, (JointPositionLimits, JointVelocityLimits)):
            kind = "position" if isinstance(con, JointPositionLimits) else "velocity"
            joints[kind] += [traj.row(lab) for lab in con.labels]
    ratio = getattr(traj, "torque_ratio", None)
    has_ratio = ratio is not None and np.isfinite(ratio).any()
    if has_ratio or joints["position"] or joints["velocity"]:
        out.append({"kind": "actuators", "name": "actuators", "joints": joints, "ratio": has_ratio,
                    "draw": (_draw_torque, _draw_joints)})
    return out


def _box_rows(traj, q) -> tuple[int | None, int | None]:
    """The (min, max) rows of a box axis, ``None`` where that bound is infinite."""
    lo, hi = q["bounds"]
    rows = iter(q["rows"])
    return (next(rows) if np.isfinite(lo) else None), (next(rows) if np.isfinite(hi) else None)


def _from_rows(traj, q, h) -> np.ndarray:
    """A box coordinate from its rows: ``x = x_max + h_max`` (or ``x_min - h_min``)."""
    lo_row, hi_row = _box_rows(traj, q)
    lo, hi = q["bounds"]
    return hi + h[:, hi_row] if hi_row is not None else lo - h[:, lo_row]


def _values(traj, q) -> tuple[np.ndarray, np.ndarray]:
    if q["kind"] == "position":
        if "position" not in traj.desired:  # a manipulator: the frame's coordinate from its rows
            return _from_rows(traj, q, traj.h), _from_rows(traj, q, traj.h_actual)
        return traj.desired["position"][:, q["axis"]], traj.actual["position"][:, q["axis"]]
    r = q["rows"][0]
    if q["kind"] == "row":
        return traj.h[:, r], traj.h_actual[:, r]
    return np.rad2deg(traj.h[:, r] + q["max_angle"]), np.rad2deg(traj.h_actual[:, r] + q["max_angle"])


def _pseudo(traj, q) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """Nominal and applied pseudo input of the desired trajectory, and the actual robot's (finite differences)."""
    dt = traj.dt
    if q["kind"] == "position" and "velocity" in traj.actual:
        i = q["axis"]
        actual = np.diff(traj.actual["velocity"][:, i], append=np.nan) / dt
        return traj.u_nom[:, i], traj.u[:, i], actual, f"{_AXES[i]} acceleration [m/s^2]"
    if q["kind"] == "position":  # a manipulator: the rows' pseudo inputs are the frame's acceleration (+-)
        lo_row, hi_row = _box_rows(traj, q)
        r, sign = (hi_row, 1.0) if hi_row is not None else (lo_row, -1.0)
        h, label = sign * traj.h_actual[:, r], f"{_AXES[q['axis']]} acceleration [m/s^2]"
        nominal, applied = sign * traj.z_nom[:, r], sign * traj.z[:, r]
    else:
        r = q["rows"][0]
        h = traj.h_actual[:, r]
        label = ("angle acceleration z [rad/s^2]" if q["kind"] == "angle"
                 else f"{q['name']}: z = h_dd [{q['unit']}/s^2]")
        nominal, applied = traj.z_nom[:, r], traj.z[:, r]
    actual = np.full_like(h, np.nan)
    actual[1:-1] = (h[2:] - 2.0 * h[1:-1] + h[:-2]) / (dt * dt)
    return nominal, applied, actual, label


BOUND_STYLE = {"color": "tab:red", "lw": 0.8, "ls": ":"}
"""Line style of the bounds (matplotlib keyword arguments)."""
ACTUAL_STYLE = {"color": "0.15", "lw": 0.7, "ls": "--", "alpha": 0.8}
"""Line style of the actual (tracking) robot's curves."""


def _draw_value(ax, traj, q) -> None:
    des, act = _values(traj, q)
    ax.plot(traj.t, act, label="actual robot", **ACTUAL_STYLE)
    ax.plot(traj.t, des, color="tab:green", lw=1.2, label="desired (filtered)")
    for b in q["bounds"]:
        if b is not None and np.isfinite(b):
            ax.axhline(b, label="bound", **BOUND_STYLE)
    ax.set_ylabel(q["label"])


def _draw_pseudo(ax, traj, q) -> None:
    nom, app, actual, label = _pseudo(traj, q)
    ax.plot(traj.t, nom, color="tab:blue", lw=0.8, alpha=0.7, label="nominal")
    ax.plot(traj.t, app, color="tab:orange", lw=0.9, label="applied (desired)")
    if traj.actual is not traj.desired:
        ax.plot(traj.t, actual, label="actual robot", **ACTUAL_STYLE)
    ax.set_ylabel(label)


def _draw_torque(ax, traj, q) -> None:
    """The plant's largest torque ratio ``max_i |tau_cmd_i| / tau_max_i``; saturated above 1 (shaded)."""
    if q["ratio"]:
        ax.plot(traj.t, traj.torque_ratio, color="tab:purple", lw=0.9, label="max torque ratio")
        ax.axhline(1.0, label="bound", **BOUND_STYLE)
        sat = np.asarray(traj.saturated, dtype=bool)
        if sat.any():
            top = max(1.0, float(np.nanmax(traj.torque_ratio)))
            ax.fill_between(traj.t, 0.0, top, where=sat, color="tab:red", alpha=0.15, lw=0, label="saturated")
        ax.set_ylim(bottom=0.0)
    ax.set_ylabel("max |tau| / tau_max [ratio]")


def _draw_joints(ax, traj, q) -> None:
    """The joint rows' closest approach: ``max_i h_i`` over the position rows (rad) and the velocity rows
    (rad/s), desired (solid) and actual (dashed); 0 is a limit."""
    units = []
    for kind, color in (("position", "tab:green"), ("velocity", "tab:blue")):
        rows = q["joints"][kind]
        if not rows:
            continue
        unit = "rad" if kind == "position" else "rad/s"
        units.append(unit)
        ax.plot(traj.t, traj.h_actual[:, rows].max(axis=1), color=color, lw=0.8, ls="--", alpha=0.7,
                label=f"joint {kind} rows, actual robot")
        ax.plot(traj.t, traj.h[:, rows].max(axis=1), color=color, lw=1.1, label=f"joint {kind} rows, desired")
    ax.axhline(0.0, label="bound", **BOUND_STYLE)
    ax.set_ylabel(f"max h of joint rows [{', '.join(units)}]")


def _figure_legend(fig) -> None:
    """One legend for the whole figure, below the axes (never over data): every label once."""
    seen = {}
    for ax in fig.axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(label, handle)
    if seen:
        fig.legend(list(seen.values()), list(seen), loc="outside lower center", ncols=min(len(seen), 6),
                   fontsize=8, frameon=False)


def _title(traj) -> str:
    m = traj.meta
    return f"{m.get('scenario', '?')}: law {m.get('law', '?')}, backend {m.get('backend', '?')}"


def plot_run(traj, path: str | Path | None = None, title: str | None = None):
    """One run: a row per constrained quantity, its value (desired, actual, bounds) beside its pseudo input
    (nominal and applied). Saves to ``path`` if given; returns the figure.

    The rows drawn: every box axis with a finite bound, every orientation cone, every other task row (its
    ``h``), and on a manipulator the actuators' load beside the joint rows.

    Parameters
    ----------
    traj : safetyfilter.harness.Trajectory
        A run.
    path : str or pathlib.Path, optional
        Where to save the figure (its extension picks the file type).
    title : str, optional
        The figure's title; default ``"<scenario>: law <law>, backend <backend>"`` from ``traj.meta``.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        The run has nothing to draw (no constraints recorded, or none of the kinds above).
    """
    from matplotlib.figure import Figure

    qs = _quantities(traj)
    if not qs:
        raise ValueError("the run has no box or cone rows to draw")
    fig = Figure(figsize=(11, 2.3 * len(qs) + 0.6), layout="constrained")
    axes = fig.subplots(len(qs), 2, sharex=True, squeeze=False)
    for i, q in enumerate(qs):
        left, right = q.get("draw", (_draw_value, _draw_pseudo))
        left(axes[i, 0], traj, q)
        right(axes[i, 1], traj, q)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(title or _title(traj))
    _figure_legend(fig)
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig


def plot_comparison(runs: Mapping[str, object], path: str | Path | None = None, title: str | None = None,
                    only: tuple[str, ...] | None = None):
    """Runs side by side (a column per run, e.g. per law): each quantity and its pseudo input in rows.
    ``only`` restricts to quantities by name (``"box.x"``, ``"cone.angle"``).

    Parameters
    ----------
    runs : dict
        Column title to :class:`~safetyfilter.harness.Trajectory`, in column order; the quantities are those of
        the first run (the runs should share their constraints).
    path : str or pathlib.Path, optional
        Where to save the figure.
    title : str, optional
        The figure's title (none by default).
    only : tuple of str, optional
        Names of the quantities to draw (``"box.x"``, ``"cone.angle"``, a row label, ``"actuators"``).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        No run; no quantity to draw (also when ``only`` names none of the first run's).
    """
    from matplotlib.figure import Figure

    runs = dict(runs)
    if not runs:
        raise ValueError("plot_comparison needs at least one run")
    first = next(iter(runs.values()))
    qs = [q for q in _quantities(first) if only is None or q["name"] in only]
    fig = Figure(figsize=(5.2 * len(runs), 1.9 * 2 * len(qs) + 0.7), layout="constrained")
    axes = fig.subplots(2 * len(qs), len(runs), sharex=True, squeeze=False)
    for j, (name, traj) in enumerate(runs.items()):
        for i, q in enumerate(qs):
            top, bottom = q.get("draw", (_draw_value, _draw_pseudo))
            top(axes[2 * i, j], traj, q)
            bottom(axes[2 * i + 1, j], traj, q)
        axes[0, j].set_title(name)
        axes[-1, j].set_xlabel("t [s]")
    # one y range per row, so the columns compare at a glance
    for i in range(axes.shape[0]):
        lo = min(ax.get_ylim()[0] for ax in axes[i])
        hi = max(ax.get_ylim()[1] for ax in axes[i])
        for ax in axes[i]:
            ax.set_ylim(lo, hi)
    if title:
        fig.suptitle(title)
    _figure_legend(fig)
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig
