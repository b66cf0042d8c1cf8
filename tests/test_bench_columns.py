"""The bench's columns: every one has a unit and a meaning, none mixes metres and radians (the overshoot and the
largest miss of a bound per group of rows, the command's metrics per group of inputs), each overshoot is tied to the
row that gives it, and the terminal table fits 120 columns."""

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
from safetyfilter import bench, metrics, report
from safetyfilter.metrics import ROW_GROUPS, overshoot_by_group, overshoot_by_row, row_groups
from safetyfilter.systems import INPUT_GROUPS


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
            sub = arr[:, rows]  # h counts only above the rows' tolerance (1e-9 in their unit): 1e-12 is inside
            assert val == (sub[sub > 1e-9].max() if (sub > 1e-9).any() else 0.0)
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
        inputs = {g for g in INPUT_GROUPS if bench.command_columns(g)[0] in row}
        assert inputs == ({"joint"} if row["scenario"] == "panda-box" else {"lin", "rot"})
        assert {g for g in ROW_GROUPS if bench.max_unmet_column(g) in row} == groups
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


# --- the command per group of inputs ----------------------------------------------------------------------------

SINGLE_UNITS = {"", "s", "us", "steps", "mm", "mrad", "mrad/s", "m/s^2", "m/s^3", "rad/s^2", "rad/s^3"}
"""Every unit a bench column may have: one unit each (no sum of m and rad, no placeholder such as "SI")."""


def test_every_bench_column_has_a_single_unit():
    schema = bench.schema()
    bad = {k: v["unit"] for k, v in schema.items() if v["unit"] not in SINGLE_UNITS}
    assert not bad, bad
    assert not set(bench.MIXED_UNITS) & set(schema)  # evaluate's combined keys are no column of the bench
    for g, (unit, _) in INPUT_GROUPS.items():
        tv, hf, iv = bench.command_columns(g)
        assert schema[tv]["unit"] == schema[hf]["unit"] == bench.per_second(unit) and schema[iv]["unit"] == unit
        for c in (tv, hf, iv):  # the statistics of a summary of episodes keep the unit
            assert schema[f"{c}_mean"]["unit"] == schema[f"{c}_ci95"]["unit"] == schema[c]["unit"]
    assert (schema["tv_u_lin"]["unit"], schema["intervention_lin"]["unit"]) == ("m/s^3", "m/s^2")
    assert (schema["tv_u_rot"]["unit"], schema["intervention_rot"]["unit"]) == ("rad/s^3", "rad/s^2")
    assert (schema["hfc_joint"]["unit"], schema["intervention_joint"]["unit"]) == ("rad/s^3", "rad/s^2")
    assert schema["max_unmet_pos"]["unit"] == "m/s^2" and schema["max_unmet_rot"]["unit"] == "rad/s^2"


def test_per_second():
    assert [bench.per_second(u) for u in ("m/s^2", "rad/s^2", "rad/s", "m", "")] == [
        "m/s^3", "rad/s^3", "rad/s^2", "m/s", ""]


def test_the_systems_name_the_group_of_each_input():
    assert sf.CartesianSystem().input_groups == ("lin", "lin", "lin", "rot", "rot", "rot")
    assert set(sf.CartesianSystem.input_groups) <= set(INPUT_GROUPS)


