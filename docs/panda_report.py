"""The measured tables and the figure of the panda-box section of docs/manipulators.md.

    python docs/panda_report.py            # prints the markdown tables, writes docs/figures/panda-box-reduced.png
    python docs/panda_report.py braking    # only the braking capacity of the box and cone rows (about 30 s)

Every run is ``sf.simulate(sf.scenarios.get("panda-box", ...), law, backend)``, with every installed backend
among ``analytic`` and ``qp:daqp``; one run by hand: ``safetyfilter run panda-box --law LAW --backend B``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

import safetyfilter as sf  # noqa: E402
from safetyfilter import metrics  # noqa: E402
from safetyfilter.plotting import plot_run  # noqa: E402
from safetyfilter.scenarios.panda import panda_box_tight_joints  # noqa: E402

FIGURES = ROOT / "docs" / "figures"
BACKENDS = [b for b in ("analytic", "qp:daqp") if b in sf.backend_names()]
GROUPS = {"box": "box.", "cone": "cone.", "joint position": "joints.", "joint velocity": "joint_velocity."}
UNITS = {"box": ("mm", 1e3), "cone": ("mrad", 1e3), "joint position": ("mrad", 1e3),
         "joint velocity": ("mrad/s", 1e3)}


def table(header: list[str], rows: list[list]) -> str:
    out = ["| " + " | ".join(header) + " |", "| " + " | ".join(["---"] + ["---:"] * (len(header) - 1)) + " |"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def tight_scenario():
    """As tests/test_panda_box.py: joint 0 within +-0.097 rad, velocity limits 0.275 / 0.71 rad/s, 1.5 s."""
    return panda_box_tight_joints(1.5)


def unrealized(tr) -> int:
    """Steps where a binding row's realized pseudo input brakes less than the law asked (the clipped command)."""
    return int((tr.binding & (tr.z > tr.z_law + 1e-9)).any(axis=1).sum())


def group_cells(tr) -> list[str]:
    """Per row group: penetration / bound (worst row of the group by the ratio), in the group's unit."""
    pen = np.maximum(tr.h.max(axis=0), 0.0)
    bound = metrics.trajectory_penetration_bound(tr)
    cells = []
    for group, prefix in GROUPS.items():
        idx = [i for i, lab in enumerate(tr.labels) if lab.startswith(prefix)]
        scale = UNITS[group][1]
        if not tr.active[:, idx].any() and not (pen[idx] > 0).any():
            cells.append("not reached")
            continue
        ratio = np.divide(pen[idx], bound[idx], out=np.where(pen[idx] > 0, np.inf, 0.0), where=bound[idx] > 0)
        i = idx[int(np.argmax(ratio))] if ratio.max() > 0 else idx[int(np.argmax(bound[idx]))]
        cells.append(f"{scale * pen[i]:.4f} / {scale * bound[i]:.4f} ({tr.labels[i].split('.')[1]})")
    return cells


def worst_ratio(tr) -> float:
    pen = np.maximum(tr.h.max(axis=0), 0.0)
    bound = metrics.trajectory_penetration_bound(tr)
    return float(np.max(np.divide(pen, bound, out=np.where(pen > 0, np.inf, 0.0), where=bound > 0)))


def law_table(runs: dict) -> str:
    rows = []
    for (law, backend), tr in runs.items():
        m = sf.evaluate(tr)
        rows.append([law, backend, *group_cells(tr), f"{worst_ratio(tr):.2f}", m["switches"], f"{m['tv_u']:.0f}",
                     unrealized(tr), m["failures"] + m["relaxed"]])
    header = ["law", "backend", *(f"{g} ({UNITS[g][0]})" for g in GROUPS), "max pen / B", "switches", "tv_u",
              "clipped braking steps", "failed / relaxed"]
    return table(header, rows)


def episodes_table(runs: dict) -> str:
    rows = []
    for (law, backend), tr in runs.items():
        if law not in ("reduced", "discrete"):
            continue
        for ep in metrics.violation_episodes(tr):
            unit, scale = ("mm", 1e3) if ep["worst"].startswith("box.") else ("mrad", 1e3)
            rows.append([law, backend, f"{ep['start']:.3f}-{ep['end']:.3f}", ep["worst"],
                         f"{scale * ep['max_violation']:.4f} {unit}", f"{scale * max(ep['desired_max'], 0):.4f} {unit}",
                         "yes" if ep["saturated"] else "no", ep["saturated_steps"], f"{ep['max_torque_ratio']:.2f}"])
    return table(["law", "backend", "t (s)", "worst row", "actual max", "desired max", "saturated", "sat. steps",
                  "max torque ratio"], rows)


