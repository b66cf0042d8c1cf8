"""Figures of runs: one panel pair per constrained quantity; comparison columns; labels and legends a reader
understands."""

import re

import pytest

import safetyfilter as sf
from safetyfilter import bench
from safetyfilter.plotting import plot_comparison, plot_run

UNIT = re.compile(r"\[[^\]]+\]$")


def legend_labels(fig) -> list[str]:
    return [t.get_text() for legend in fig.legends for t in legend.get_texts()]


def assert_readable(fig):
    """Every y-label ends in a unit; no legend sits inside an axes (over data); one figure legend names the
    bounds with the lines."""
    for ax in fig.axes:
        assert UNIT.search(ax.get_ylabel()), ax.get_ylabel()
        assert ax.get_legend() is None, f"a legend inside the axes of {ax.get_ylabel()!r}"
    labels = legend_labels(fig)
    assert len(labels) == len(set(labels)) and "bound" in labels, labels


def test_plot_run_draws_each_quantity_beside_its_pseudo_input(tmp_path):
    tr = sf.simulate(sf.scenarios.get("paper-exp", duration=0.3), "reduced")
    fig = plot_run(tr, tmp_path / "exp.png")
    assert len(fig.axes) == 2 * 4  # x, y, z and the angle, each with its pseudo input
    assert (tmp_path / "exp.png").stat().st_size > 10_000
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert "cone angle [deg]" in labels and "angle acceleration z [rad/s^2]" in labels
    assert "box x position [m]" in labels and "x acceleration [m/s^2]" in labels
    assert_readable(fig)
    assert {"desired (filtered)", "actual robot", "nominal", "applied (desired)"} <= set(legend_labels(fig))


def test_plot_comparison_has_a_column_per_run():
    sc = sf.scenarios.get("paper-sim", duration=0.3, plant_kind="perfect")
    runs = {law: sf.simulate(sc, law) for law in ("conventional", "reduced")}
    fig = plot_comparison(runs, only=("box.x", "cone.angle"))
    assert len(fig.axes) == 2 * 2 * 2
    assert [ax.get_title() for ax in fig.axes[:2]] == ["conventional", "reduced"]
    assert_readable(fig)


def test_rows_of_other_shapes_name_their_unit():
    tr = sf.simulate(sf.scenarios.get("overconstrained", duration=0.2), "reduced", backend="qp:daqp")
    fig = plot_run(tr)
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert "pyramid.0: h [m]" in labels and "pyramid.0: z = h_dd [m/s^2]" in labels
    assert_readable(fig)


def test_manipulator_figures_are_readable_too():
    fig = plot_run(sf.simulate(sf.scenarios.get("panda-box", duration=0.2), "reduced"))
    assert_readable(fig)
    assert {"max torque ratio", "joint position rows, desired", "joint velocity rows, actual robot"} <= set(
        legend_labels(fig))


@pytest.mark.parametrize("scenario", bench.QP_FIGURES)
def test_the_figures_of_qp_scenarios_show_a_qp_backend(scenario):
    """overconstrained and saturation exist for what only a QP does: their figure must not be the analytic one,
    whatever the order of the selected backends."""
    assert bench.figure_backend(scenario, ["analytic", "qp:osqp", "qp:daqp"]) == ("qp:daqp", "")
    assert bench.figure_backend(scenario, ["analytic", "qp:osqp"]) == ("qp:osqp", "")
    backend, note = bench.figure_backend(scenario, ["analytic"])
    assert backend == "analytic" and "no QP backend selected" in note  # said, not silent
    assert bench.figure_backend("paper-sim", ["analytic", "qp:daqp"]) == ("analytic", "")
