"""The results tables of docs/whole-arm.md, from a run of the ``whole-arm`` suite.

    safetyfilter bench --suite whole-arm --jobs 1 --format json --out DIR
    python docs/whole_arm_report.py DIR/whole-arm.json      # prints the markdown tables

Clearances are the bench rows' ``body_clearance_constraints`` and ``body_clearance_links`` (mm, least over the
run; negative: a penetration), penetration ``overshoot_body_mm``, time outside ``body_violation_time``.
"""

from __future__ import annotations

import json
import sys

OBSTACLE = {"panda-clutter": ("arm", "balls"), "panda-hand": ("arm", "hand")}


def _mm(x: float) -> str:
    return "0.00" if abs(x) < 5e-3 else f"{x:.2f}"


def table(rows: list[dict], scenario: str) -> list[str]:
    """The markdown table of one scenario's runs (one row per law).

    Parameters
    ----------
    rows : list of dict
        The bench's JSON rows.
    scenario : str
        The scenario's name.

    Returns
    -------
    list of str
        The table's lines.
    """
    key, word = OBSTACLE[scenario]
    runs = [r for r in rows if r["scenario"] == scenario]
    head = runs[0]
    out = [f"`{scenario}` ({head['n_rows']} rows, {head['body_rows']} of them body rows):", "",
           f"| law | {word} (mm) | table (mm) | self (mm) | least per link (mm) | penetration (mm) | time outside (s) "
           "| statuses | step median / p99 (us) |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in runs:
        con, links = r["body_clearance_constraints"], r["body_clearance_links"]
        link = min(links, key=links.get)
        out.append(f"| `{r['law']}` | {_mm(con[key])} | {_mm(con['table'])} | {_mm(con['self'])} | "
                   f"{_mm(links[link])} (`{link}`) | {r['overshoot_body_mm']:.3g} | {r['body_violation_time']:.3f} | "
                   f"{r['statuses']} | {r['step_us_median']:.0f} / {r['step_us_p99']:.0f} |")
    return out


def main(argv=None) -> int:
    path = (sys.argv[1:] if argv is None else argv)[0]
    rows = json.loads(open(path).read())["rows"]
    for scenario in OBSTACLE:
        print("\n".join(table(rows, scenario)))
        print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