def test_a_manipulator_groups_its_inputs_by_joint_kind():
    import pinocchio as pin

    model = pin.Model()
    parent = 0
    for name, joint in (("hinge", pin.JointModelRZ()), ("slide", pin.JointModelPX()),
                        ("ball", pin.JointModelSpherical()), ("hinge2", pin.JointModelRevoluteUnaligned(0, 1, 0))):
        parent = model.addJoint(parent, joint, pin.SE3.Identity(), name)
        model.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Identity())
    model.addFrame(pin.Frame("tip", parent, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    robot = sf.Manipulator(model, "tip")
    assert robot.input_groups == ("joint", "prismatic", "other", "other", "other", "joint")
    assert len(robot.input_groups) == robot.input_dim


def hand_run(u, u_nom, groups, dt=0.01):
    return types.SimpleNamespace(u=u, u_nom=u_nom, dt=dt, duration=len(u) * dt, input_groups=groups)


@settings(deadline=None, max_examples=40)
@given(st.data())
def test_command_by_group_is_each_metric_on_that_groups_inputs_only(data):
    n = data.draw(st.integers(2, 30))
    groups = tuple(data.draw(st.lists(st.sampled_from(list(INPUT_GROUPS)), min_size=1, max_size=7)))
    value = st.floats(-50.0, 50.0)
    u, u_nom = (data.draw(arrays(float, (n, len(groups)), elements=value)) for _ in range(2))
    run = hand_run(u, u_nom, groups)
    out = metrics.command_by_group(run)
    assert list(out) == [g for g in INPUT_GROUPS if g in groups]  # the groups present, in INPUT_GROUPS order
    for g, values in out.items():
        idx = [i for i, k in enumerate(groups) if k == g]
        assert values["tv_u"] == metrics.total_variation(u[:, idx], run.duration)
        assert values["hfc"] == metrics.hfc(u[:, idx], run.dt)
        assert values["intervention"] == metrics.intervention(u[:, idx], u_nom[:, idx])
    # the sums over inputs split into the groups' parts (a norm does not)
    assert sum(v["tv_u"] for v in out.values()) == pytest.approx(metrics.total_variation(u, run.duration))
    assert sum(v["hfc"] for v in out.values()) == pytest.approx(metrics.hfc(u, run.dt), abs=1e-9)


def test_input_groups_refuse_a_mislabelled_run():
    u = np.zeros((3, 2))
    assert metrics.input_groups(hand_run(u, u, None)) == ("other", "other")  # a system that does not say
    with pytest.raises(ValueError, match="name 3 inputs, its command has 2"):
        metrics.input_groups(hand_run(u, u, ("lin", "lin", "rot")))
    with pytest.raises(ValueError, match="unknown input groups"):
        metrics.input_groups(hand_run(u, u, ("lin", "angular")))


@settings(deadline=None, max_examples=40)
@given(st.data())
def test_max_unmet_by_group_is_the_largest_miss_of_that_units_rows(data):
    m, n = len(CONS.labels), data.draw(st.integers(1, 10))
    z, zhat = (data.draw(arrays(float, (n, m), elements=st.floats(-5.0, 5.0))) for _ in range(2))
    active = data.draw(arrays(bool, (n, m)))
    traj = types.SimpleNamespace(constraints=CONS, labels=CONS.labels, z=z, zhat=zhat, active=active)
    groups = np.array(row_groups(traj))
    out = metrics.max_unmet_by_group(traj)
    assert set(out) == set(groups)
    for g, v in out.items():
        idx = np.flatnonzero(groups == g)
        assert v == metrics.max_unmet(z[:, idx], zhat[:, idx], active[:, idx])
    assert max(out.values()) == metrics.max_unmet(z, zhat, active)


def test_a_cartesian_bench_row_measures_linear_and_angular_inputs_apart():
    traj, row = bench.run_cell("paper-sim", "conventional", "analytic", {"duration": 1.0})
    assert traj.input_groups == ("lin",) * 3 + ("rot",) * 3
    lin, rot = traj.u[:, :3], traj.u[:, 3:]

    def same(x):  # the same sums up to the order of the additions
        return pytest.approx(x, rel=1e-12, abs=0.0)

    assert row["tv_u_lin"] == same(metrics.total_variation(lin, traj.duration))
    assert row["tv_u_rot"] == same(metrics.total_variation(rot, traj.duration))
    assert row["hfc_lin"] == same(metrics.hfc(lin, traj.dt)) and row["hfc_rot"] == same(metrics.hfc(rot, traj.dt))
    assert row["intervention_lin"] == same(metrics.intervention(lin, traj.u_nom[:, :3]))
    assert row["intervention_rot"] == same(metrics.intervention(rot, traj.u_nom[:, 3:]))
    assert row["tv_u_lin"] > 0 and row["tv_u_rot"] > 0  # both parts move: the split is not vacuous
    combined = metrics.evaluate(traj)
    assert row["tv_u_lin"] + row["tv_u_rot"] == pytest.approx(combined["tv_u"])
    assert row["tv_u_lin"] != pytest.approx(combined["tv_u"])  # the old column added rad/s^3 to m/s^3
    assert not {k for k in row if k.endswith("_joint")}
    assert not set(bench.MIXED_UNITS) & set(row) and set(row) <= set(bench.schema())


def test_a_manipulator_bench_row_measures_its_joints():
    traj, row = bench.run_cell("panda-box", "reduced", "analytic", {"duration": 0.2})
    assert traj.input_groups == ("joint",) * 7
    assert row["tv_u_joint"] == pytest.approx(metrics.total_variation(traj.u, traj.duration), rel=1e-12)
    assert row["intervention_joint"] == pytest.approx(metrics.intervention(traj.u, traj.u_nom), rel=1e-12)
    assert not {k for k in row if k.endswith(("_lin", "_rot")) and k.startswith(("tv_u", "hfc", "intervention"))}


def test_the_tables_show_each_input_group_in_its_own_section():
    rows = [{"scenario": "a", "law": "l", "backend": "b", "switches": 1, "violation_time": 0.0, "tv_u_lin": 1.0,
             "hfc_lin": 2.0, "intervention_lin": 3.0, "tv_u_rot": 4.0, "hfc_rot": 5.0, "intervention_rot": 6.0},
            {"scenario": "p", "law": "l", "backend": "b", "switches": 1, "violation_time": 0.0, "tv_u_joint": 7.0,
             "hfc_joint": 8.0, "intervention_joint": 9.0}]
    sections = bench.columns(rows)
    per_group = {name: cols[3:] for name, cols in sections.items() if name.startswith("the command on")}
    assert list(per_group.values()) == [list(bench.command_columns(g)) for g in ("lin", "rot", "joint")]
    assert "[m/s^3, m/s^3, m/s^2]" in next(iter(per_group))
    first = next(iter(sections))
    assert first.startswith("chattering and time outside the set") and sections[first][3:] == ["switches",
                                                                                              "violation_time"]
    text = bench.render(rows, {}, "table")
    assert max(len(line) for line in text.splitlines()) <= report.TABLE_WIDTH
    assert "tv_u_lin [m/s^3]" in text and "intervention_joint [rad/s^2]" in text


def test_the_sweep_table_shows_the_groups_its_runs_have():
    from safetyfilter.harness.sweep import summary_columns

    cols = summary_columns([{"tv_u_rot": 1.0, "tv_u_lin": 1.0, "hfc_lin": 1.0}])
    assert cols == ["switches", "tv_u_lin", "hfc_lin", "tv_u_rot", "violation_time", "step_us_median", "failures"]
