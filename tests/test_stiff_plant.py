"""The stiff position-controlled robot (``plant_kind="stiff"``) and the seed's section VI claims with it: the actual
pose leaves the desired one only under actuator saturation, and the orientation stays inside the cone."""

import numpy as np
import pytest
from hypothesis import Phase, given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter.harness.tracking import StiffCartesianPlant

SAME = ("position", "quaternion", "twist")


def _rows(traj, prefix):
    return [i for i, label in enumerate(traj.labels) if label.startswith(prefix)]


@pytest.mark.slow
@settings(max_examples=8, deadline=None, phases=(Phase.explicit, Phase.reuse, Phase.generate))
@given(seed=st.integers(0, 400), law=st.sampled_from(["conventional", "reduced", "discrete"]))
def test_the_stiff_robot_leaves_the_desired_pose_only_under_saturation(seed, law):
    traj = sf.simulate(sf.scenarios.get("paper-exp", seed=seed, plant_kind="stiff"), law, "qp:daqp")
    same = np.all([np.all(traj.actual[f] == traj.desired[f], axis=1) for f in SAME], axis=0)
    if same.all():
        assert not traj.saturated.any()
        assert np.allclose(traj.h_actual, traj.h, rtol=0, atol=1e-12)  # h_actual: vectorized, round-off apart
        return
    first = int(np.argmin(same))  # the first row where the actual state is not the desired one, bit for bit
    assert traj.saturated[first], "the actual pose left the desired one in a step without saturation"
    assert not traj.saturated[:first].any()
    assert np.allclose(traj.h_actual[:first], traj.h[:first], rtol=0, atol=1e-12)
    # a box violation of the actual pose beyond the desired one's happens only after a saturation
    box = _rows(traj, "box")
    beyond = (traj.h_actual[:, box] > traj.h[:, box].max(axis=0) + 1e-12).any(axis=1)
    assert (np.cumsum(traj.saturated)[beyond] > 0).all()
    # the orientation stays inside the cone as the desired one does: force saturation leaves rotation exact
    cone = _rows(traj, "cone")
    assert traj.h_actual[:, cone].max() <= max(traj.h[:, cone].max(), 0.0) + 1e-9


def test_without_saturation_the_stiff_robot_is_the_desired_trajectory():
    # limits no command reaches: the actual trajectory is the desired one, bit for bit, whatever the pushes
    sc = sf.scenarios.get("paper-exp", seed=3, plant_kind="stiff")
    sc = sc.replace(plant=StiffCartesianPlant(sc.dt, force_limit=1e6, torque_limit=1e6))
    traj = sf.simulate(sc, "reduced", "qp:daqp")
    assert not traj.saturated.any() and traj.torque_ratio.max() < 1.0
    for f in SAME:
        assert np.array_equal(traj.actual[f], traj.desired[f])


def test_the_pd_robot_yields_to_the_push_without_saturation():
    # the contrast the stiff robot is for: the compliant PD robot leaves the desired pose at once
    traj = sf.simulate(sf.scenarios.get("paper-exp", seed=0, duration=1.0), "reduced", "qp:daqp")
    assert not traj.saturated.any()
    assert not np.array_equal(traj.actual["position"], traj.desired["position"])


def test_stiff_plant_validation():
    with pytest.raises(ValueError, match="omega"):
        StiffCartesianPlant(1e-3, omega=600.0)
    with pytest.raises(ValueError, match="force_limit"):
        StiffCartesianPlant(1e-3, force_limit=0.0)
    with pytest.raises(TypeError, match="compensate_wrench"):
        StiffCartesianPlant(1e-3, compensate_wrench=1)
    p = StiffCartesianPlant(1e-3).with_physics(mass=6.0, inertia=0.12, viscous=12.0, rotational_viscous=0.24)
    assert p.describe()["mass"] == 5.0 and p.describe()["physics"]["mass"] == 6.0 and not p.exact_model
    with pytest.raises(ValueError, match="plant must be one of"):
        sf.scenarios.get("paper-exp", plant_kind="stif")
