"""The bench's columns: every one has a unit and a meaning, none mixes metres and radians, each overshoot is tied
to the row that gives it, and the terminal table fits 120 columns."""

import csv
import io
import json
import types

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import safetyfilter as sf
from safetyfilter import bench, report
from safetyfilter.metrics import ROW_GROUPS, overshoot_by_group, overshoot_by_row, row_groups


def constraint_set():
    box = sf.CartesianBox(lower=[0.5, -0.2, -0.5], upper=[0.7, 0.4, -0.3], gamma=-18.0)
    cone = sf.OrientationCone(axis=[0, 0, 1], reference=[0, 0, 1], max_angle=0.15, gamma=-12.0)
    joints = sf.JointPositionLimits(lower=[-1.0, -2.0], upper=[1.0, 2.0], gamma=-5.0)
    speeds = sf.JointVelocityLimits(lower=[-2.0, -2.0], upper=[2.0, 2.0], gamma=-5.0)
    return sf.ConstraintSet([box, cone, joints, speeds])


CONS = constraint_set()
UNIT_OF = {"box": "m", "cone": "rad", "joints": "rad", "joint_velocity": "rad/s"}


def test_each_row_is_grouped_by_its_unit():
    traj = types.SimpleNamespace(constraints=CONS, labels=CONS.labels)
    groups = row_groups(traj)
    assert len(groups) == len(CONS.labels)
    for label, g in zip(CONS.labels, groups, strict=True):
        assert ROW_GROUPS[g][0] == UNIT_OF[label.split(".")[0]], label


@settings(deadline=None, max_examples=60)
@given(st.data())
def test_overshoot_by_group_is_the_deepest_row_of_that_unit_and_names_it(data):
    m, n = len(CONS.labels), data.draw(st.integers(1, 20))
    value = st.floats(-1.0, 1.0) | st.sampled_from([0.0, -0.0, 1e-12])
    h, h_actual = (data.draw(arrays(float, (n, m), elements=value)) for _ in range(2))
    traj = types.SimpleNamespace(constraints=CONS, labels=CONS.labels, h=h, h_actual=h_actual)
    groups, by_row = np.array(row_groups(traj)), overshoot_by_row(traj)
    out = overshoot_by_group(traj)
    assert set(out) == set(groups)
    for g, entry in out.items():
        rows = np.flatnonzero(groups == g)
        for k, (which, arr) in enumerate((("desired", h), ("actual", h_actual))):
            val, row = entry[which]
            assert val == max(0.0, arr[:, rows].max())
            if val > 0:
                assert row in [CONS.labels[i] for i in rows] and by_row[row][k] == val
            else:
                assert row == ""


@pytest.fixture(scope="module")
def report_rows():
    cases = bench.expand(["corner", "overconstrained", "panda-box"], ["conventional", "reduced"],
                         ["analytic", "qp:daqp"])
    return bench.run_grid(cases, jobs=1, duration=1.0)


@pytest.mark.slow
def test_no_column_mixes_units_and_each_overshoot_names_its_row(report_rows):
    for row in report_rows:
        assert row["error"] == "" and not set(bench.MIXED_UNITS) & set(row)
        groups = {g for g in ROW_GROUPS if bench.overshoot_columns(g)[0] in row}
        expected = {"corner": {"pos", "rot"}, "overconstrained": {"pos"}, "panda-box": {"pos", "rot", "joint",
                                                                                             "jvel"}}
        assert groups == expected[row["scenario"]]
        for g in groups:
            des, des_row, act, act_row = bench.overshoot_columns(g)
            scale = ROW_GROUPS[g][2]
            if row[des_row]:  # tied to a row of that group, whose own overshoot it is
                assert row["overshoot_rows"][row[des_row]] * scale == pytest.approx(row[des])
            else:
                assert row[des] == 0.0
            assert (row[act] > 0) == bool(row[act_row])
    # the PD robot lags past the faces: the actual overshoot of corner's box is millimetres, on a box row
    sim = [r for r in report_rows if r["scenario"] == "corner"]
    assert all(r["overshoot_actual_pos_row"].startswith("box.") and r["overshoot_actual_pos_mm"] > 0.1 for r in sim)


@pytest.mark.slow
def test_every_column_of_every_format_has_a_unit_and_a_meaning(report_rows, tmp_path):
    schema = bench.schema()
    keys = {k for r in report_rows for k in r}
    assert keys <= set(schema), keys - set(schema)
    head = {"date": "today"}
    data = json.loads(bench.render(report_rows, head, "json"))
    assert set(data["columns"]) == keys and all(v["meaning"] for v in data["columns"].values())
    assert data["header"] == head and len(data["rows"]) == len(report_rows)
    for fmt in ("table", "markdown"):
        text = bench.render(report_rows, head, fmt)
        for cols in bench.columns(report_rows).values():
            for c in cols:
                unit = f" [{schema[c]['unit']}]" if schema[c]["unit"] else ""
                assert f"{c}{unit}: {schema[c]['meaning']}" in text.replace("\n", " "), (fmt, c)
    table = bench.render(report_rows, head, "table")
    assert max(len(line) for line in table.splitlines()) <= report.TABLE_WIDTH
    paths = bench.write_outputs(report_rows, head, tmp_path, "x")
    assert tmp_path / "x.columns.csv" in paths
    sidecar = {r["column"]: r for r in csv.DictReader(io.StringIO((tmp_path / "x.columns.csv").read_text()))}
    header = next(csv.reader(io.StringIO((tmp_path / "x.csv").read_text())))
    assert set(header) == set(sidecar) and sidecar["overshoot_pos_mm"]["unit"] == "mm"


def test_the_help_says_where_the_columns_are_described(capsys):
    from safetyfilter.cli import main

    with pytest.raises(SystemExit):
        main(["bench", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "columns.csv" in text and "position rows in mm" in text and "'columns'" in text
