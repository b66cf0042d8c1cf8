"""Property: from admissible starts under bounded random pushes and twists, the desired trajectory on the
paper-exp set never penetrates beyond the Euler bound (conventional law and corrected reduction)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter.control import FixedPose, PerfectTracking, RandomPushes
from safetyfilter.metrics import trajectory_penetration_bound
from safetyfilter.rotations import quat_exp
from safetyfilter.scenarios import paper

T = 1e-3
LOWER, UPPER = np.array(paper.EXPERIMENT_BOX["lower"]), np.array(paper.EXPERIMENT_BOX["upper"])


def admissible_start(u_pos, tilt, tilt_dir, spin, v_dir, speed, w_dir, rate):
    """A state with Phi <= 0 on every row: inside the box and cone, velocity scaled so that it can stop."""
    cons = paper.experiment_constraints()
    p = LOWER + np.asarray(u_pos) * (UPPER - LOWER)
    axis = np.array([np.cos(tilt_dir), 0.0, np.sin(tilt_dir)])  # tilting the y axis: rotate about x-z
    q = quat_exp(axis * tilt * np.deg2rad(9.0) + np.array([0.0, spin, 0.0]))
    v, w = np.asarray(v_dir) * speed, np.asarray(w_dir) * rate
    state = sf.CartesianState(p, q, v, w)
    rows = cons.evaluate_state(sf.CartesianSystem(T), state)
    a = -cons.gamma
    # scale the twist so that h + hdot^2 / (2a) <= 0 on every row approaching its boundary
    moving = rows.hdot > 1e-12
    scale = 1.0
    if moving.any():
        scale = min(1.0, float(np.min(np.sqrt(2 * a[moving] * -rows.h[moving]) / rows.hdot[moving])) * 0.999)
    state.twist[:] *= scale
    return cons, state


unit3 = st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: np.linalg.norm(v) > 1e-3).map(
    lambda v: np.asarray(v) / np.linalg.norm(v))


# near a face often (where penetration happens), at speeds that are then scaled to the edge of the set
coordinate = st.one_of(st.floats(0.0, 1.0), st.sampled_from([0.03, 0.97]))


@pytest.mark.slow
@settings(max_examples=25, deadline=None)
@given(u_pos=st.tuples(*[coordinate] * 3), tilt=st.floats(0.0, 0.99), tilt_dir=st.floats(0, 2 * np.pi),
       spin=st.floats(-0.5, 0.5), v_dir=unit3, speed=st.floats(0.0, 3.0), w_dir=unit3, rate=st.floats(0.0, 4.0),
       seed=st.integers(0, 2**16), max_force=st.floats(0.0, 100.0), max_torque=st.floats(0.0, 8.0),
       gamma_min=st.sampled_from([-150.0, -200.0, -400.0]))
def test_desired_trajectory_never_penetrates_beyond_the_bound(u_pos, tilt, tilt_dir, spin, v_dir, speed, w_dir, rate,
                                                             seed, max_force, max_torque, gamma_min):
    cons, x0 = admissible_start(u_pos, tilt, tilt_dir, spin, v_dir, speed, w_dir, rate)
    center = (LOWER + UPPER) / 2
    sc = sf.scenarios.get("paper-exp", duration=0.8).replace(
        constraints=cons, initial_state=x0, nominal=paper.admittance(FixedPose(center)),
        wrench=RandomPushes(seed, 0.8, max_force, max_torque, start=0.0, ramp=(0.05, 0.2)), plant=PerfectTracking())
    for law in ("conventional", "reduced"):
        # gamma_min leaves room to brake: the corrected reduction's case (22) asks at most about
        # 2.6 (|gamma| + Z) near the boundary (see metrics.penetration_bound), here < 150
        tr = sf.simulate(sc, law, law_params={"gamma_min": gamma_min} if law != "conventional" else None)
        pen = tr.h.max(axis=0)
        assert (pen <= trajectory_penetration_bound(tr) + 1e-15).all(), (law, dict(zip(tr.labels, pen, strict=True)))
