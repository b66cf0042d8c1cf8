"""The measured tables and figures of docs/scenarios.md.

    python docs/scenarios_report.py            # prints the markdown tables, writes docs/figures/*.png

Every number comes from ``sf.simulate`` + ``sf.evaluate`` with the analytic backend (14); the same runs one by
one: ``safetyfilter run SCENARIO --law LAW``. The command's metrics are taken per group of inputs of one unit
(``sf.metrics.command_by_group``): ``lin``, the linear accelerations (tv_u, hfc in m/s^3, intervention in m/s^2),
and ``rot``, the angular ones (rad/s^3, rad/s^2).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

import safetyfilter as sf  # noqa: E402
from safetyfilter.metrics import (  # noqa: E402
    command_by_group,
    contact_speed,
    overshoot_by_row,
    trajectory_penetration_bound,
)
from safetyfilter.plotting import plot_comparison, plot_run  # noqa: E402

FIGURES = ROOT / "docs" / "figures"
LAWS = sf.LAW_NAMES


def table(header: list[str], rows: list[list]) -> str:
    out = ["| " + " | ".join(header) + " |", "| " + " | ".join(["---"] + ["---:"] * (len(header) - 1)) + " |"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def lin_rot(traj, name: str, fmt: str) -> str:
    """``lin / rot`` of one of the command's metrics (each group of inputs in its own unit)."""
    c = command_by_group(traj)
    return f"{c['lin'][name]:{fmt}} / {c['rot'][name]:{fmt}}"


def paper_sim_table(runs) -> str:
    rows = []
    for law, tr in runs.items():
        m = sf.evaluate(tr)
        ov = overshoot_by_row(tr)
        x = max(ov["box.x_min"][0], ov["box.x_max"][0])
        xa = max(ov["box.x_min"][1], ov["box.x_max"][1])
        ang, anga = ov["cone.angle"]
        rows.append([law, m["switches"], lin_rot(tr, "tv_u", ".0f"), lin_rot(tr, "hfc", ".0f"), f"{1e3 * x:.3f}",
                     f"{np.rad2deg(ang) * 1e3:.1f}", f"{1e3 * xa:.2f}", f"{np.rad2deg(anga):.2f}",
                     f"{m['violation_time']:.3f}", lin_rot(tr, "intervention", ".2f")])
    return table(["law", "switches", "tv_u lin / rot", "hfc lin / rot", "overshoot x (mm)", "overshoot angle (mdeg)",
                  "actual x (mm)", "actual angle (deg)", "violation_time (s)", "intervention lin / rot"], rows)


def penetration_table(scenario: str, runs) -> str:
    rows = []
    for law, tr in runs.items():
        bound = trajectory_penetration_bound(tr)
        pen = np.maximum(tr.h.max(axis=0), 0.0)
        speed = contact_speed(tr.h, tr.hdot, tr.gamma)
        ratio = np.divide(pen, bound, out=np.where(pen > 0, np.inf, 0.0), where=bound > 0)
        box = [i for i, lab in enumerate(tr.labels) if lab.startswith("box.")]
        ib = box[int(np.argmax(pen[box]))]
        cone = tr.row("cone.angle")
        rows.append([law, tr.labels[ib].split(".")[1], f"{1e3 * pen[ib]:.4f}", f"{1e3 * bound[ib]:.4f}",
                     f"{1e3 * tr.dt * speed[ib]:.4f}", f"{np.rad2deg(pen[cone]) * 1e3:.2f}",
                     f"{np.rad2deg(bound[cone]) * 1e3:.2f}", f"{ratio.max():.2f}",
                     "yes" if ratio.max() <= 1 else "**no**"])
    return f"**{scenario}**\n\n" + table(
        ["law", "deepest box row", "its penetration (mm)", "its bound B (mm)", "T_A * contact speed (mm)",
         "cone penetration (mdeg)", "cone bound B (mdeg)", "max over rows of penetration / B", "within B"], rows)


def sensitivity_table() -> str:
    sc = sf.scenarios.get("paper-sim", plant_kind="perfect")
    tr = sf.simulate(sc, "conventional")
    conv = sf.evaluate(tr)
    rows = [["conventional", "-", conv["switches"], lin_rot(tr, "tv_u", ".0f"), f"{conv['overshoot']:.2e}"]]
    for key, values in (("n", (2, 3, 5, 10, 20, 50)), ("g", (0.0, 0.25, 0.5, 0.75, 1.0)),
                        ("gamma_min", (-30.0, -50.0, -100.0, -200.0, -1000.0))):
        for v in values:
            tr = sf.simulate(sc, "reduced", law_params={key: v})
            m = sf.evaluate(tr)
            rows.append(["reduced", f"{key} = {v:g}", m["switches"], lin_rot(tr, "tv_u", ".0f"),
                         f"{m['overshoot']:.2e}"])
    return table(["law", "parameter (others default)", "switches", "tv_u lin / rot", "overshoot"], rows)


