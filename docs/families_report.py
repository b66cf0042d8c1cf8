"""The measured tables and figures of docs/families.md: the ``families`` suite and the stiff robot's check.

    python docs/families_report.py                 # the suite (--jobs 2), then the stiff-robot check
    python docs/families_report.py --jobs 1 --episodes 4 --laws conventional,reduced   # a smaller run

Writes docs/figures/families-<scenario>.png (chattering, overshoot and intervention, per group of inputs of one
unit, against each perturbation, per law, with 95 % intervals), benchmarks/results/families.json (the suite's
report: header, schema, every cell with its episodes) and the tables between the ``<!-- families:... -->``
markers of docs/families.md. The same suite from the command line: ``safetyfilter bench --suite families
--jobs 2``.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

import safetyfilter as sf  # noqa: E402
from safetyfilter.harness import bench  # noqa: E402
from safetyfilter.harness.report import format_value  # noqa: E402

FIGURES = ROOT / "docs" / "figures"
PAGE = ROOT / "docs" / "families.md"
RESULTS = ROOT / "benchmarks" / "results" / "families.json"
# a panel or a column per metric the scenario's rows have: the intervention per group of inputs of one unit
# (paper-exp: the Cartesian system's linear and angular accelerations; panda-box: the joints')
PANELS = (("switches", "chattering: switches", ""), ("overshoot_pos_mm", "overshoot, desired", "mm"),
          ("overshoot_actual_pos_mm", "overshoot, actual robot", "mm"),
          ("overshoot_actual_rot_mrad", "cone overshoot, actual robot", "mrad"),
          ("intervention_lin", "intervention |u - u_nom|, linear accelerations", "m/s^2"),
          ("intervention_rot", "intervention |u - u_nom|, angular accelerations", "rad/s^2"),
          ("intervention_joint", "intervention |u - u_nom|, joint accelerations", "rad/s^2"),
          ("unmet", "steps missing their bound", "steps"))
TABLE = ("switches", "overshoot_pos_mm", "overshoot_actual_pos_mm", "overshoot_actual_rot_mrad", "body_clearance_mm",
         "overshoot_body_mm", "overshoot_actual_body_mm", "intervention_lin", "intervention_rot", "intervention_joint",
         "unmet", "relaxed")


def run_suite(jobs: int, episodes: int | None, laws: list[str] | None) -> tuple[list[dict], dict, float]:
    suite = bench.suite("families")
    scen, law_list, backends = bench.resolve(suite, None, laws, None)
    cases = bench.expand(scen, law_list, backends, suite.perturbations, suite.durations)
    # --episodes: every scenario's count; else the suite's (fewer on the whole-arm scenarios)
    counts = [episodes or suite.episodes_for(c.scenario) for c in cases]
    t0 = time.perf_counter()
    rows = bench.run_grid(cases, jobs, None, None, episodes=counts)
    wall = time.perf_counter() - t0
    head = bench.header(cases, jobs, None, None, wall, episodes=dict(zip([c.scenario for c in cases], counts,
                                                                         strict=True)))
    return rows, head, wall


def cell(row: dict, key: str) -> str:
    mean, ci = row.get(f"{key}_mean"), row.get(f"{key}_ci95")
    if mean is None:
        return "-"
    return format_value(mean) + ("" if ci is None or np.isnan(ci) else f" ± {format_value(ci)}")


def tables(rows: list[dict]) -> str:
    out = []
    for scenario in dict.fromkeys(r["scenario"] for r in rows):
        mine = [r for r in rows if r["scenario"] == scenario]
        keys = [k for k in TABLE if any(f"{k}_mean" in r for r in mine)]
        out += [f"### {scenario}", "", "| law | perturbation | " + " | ".join(keys) + " |",
                "| --- | --- | " + " | ".join("---:" for _ in keys) + " |"]
        out += [f"| {r['law']} | {r['perturbation']} | " + " | ".join(cell(r, k) for k in keys) + " |" for r in mine]
        errors = [f"{r['law']} {r['perturbation']}: {r['error']}" for r in mine if r["error"]]
        out += [""] + ([f"Errors: {'; '.join(errors)}", ""] if errors else [])
    return "\n".join(out)


def paired(rows: list[dict], reference: str = "reduced", keys=("switches", "overshoot_pos_mm",
                                                                 "overshoot_actual_pos_mm")) -> str:
    """Per scenario and perturbation, each law minus ``reference`` on the same episodes (same seeds, so the
    person's pushes cancel): mean difference ± 95 % Student-t half-width of the paired differences."""
    from safetyfilter.harness.episodes import confidence95

    out = []
    for scenario in dict.fromkeys(r["scenario"] for r in rows):
        mine = [r for r in rows if r["scenario"] == scenario]
        ref = {r["perturbation"]: r for r in mine if r["law"] == reference}
        if not ref:
            continue
        out += [f"### {scenario}: law minus {reference}, paired by episode", "",
                "| law | perturbation | " + " | ".join(keys) + " |", "| --- | --- |" + " ---: |" * len(keys)]
        for r in mine:
            base = ref.get(r["perturbation"])
            if r["law"] == reference or base is None:
                continue
            cells = []
            for k in keys:
                a = [e.get(k, np.nan) for e in r["episodes"]]
                b = [e.get(k, np.nan) for e in base["episodes"]]
                mean, ci = confidence95(np.subtract(a, b, dtype=float))
                cells.append(format_value(mean) + ("" if np.isnan(ci) else f" ± {format_value(ci)}"))
            out.append(f"| {r['law']} | {r['perturbation']} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


def figures(rows: list[dict]) -> list[Path]:
    from matplotlib.figure import Figure

    paths = []
    for scenario in dict.fromkeys(r["scenario"] for r in rows):
        mine = [r for r in rows if r["scenario"] == scenario]
        laws = list(dict.fromkeys(r["law"] for r in mine))
        perts = list(dict.fromkeys(r["perturbation"] for r in mine))
        panels = [p for p in PANELS if any(f"{p[0]}_mean" in r for r in mine)]
        fig = Figure(figsize=(12, 3.2 * ((len(panels) + 1) // 2)), layout="constrained")
        axes = fig.subplots((len(panels) + 1) // 2, 2, squeeze=False).ravel()
        x = np.arange(len(perts))
        for ax, (key, title, unit) in zip(axes, panels, strict=False):
            for i, law in enumerate(laws):
                by = {r["perturbation"]: r for r in mine if r["law"] == law}
                mean = np.array([by[p].get(f"{key}_mean", np.nan) for p in perts], dtype=float)
                ci = np.array([by[p].get(f"{key}_ci95", np.nan) for p in perts], dtype=float)
                ax.errorbar(x + (i - (len(laws) - 1) / 2) * 0.12, mean, yerr=np.nan_to_num(ci), fmt="o",
                            capsize=3, label=law)
            ax.set_xticks(x, perts)
            ax.set_title(title)
            ax.set_ylabel(unit)
            ax.grid(alpha=0.3)
        for ax in axes[len(panels):]:
            ax.set_visible(False)
        axes[0].legend(fontsize=8)
        n = mine[0]["n_episodes"]
        fig.suptitle(f"{scenario}: laws under perturbations, qp:daqp, mean and 95 % interval over {n} episodes")
        path = FIGURES / f"families-{scenario}.png"
        fig.savefig(path, dpi=90)
        paths.append(path)
    return paths


def stiff_check(laws: list[str], seeds: int = 20) -> str:
    """The seed's section VI claims on paper-exp with the stiff robot, over ``seeds`` episodes per law: where the
    actual pose leaves the desired one, and whether its box violations beyond the desired trajectory's own come
    only after a saturation; the cone on the desired and the actual trajectory."""
    lines = ["| law | runs that saturate | runs whose actual pose left the desired one | ... first in a saturated "
             "step | box overshoot, desired, max (mm) | box overshoot, actual, max (mm) | steps the actual pose is "
             "past a face beyond the desired one | ... of them after a saturation | cone overshoot, desired / "
             "actual, max (mrad) |", "| --- |" + " ---: |" * 8]
    for law in laws:
        sat = left = first_sat = after = beyond_n = 0
        box_des = box_act = cone_des = cone_act = 0.0
        for seed in range(seeds):
            tr = sf.simulate(sf.scenarios.get("paper-exp", seed=seed, plant_kind="stiff"), law, "qp:daqp")
            box = [i for i, lab in enumerate(tr.labels) if lab.startswith("box")]
            cone = [i for i, lab in enumerate(tr.labels) if lab.startswith("cone")]
            same = np.all([np.all(tr.actual[f] == tr.desired[f], axis=1) for f in ("position", "quaternion",
                                                                                 "twist")], axis=0)
            sat += bool(tr.saturated.any())
            if not same.all():
                left += 1
                first_sat += bool(tr.saturated[int(np.argmin(same))])
            # past a face (h > 1e-9) and deeper than the desired pose at that step
            beyond = ((tr.h_actual[:, box] > 1e-9) & (tr.h_actual[:, box] > tr.h[:, box] + 1e-9)).any(axis=1)
            beyond_n += int(beyond.sum())
            after += int((beyond & (np.cumsum(tr.saturated) > 0)).sum())
            box_des, box_act = max(box_des, float(tr.h[:, box].max())), max(box_act, float(tr.h_actual[:, box].max()))
            cone_des = max(cone_des, float(tr.h[:, cone].max()))
            cone_act = max(cone_act, float(tr.h_actual[:, cone].max()))
        lines.append(f"| {law} | {sat} / {seeds} | {left} / {seeds} | {first_sat} / {left} | "
                     f"{max(box_des, 0) * 1e3:.3g} | {max(box_act, 0) * 1e3:.3g} | {beyond_n} | {after} | "
                     f"{max(cone_des, 0) * 1e3:.3g} / {max(cone_act, 0) * 1e3:.3g} |")
    return "\n".join(lines)


def replace_block(text: str, name: str, body: str) -> str:
    pattern = re.compile(rf"(<!-- families:{name} -->\n).*?(\n<!-- /families:{name} -->)", re.S)
    if not pattern.search(text):
        raise SystemExit(f"docs/families.md has no <!-- families:{name} --> block")
    return pattern.sub(lambda m: m.group(1) + body + m.group(2), text)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--episodes", type=int, help="episodes per cell (default: the suite's)")
    p.add_argument("--laws", help="comma-separated laws (default: the suite's)")
    p.add_argument("--stiff-seeds", type=int, default=20, help="episodes per law of the stiff-robot check")
    args = p.parse_args()
    laws = args.laws.split(",") if args.laws else None
    rows, head, wall = run_suite(args.jobs, args.episodes, laws)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(bench.render(rows, head, "json", title="safetyfilter bench: families"))
    paths = figures(rows)
    law_list = list(dict.fromkeys(r["law"] for r in rows))
    t0 = time.perf_counter()
    stiff = stiff_check(law_list, args.stiff_seeds)
    stiff_wall = time.perf_counter() - t0
    text = PAGE.read_text()
    runs = len(rows) * rows[0]["n_episodes"]
    text = replace_block(text, "tables", f"Measured {head['date']} on {head['machine']}: {runs} runs in "
                                         f"{wall:.0f} s with --jobs {args.jobs}.\n\n" + tables(rows)
                         + "\n" + paired(rows))
    text = replace_block(text, "stiff", f"{args.stiff_seeds} episodes (seeds 0-{args.stiff_seeds - 1}) per law, "
                                        f"6 s each, qp:daqp ({stiff_wall:.0f} s):\n\n" + stiff)
    PAGE.write_text(text)
    print(f"suite: {runs} runs in {wall:.1f} s (--jobs {args.jobs}); stiff check {stiff_wall:.1f} s")
    print("wrote " + ", ".join(str(q.relative_to(ROOT)) for q in [RESULTS, *paths, PAGE]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
