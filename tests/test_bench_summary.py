"""The default ``bench`` output a person reads: one summary table (switches, overshoot, violation time, step
time, flagged steps), every table titled with what it holds; the full tables with --full, --format or --out."""

import math
import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safetyfilter.harness import bench, report
from safetyfilter.harness.metrics import ROW_GROUPS
from tests.test_bench import SMALL, cli

GROUPS = [g for g in ROW_GROUPS if g != "other"]


def row(scenario="corner", law="reduced", backend="analytic", **values):
    out = {"scenario": scenario, "law": law, "backend": backend, "switches": 3, "violation_time": 0.1,
           "step_us_median": 12.5, "flagged": 4, "error": ""}
    out.update(values)
    return out


@settings(max_examples=100, deadline=None)
@given(st.lists(st.dictionaries(st.sampled_from(GROUPS), st.sampled_from([0.0, 0.0, 1e-4, 2.5, math.nan])),
                min_size=1, max_size=6))
def test_the_summary_shows_the_overshoot_of_exactly_the_groups_some_run_overshoots(per_run):
    rows = [row(**{bench.overshoot_columns(g)[0]: v for g, v in values.items()}) for values in per_run]
    cols, zero = bench.summary_columns(rows)
    present = {g for values in per_run for g in values}
    over = {g for values in per_run for g, v in values.items() if v > 0}
    assert [c for c in cols if c.startswith("overshoot_")] == [bench.overshoot_columns(g)[0] for g in GROUPS
                                                               if g in over]
    assert set(zero) == present - over
    assert cols[:3] == ["scenario", "law", "backend"] and cols[-3:] == ["violation_time", "step_us_median",
                                                                        "flagged"]
    text = bench.render(rows, {"machine": "m", "backend analytic": {"rcond": 1e-10}}, "table", full=False)
    flat = " ".join(text.split())
    parts = flat.count(bench.SUMMARY_TITLE)  # wider than the terminal's 120 characters: parts, keys repeated
    assert (parts == 1 or f"{bench.SUMMARY_TITLE} (1/{parts})" in flat) and "backend analytic:" not in text
    if len(over) <= 2:  # the default suite's case (position and orientation overshoot): one table
        assert parts == 1
    assert max(len(line) for line in text.splitlines()) <= report.TABLE_WIDTH
    for g in present - over:
        assert bench.overshoot_columns(g)[0] in text.split("Columns (")[1]  # named under the table


def test_one_table_by_default_every_table_with_full():
    rows = [row(overshoot_pos_mm=0.25, overshoot_rot_mrad=0.0, tv_u_lin=1.0, hfc_lin=1.0, intervention_lin=1.0),
            row(law="conventional", overshoot_pos_mm=0.0, overshoot_rot_mrad=0.0, error="RuntimeError: boom")]
    short = bench.render(rows, {}, "table", full=False)
    full = bench.render(rows, {}, "table")
    titles = list(bench.columns(rows))
    flat_short, flat_full = " ".join(short.split()), " ".join(full.split())  # titles wrap at the table's width
    assert not any(t in flat_short for t in titles) and all(t in flat_full for t in titles)
    assert bench.SUMMARY_TITLE in flat_short and bench.SUMMARY_TITLE not in flat_full
    assert "failed: corner conventional analytic: RuntimeError: boom" in short
    head = short.split("─")[0].splitlines()[-3:]  # the table's header lines (words wrap inside a column)
    assert re.search(r"time \[s\]", head[-1]) and re.search(r"\[steps\]", head[-1]) and "pos mm" in head[-1]
    for legend in ("overshoot_pos_mm [mm]: ", "violation_time [s]: ", "step_us_median [us]: ", "flagged [steps]: "):
        assert legend in short
    assert "Overshoot 0 in every run that has the rows, so not shown: overshoot_rot_mrad" in short
    # markdown, csv and json are always complete
    for fmt in ("markdown", "csv", "json"):
        assert bench.render(rows, {}, fmt, full=False) == bench.render(rows, {}, fmt)


def test_every_full_table_title_says_what_it_holds():
    rows = [row(overshoot_pos_mm=1.0, overshoot_joint_mrad=0.0, tv_u_lin=1.0, hfc_lin=1.0, intervention_lin=1.0,
                tv_u_joint=1.0, hfc_joint=1.0, intervention_joint=1.0)]
    titles = list(bench.columns(rows))
    assert len(titles) == 6
    for title in titles:
        assert title.endswith("per run (scenario x law x backend)") and len(title.split()) >= 6, title
    assert not {"command", "solver"} & set(titles)


def test_flagged_counts_the_steps_that_are_neither_ok_nor_corrected():
    _, cell = bench.run_cell("overconstrained", "reduced", "analytic", {"duration": 0.5})
    counts = dict(pair.rsplit(" ", 1) for pair in cell["statuses"].split(", "))
    assert cell["flagged"] == sum(int(n) for s, n in counts.items() if s not in ("ok", "corrected"))
    assert cell["flagged"] == cell["failures"] + cell["relaxed"] + cell["recovering"] > 0


@pytest.mark.slow
def test_the_default_table_is_one_table_and_full_is_every_table():
    short = cli("bench", *SMALL).stdout
    full = cli("bench", *SMALL, "--full").stdout
    assert re.findall(r"^summary, per run", short, re.M) == ["summary, per run"]
    assert "law reduced:" not in short and "law reduced:" in full  # the settings are in the full header
    assert "chattering and time outside the set" in full and "step time and statuses" in full
    assert len(short.splitlines()) < len(full.splitlines()) / 2
