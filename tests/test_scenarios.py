"""What the seed's scenarios must show: chattering of (13), its reduction, penetration within the Euler bound."""

import numpy as np
import pytest

import safetyfilter as sf
from safetyfilter.metrics import trajectory_penetration_bound

BOUNDED_LAWS = ("conventional", "reduced", "discrete")  # the bound is derived for (13) and the corrected reduction


@pytest.fixture(scope="module")
def paper_sim():
    sc = sf.scenarios.get("paper-sim", plant_kind="perfect")
    return {law: sf.simulate(sc, law) for law in ("conventional", "reduced-paper", "reduced", "discrete")}


@pytest.fixture(scope="module")
def paper_exp():
    sc = sf.scenarios.get("paper-exp", plant_kind="perfect")
    return {law: sf.simulate(sc, law) for law in sf.LAW_NAMES}


@pytest.fixture(scope="module")
def corner():
    sc = sf.scenarios.get("corner", plant_kind="perfect")
    return {law: sf.simulate(sc, law) for law in sf.LAW_NAMES}


@pytest.mark.slow
def test_conventional_angle_row_takes_only_the_values_of_13(paper_sim):
    tr = paper_sim["conventional"]
    r = tr.row("cone.angle")
    z, z_nom = tr.z[:, r], tr.z_nom[:, r]
    gamma = tr.gamma[r]
    allowed = np.isclose(z, gamma, rtol=0, atol=1e-9) | (np.abs(z) < 1e-9) | np.isclose(z, z_nom, rtol=0, atol=1e-9)
    assert allowed.all()
    # on the boundary it alternates between the braking gamma and 0 (Fig. 8): chattering
    on = tr.active[:, r]
    assert np.isclose(z[on], gamma).sum() > 100 and (np.abs(z[on]) < 1e-9).sum() > 100
    assert sf.metrics.switches(tr.binding[:, r]) > 200


def test_the_pose_slides_along_the_x_boundaries_and_the_cone_for_seconds(paper_sim):
    tr = paper_sim["reduced"]
    T = tr.dt
    for label in ("box.x_min", "box.x_max", "cone.angle"):
        near = np.abs(tr.h[:, tr.row(label)]) < 1e-4
        assert near.sum() * T > 1.5, label


def test_corrected_reduction_cuts_chattering_without_more_overshoot(paper_sim):
    conv, red = (sf.evaluate(paper_sim[k]) for k in ("conventional", "reduced"))
    assert red["switches"] * 10 <= conv["switches"]
    assert red["tv_u"] <= 0.5 * conv["tv_u"]
    assert red["overshoot"] <= conv["overshoot"]
    paper = sf.evaluate(paper_sim["reduced-paper"])
    assert paper["switches"] > 10 * red["switches"]  # the printed (23) chatters: its missing case


def test_discrete_law_does_not_penetrate_the_box_rows_of_paper_sim(paper_sim):
    tr = paper_sim["discrete"]
    box = [tr.row("box.x_min"), tr.row("box.x_max")]
    assert tr.h[:, box].max() <= 1e-12


@pytest.mark.parametrize("which", ["paper_exp", "corner"])
def test_desired_penetration_stays_within_the_euler_bound(which, request):
    runs = request.getfixturevalue(which)
    contact = False
    for law in BOUNDED_LAWS:
        tr = runs[law]
        bound = trajectory_penetration_bound(tr)
        pen = np.maximum(tr.h.max(axis=0), 0.0)
        assert (pen <= bound).all(), (law, dict(zip(tr.labels, pen / np.maximum(bound, 1e-300), strict=True)))
        contact |= bool((pen > 0).any())
    assert contact  # the scenario does reach its boundaries


def test_corner_has_three_rows_binding_at_once(corner):
    for law in ("conventional", "reduced"):
        tr = corner[law]
        assert tr.active.sum(axis=1).max() >= 3
        assert sf.evaluate(tr)["failures"] == 0
    assert corner["reduced"].binding.sum(axis=1).max() == 3