def saturation_summary(tr) -> str:
    sat = tr.saturated
    idx = np.flatnonzero(sat)
    eps = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1) if idx.size else []
    spans = ", ".join(f"{e[0] * tr.dt:.2f}-{e[-1] * tr.dt:.2f} s (max {tr.torque_ratio[e].max():.2f})" for e in eps)
    return f"{int(sat.sum())} saturated steps ({sat.mean():.1%}) in {len(eps)} episodes: {spans}"


def euler_residuals(tr) -> str:
    """The manipulator rows' departure from the laws' Euler model, over the steps near their boundary (where
    the bound is made: ``metrics.near_boundary``)."""
    T = tr.dt
    rows = []
    for group in ("box", "cone"):
        idx = [i for i, lab in enumerate(tr.labels) if lab.startswith(GROUPS[group])]
        h, hd, z, b = tr.h[:, idx], tr.hdot[:, idx], tr.z[:, idx], tr.b[:, idx]
        near = metrics.near_boundary(h, hd, tr.gamma[idx])[:-1]
        model = h[:-1] + T * hd[:-1]
        second = np.abs(h[1:] - model)[near].max()  # the T^2 b / 2 term (iii) of the bound accounts for
        third = np.abs(h[1:] - model - 0.5 * T * T * b[:-1])[near].max()  # what the bound neglects
        rate = np.abs(hd[1:] - hd[:-1] - T * z[:-1])[near].max()
        rows.append([group, int(near.sum()), f"{second:.2e}", f"{0.5 * T * T * np.abs(b[:-1][near]).max():.2e}",
                     f"{third:.2e}", f"{rate:.2e}"])
    return table(["rows", "steps near", "max abs(h+ - h - T hdot)", "max T^2 abs(b) / 2",
                  "max abs(h+ - h - T hdot - T^2 b / 2)", "max abs(hdot+ - hdot - T z)"], rows)


def capability(tr) -> str:
    """The TCP deceleration the Panda can deliver along each box axis within its joint acceleration limits, over
    the configurations of the run: with every joint at its limit (an LP bound, what a QP with input bounds can
    use) and along the minimum-norm correction of a single row (what the analytic backend (14) applies)."""
    robot = sf.scenarios.get("panda-box").system
    lim = robot.acceleration_limit
    lp, mn = {ax: [] for ax in "xyz"}, {ax: [] for ax in "xyz"}
    for k in range(0, tr.steps, 25):
        J = robot.frame_jacobian(tr.desired["q"][k])
        for i, ax in enumerate("xyz"):
            a = J[i]
            lp[ax].append(float(np.abs(a) @ lim))
            mn[ax].append(float(np.min(lim * (a @ a) / np.maximum(np.abs(a), 1e-12))))
    rows = [[ax, f"{min(lp[ax]):.1f}-{max(lp[ax]):.1f}", f"{min(mn[ax]):.1f}-{max(mn[ax]):.1f}"] for ax in "xyz"]
    return table(["axis", "every joint at its limit (m/s^2)", "minimum-norm correction (m/s^2)"], rows)


