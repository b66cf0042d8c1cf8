"""The scenarios at the limits of the closed form (14): overconstrained and saturation (issue 4)."""

import numpy as np
import pytest

import safetyfilter as sf


@pytest.fixture(scope="module")
def overconstrained_runs():
    return {b: sf.simulate(sf.scenarios.get("overconstrained"), law="reduced", backend=b)
            for b in ("analytic", "qp:daqp")}


def test_overconstrained_has_four_rows_active_with_three_translational_inputs(overconstrained_runs):
    traj = overconstrained_runs["analytic"]
    assert (traj.active.sum(axis=1) >= 4).sum() > 500
    assert np.linalg.matrix_rank(np.asarray(traj.constraints.constraints[0].S)) == 3


def test_analytic_reports_overconstrained_and_the_qp_holds_the_set(overconstrained_runs):
    ana, qp = (sf.evaluate(overconstrained_runs[b]) for b in ("analytic", "qp:daqp"))
    assert overconstrained_runs["analytic"].status_counts().get("overconstrained", 0) > 500
    assert ana["failures"] > 500 and qp["failures"] == 0
    four = overconstrained_runs["qp:daqp"].active.sum(axis=1) >= 4
    assert four.sum() > 500
    bound = sf.metrics.trajectory_penetration_bound(overconstrained_runs["qp:daqp"])
    assert qp["overshoot"] <= bound.max()


def test_saturation_relaxes_and_reports_the_violation():
    scenario = sf.scenarios.get("saturation")
    assert scenario.backend_options["slack_penalty"] > 0 and scenario.input_bounds[1].max() == 4.0
    traj = sf.simulate(scenario, law="reduced", backend="qp:daqp")
    m = sf.evaluate(traj)
    # relaxed while the bounds cannot brake in time, recovering (violated rows relaxed, strict priority) once out
    assert m["relaxed"] > 10 and m["relaxed"] + m["recovering"] > 50 and m["failures"] == 0
    relaxed = traj.status == sf.Status.RELAXED
    assert (traj.slack[relaxed].max(axis=1) > 0).all()  # the slack says by how much
    np.testing.assert_array_less(np.abs(traj.u), 4.0 + 1e-9)  # within the input bounds
    # the violation is measured, not hidden: about v^2/2 (1/4 - 1/18) at the contact speed
    v = traj.hdot[:, traj.row("box.x_max")].max()
    expected = v * v / 2 * (1 / 4.0 - 1 / 18.0)
    assert 0.5 * expected < m["overshoot"] < 1.5 * expected
    # the analytic backend cannot see the bound: its command is clipped on application, same penetration
    ana = sf.evaluate(sf.simulate(scenario, law="reduced", backend="analytic"))
    assert ana["overshoot"] == pytest.approx(m["overshoot"], rel=0.05)


def test_figures_draw_rows_that_are_neither_box_nor_cone(tmp_path):
    traj = sf.simulate(sf.scenarios.get("overconstrained", duration=0.6), law="reduced", backend="analytic")
    fig = sf.plotting.plot_run(traj, tmp_path / "pyramid.png")
    assert (tmp_path / "pyramid.png").stat().st_size > 10_000
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert sorted(lab for lab in labels if ": h [" in lab) == [f"pyramid.{i}: h [m]" for i in range(4)]  # per plane