def seeds_table(seeds=range(5)) -> str:
    rows = []
    for seed in seeds:
        sc = sf.scenarios.get("paper-exp", seed=seed, plant_kind="perfect")
        trs = {law: sf.simulate(sc, law) for law in LAWS}
        ms = {law: sf.evaluate(tr) for law, tr in trs.items()}
        rows.append([seed] + [f"{ms[law]['switches']} / {lin_rot(trs[law], 'tv_u', '.0f')} / "
                              f"{1e3 * ms[law]['overshoot']:.3f}" for law in LAWS])
    return table(["seed"] + [f"{law}: switches / tv_u lin / rot / overshoot (mm or mrad)" for law in LAWS], rows)


def overhead() -> str:
    """Simulation cost without the filter: the same loop with ``SafetyFilter.step`` replaced by a no-op that
    returns its (reused) result, so nominal, plant, recording and Euler step are all that is left."""
    import safetyfilter.sim as sim

    class NoFilter(sf.SafetyFilter):
        def step(self, state, u_nom, out=None):
            return self._result if out is None else out

    rows = []
    for plant in ("perfect", "pd"):
        sc = sf.scenarios.get("paper-sim", plant_kind=plant)
        m = sf.evaluate(sf.simulate(sc, "reduced"))
        real, sim.SafetyFilter = sim.SafetyFilter, NoFilter
        try:
            per_step, fixed = np.inf, np.inf
            for _ in range(3):
                t0 = time.perf_counter()
                sf.simulate(sc, "reduced")
                t1 = time.perf_counter()
                sf.simulate(sc, "reduced", duration=sc.dt)
                t2 = time.perf_counter()
                fixed = min(fixed, t2 - t1)
                per_step = min(per_step, (t1 - t0 - (t2 - t1)) / (sc.steps - 1))
        finally:
            sim.SafetyFilter = real
        rows.append([plant, f"{per_step * 1e6:.1f}", f"{fixed * 1e3:.1f}", f"{m['step_us_median']:.1f}",
                     f"{m['step_us_p99']:.1f}"])
    return table(["tracking robot", "loop without the filter (us/step)", "set-up and assembly (ms/run)",
                  "filter step median (us)", "filter step p99 (us)"], rows)


def bound_search(m: int = 20000, steps: int = 1500, seed: int = 7) -> str:
    """The Euler bound on 1-D rows: random admissible starts, nominal pushes of random size, all laws."""
    from safetyfilter.metrics import penetration_bound

    T, rng, rows = 1e-3, np.random.default_rng(seed), []
    for a in (18.0, 12.0):
        for law in LAWS:
            kernel = sf.make_law(law, dt=T).bind(np.full(m, -a), np.full(m, 2))
            h = -rng.uniform(0, 0.05, m) ** 1.5 * rng.uniform(0, 1, m)
            v = rng.uniform(-0.3, 1, m) * np.sqrt(2 * a * -h)
            Z = rng.uniform(0, 3, m) * a * rng.choice([0.1, 1], m)
            H, V, Zs = np.empty((steps, m)), np.empty((steps, m)), np.empty((steps, m))
            for k in range(steps):
                z = kernel.evaluate(h, v, Z * rng.uniform(-0.5, 1.0, m)).z
                H[k], V[k], Zs[k] = h, v, z
                h, v = h + T * v, v + T * z
            pen = np.maximum(H.max(axis=0), 0.0)
            ratio = pen / np.maximum(penetration_bound(H, V, Zs, np.full(m, -a), T), 1e-300)
            rows.append([law, f"{a:g}", m, f"{ratio.max():.3f}", int((ratio > 1).sum())])
    return table(["law", "abs(gamma)", "runs", "max penetration / B", "runs beyond B"], rows)


def main() -> None:
    FIGURES.mkdir(parents=True, exist_ok=True)
    sim = {law: sf.simulate("paper-sim", law) for law in LAWS}
    print("## paper-sim\n")
    print(paper_sim_table(sim), "\n")
    plot_comparison({k: sim[k] for k in ("conventional", "reduced")}, FIGURES / "paper-sim-conventional-vs-reduced.png",
                    title="paper-sim (Table I): conventional (13) vs corrected reduction",
                    only=("box.x", "cone.angle"))
    plot_run(sim["conventional"], FIGURES / "paper-sim-conventional.png")
    plot_run(sim["reduced"], FIGURES / "paper-sim-reduced.png")
    print("## penetration\n")
    for name in ("paper-exp", "corner"):
        runs = {law: sf.simulate(name, law) for law in LAWS}
        print(penetration_table(name, runs), "\n")
        if name == "paper-exp":
            plot_run(runs["reduced"], FIGURES / "paper-exp-reduced.png")
    print("## sensitivity (paper-sim)\n")
    print(sensitivity_table(), "\n")
    print("## paper-exp seeds\n")
    print(seeds_table(), "\n")
    print("## bound search (1-D)\n")
    print(bound_search(), "\n")
    print("## overhead\n")
    print(overhead())


if __name__ == "__main__":
    main()