def braking_table(step: int = 5) -> str:
    """``sf.braking_capacity`` of the box and cone rows over the states of the default panda-box run (reduced
    law, ``qp:daqp`` with the joint acceleration limits as input bounds), every ``step``-th step: the strongest
    braking ``min_u A_i u + b_i`` the bounds deliver (``b`` includes the drift ``G Jdot qd`` and the curvature),
    against each row's ``gamma``."""
    sc = sf.scenarios.get("panda-box")
    tr = sf.simulate(sc, "reduced", "qp:daqp")
    filt = sf.SafetyFilter(sc.constraints, law=sf.make_law("reduced", dt=sc.dt),
                           backend=sf.backend("qp:daqp", u_min=sc.input_bounds[0], u_max=sc.input_bounds[1]),
                           system=sc.system)
    idx = [i for i, lab in enumerate(filt.labels) if lab.startswith(("box.", "cone."))]
    caps = np.array([sf.braking_capacity(filt, sf.JointState(tr.desired["q"][k], tr.desired["v"][k])).capacity[idx]
                     for k in range(0, tr.steps, step)])
    gamma = filt.constraints.gamma[idx]
    cone = next(con for con in sc.constraints if isinstance(con, sf.OrientationCone))
    active = tr.active[::step]
    rows = []
    for j, i in enumerate(idx):
        c = caps[:, j]
        moved = c != 0.0  # exactly 0 only where no input moves the row (A_i = 0, b_i = 0: the cone on its axis)
        p = np.percentile(c[moved], [50, 99, 100])  # the weakest braking is the largest (least negative) value
        short = moved & (c > gamma[j])
        alpha = np.rad2deg(tr.h[::step, i][short] + cone.max_angle) if filt.labels[i] == "cone.angle" else []
        where = f" (alpha {', '.join(f'{a:.2f}' for a in alpha)} deg)" if len(alpha) else ""
        rows.append([filt.labels[i], f"{gamma[j]:g}", f"{c[moved].min():.2f}", f"{p[0]:.2f}", f"{p[1]:.2f}",
                     f"{p[2]:.2f}", f"{int(short.sum())}{where}", str(int((short & active[:, i]).sum())),
                     str(int((~moved).sum()))])
    return table(["row", "gamma", "strongest (m/s^2, rad/s^2)", "median", "99th percentile", "weakest",
                  f"states short of gamma (of {len(caps)})", "short while active", "states with A_i = 0"], rows)


def wall_times(repeat: int = 3) -> str:
    rows = []
    for backend in BACKENDS:
        for law in sf.LAW_NAMES:
            best = []
            for _ in range(repeat):
                sc = sf.scenarios.get("panda-box")
                t0 = time.perf_counter()
                tr = sf.simulate(sc, law, backend)
                best.append(time.perf_counter() - t0)
            m = sf.evaluate(tr)
            rows.append([law, backend, f"{min(best):.2f}", f"{np.median(best):.2f}", f"{m['step_us_median']:.0f}",
                         f"{m['step_us_p99']:.0f}", f"{1e6 * min(best) / tr.steps:.0f}"])
    return table(["law", "backend", "run wall time, best (s)", "median (s)", "step_us_median", "step_us_p99",
                  "us per simulated step"], rows)


def main() -> None:
    runs = {(law, backend): sf.simulate(sf.scenarios.get("panda-box"), law, backend)
            for backend in BACKENDS for law in sf.LAW_NAMES}
    print("### panda-box (seed 36, 5 s): penetration / Euler bound per row group\n")
    print(law_table(runs))
    red = runs[("reduced", "analytic")]
    print(f"\nsaturation (reduced, analytic): {saturation_summary(red)}")
    print("\n### the actual robot's violation episodes\n")
    print(episodes_table(runs))
    print("\n### the seed's gamma_cart = -18 on the Panda\n")
    strong = {(law, backend): sf.simulate(sf.scenarios.get("panda-box", gamma_cart=-18.0), law, backend)
              for backend in BACKENDS for law in ("conventional", "reduced", "discrete")}
    print(law_table(strong))
    print("\n### TCP deceleration available within the acceleration limits (over the run)\n")
    print(capability(red))
    print("\n### joint rows reached (tight joint limits, 1.5 s)\n")
    tight = tight_scenario()
    print(law_table({(law, backend): sf.simulate(tight, law, backend)
                     for backend in BACKENDS for law in sf.LAW_NAMES}))
    print("\n### the Euler model on manipulator rows (reduced, analytic)\n")
    print(euler_residuals(red))
    print("\n### wall time of one run (5000 steps)\n")
    print(wall_times())
    FIGURES.mkdir(exist_ok=True)
    plot_run(red, FIGURES / "panda-box-reduced.png",
             title="panda-box: corrected reduction, analytic backend (seed 36): box, cone, actuators and joint rows")
    print(f"\nwrote {FIGURES / 'panda-box-reduced.png'}")


if __name__ == "__main__":
    if sys.argv[1:] == ["braking"]:
        print(braking_table())
    else:
        main()
