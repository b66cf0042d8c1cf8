"""Each metric on signals whose value is known by hand."""

import numpy as np
import pytest

import safetyfilter as sf
from safetyfilter import metrics


def test_switches_count_flips_of_the_binding_flag_over_rows():
    b = np.array([[0, 1], [1, 1], [0, 0], [0, 1]], dtype=bool)
    # row 0: 0->1, 1->0; row 1: 1->0, 0->1
    assert metrics.switches(b) == 4
    assert metrics.switches(np.zeros((10, 3), bool)) == 0
    assert metrics.switches(np.array([0, 1, 1, 1, 0], bool)) == 2


def test_total_variation_per_second():
    u = np.array([[0.0, 1.0], [1.0, 1.0], [0.0, -1.0], [1.0, 0.0]])
    # |1| + |-1| + |1| on the first input, 0 + 2 + 1 on the second: 6, over 4 steps of 0.5 s = 2 s
    assert metrics.total_variation(u, duration=2.0) == pytest.approx(3.0)
    assert metrics.total_variation(np.ones((5, 2)), 1.0) == 0.0


def test_hfc_of_sinusoids_is_amplitude_times_frequency():
    dt, n = 1e-3, 1000
    t = np.arange(n) * dt
    u = np.stack([2.0 * np.sin(2 * np.pi * 5 * t), 0.5 * np.cos(2 * np.pi * 40 * t) + 3.0], axis=1)
    assert metrics.hfc(u, dt) == pytest.approx(2.0 * 5 + 0.5 * 40, rel=1e-9)
    assert metrics.hfc(np.full((n, 2), 7.0), dt) == pytest.approx(0.0, abs=1e-9)


def test_overshoot_and_violation_time():
    h = np.array([[-0.1, -1.0], [0.003, -0.2], [1e-9, 0.001], [-0.5, 2e-9]])
    assert metrics.overshoot(h) == pytest.approx(0.003)
    assert metrics.overshoot(-np.ones((3, 2))) == 0.0
    # steps 1, 2 (0.001 on row 1) and 3 (2e-9 > 1e-9); 1e-9 itself is not a violation
    assert metrics.violation_time(h, dt=0.01) == pytest.approx(0.03)
    assert metrics.violation_time(np.array([[1e-9]]), 1.0) == 0.0


def test_intervention_is_the_mean_correction_norm():
    u_nom = np.zeros((2, 2))
    u = np.array([[3.0, 4.0], [0.0, 0.0]])
    assert metrics.intervention(u, u_nom) == pytest.approx(2.5)


def test_step_times_skip_the_warm_up():
    ns = np.concatenate([np.full(metrics.WARMUP_STEPS, 10**9), np.arange(1, 101) * 1000])
    st = metrics.step_times(ns)
    assert st["step_us_median"] == pytest.approx(50.5)
    assert st["step_us_max"] == pytest.approx(100.0)
    assert st["step_us_p99"] == pytest.approx(np.percentile(np.arange(1, 101), 99))
    assert metrics.step_times(np.array([2000, 4000]))["step_us_median"] == pytest.approx(3.0)  # short: keep all


def test_failures_and_relaxed_count_statuses():
    legend = ("ok", "corrected", "overconstrained", "relaxed", "inaccurate", "fallback")
    status = np.array([0, 1, 2, 2, 3, 4, 5, 1])
    assert metrics.failures(status, legend) == 4  # overconstrained x2, inaccurate, fallback
    assert metrics.relaxed(status, legend) == 1
    assert metrics.failures(np.array([0, 1]), ("ok", "corrected")) == 0


def test_penetration_bound_by_hand():
    # far away (not counted), then detection (h = -1 cm at 0.1 m/s: Phi < 0), active (Phi >= 0), far again
    h = np.array([[-0.5], [-1.0e-2], [1.0e-4], [-0.5]])
    hdot = np.array([[0.3], [0.1], [0.05], [0.3]])
    z = np.array([[40.0], [0.0], [-18.0], [40.0]])
    b = metrics.penetration_bound(h, hdot, z, [-18.0], 1e-3)
    # v = 0.1 m/s, Z = 0, a = 18, T = 1 ms, linear row: 1.5 T v + T^2 a / 2
    assert b[0] == pytest.approx(1.5e-4 + 0.5e-6 * 18)
    # Z = 9 adds T v Z / a and T^2 (Z + Z^2/a) / 2; curvature c = 4 adds T^2 c (v/(T a) + 2) / 2
    z[1] = 9.0
    b = metrics.penetration_bound(h, hdot, z, [-18.0], 1e-3, curvature=np.full((4, 1), 4.0))
    expect = 1e-4 * (1.5 + 0.5) + 0.5e-6 * (18 + 9 + 4.5) + 0.5e-6 * 4 * (0.1 / 0.018 + 2)
    assert b[0] == pytest.approx(expect)
    # a row that never comes near its boundary cannot penetrate: bound 0
    assert metrics.penetration_bound(-np.ones((3, 1)), np.zeros((3, 1)), np.ones((3, 1)), [-18.0], 1e-3)[0] == 0.0


def hand_trajectory():
    n, dt = 4, 0.5
    z = np.zeros((n, 1))
    u_nom = np.zeros((n, 2))
    u = np.array([[0.0, 0.0], [3.0, 4.0], [0.0, 0.0], [0.0, 0.0]])
    h = np.array([[-1.0], [0.2], [-0.1], [-1.0]])
    state = {"position": np.zeros((n, 3))}
    return sf.Trajectory(
        t=np.arange(n) * dt, dt=dt, desired=state, actual=state, u_nom=u_nom, u=u, h=h, hdot=z, phi=h,
        active=np.array([[0], [1], [1], [0]], bool), binding=np.array([[0], [1], [1], [0]], bool), z_nom=z,
        zhat=z, z_law=z, z=z, b=z, slack=z, h_actual=h + 0.1, status=np.array(["ok", "corrected", "relaxed", "ok"]),
        status_legend=("ok", "corrected", "overconstrained", "relaxed"), step_ns=np.array([1000, 2000, 3000, 4000]),
        saturated=np.zeros(n, bool), wrench=np.zeros((n, 6)), labels=("wall",), gamma=np.array([-1.0]),
        relative_degree=np.array([2]))


def test_evaluate_applies_every_metric():
    m = sf.evaluate(hand_trajectory())
    assert list(m) == list(metrics.METRIC_NAMES)
    assert m["switches"] == 2
    assert m["tv_u"] == pytest.approx(14.0 / 2.0)
    assert m["overshoot"] == pytest.approx(0.2) and m["overshoot_actual"] == pytest.approx(0.3)
    assert m["violation_time"] == pytest.approx(0.5)
    assert m["intervention"] == pytest.approx(5.0 / 4)
    assert m["step_us_median"] == pytest.approx(2.5)  # 4 steps < warm-up: all kept
    assert m["failures"] == 0 and m["relaxed"] == 1
    assert m["unmet"] == 0 and m["max_unmet"] == 0.0
    assert metrics.overshoot_by_row(hand_trajectory()) == {"wall": (pytest.approx(0.2), pytest.approx(0.3))}


def test_penetration_bound_of_relative_degree_1_rows_is_one_step_of_the_pseudo_input():
    # a joint velocity row: hdot is reported as 0, z = the rate of h; it reaches h >= 0 at step 2
    h = np.array([[-0.5], [-2e-3], [1e-3], [-1e-3]])
    z = np.array([[1.0], [3.0], [-5.0], [0.0]])
    hdot = np.zeros_like(h)
    b = metrics.penetration_bound(h, hdot, z, [-7.5], 1e-3, relative_degree=[1])
    assert b[0] == pytest.approx(1e-3 * 3.0)  # T Z over the near steps (the step before the violation, and it)
    # taken as relative degree 2 the same row would get the far smaller T^2 (a + Z + Z^2/a) / 2
    assert metrics.penetration_bound(h, hdot, z, [-7.5], 1e-3)[0] < 2e-5
    # a mixed set: each row by its own degree
    two = metrics.penetration_bound(np.hstack([h, h]), np.hstack([hdot, hdot]), np.hstack([z, z]), [-7.5, -7.5],
                                    1e-3, relative_degree=[2, 1])
    assert two[1] == pytest.approx(3e-3) and two[0] < 2e-5


def episodes_trajectory(saturated, ratio, actual_q):
    """Six steps of a one-row run: the actual robot leaves (h_actual > 0) at steps 3-4."""
    n, dt = 6, 0.1
    q_des = np.zeros((n, 1))
    h = np.array([[-0.2], [-0.1], [-1e-3], [-1e-3], [-0.05], [-0.2]])
    h_act = np.array([[-0.2], [-0.1], [-1e-3], [2e-3], [5e-3], [-0.2]])
    zeros = np.zeros((n, 1))
    return sf.Trajectory(
        t=np.arange(n) * dt, dt=dt, desired={"q": q_des}, actual={"q": actual_q}, u_nom=zeros, u=zeros, h=h,
        hdot=zeros, phi=h, active=zeros.astype(bool), binding=zeros.astype(bool), z_nom=zeros, zhat=zeros,
        z_law=zeros, z=zeros, b=zeros, slack=zeros, h_actual=h_act, status=np.full(n, "ok"),
        status_legend=("ok",), step_ns=np.zeros(n, np.int64), saturated=np.asarray(saturated, bool),
        wrench=np.zeros((n, 6)), labels=("box.x_max",), gamma=np.array([-1.0]), relative_degree=np.array([2]),
        torque_ratio=np.asarray(ratio, float))


def test_violation_episodes_name_the_saturation_that_caused_them():
    # exact tracking until step 1, saturated at step 2 (ratio 1.4), then the actual robot leaves at 3-4
    actual_q = np.array([[0.0], [0.0], [1e-3], [2e-3], [1e-3], [0.0]])
    tr = episodes_trajectory([0, 0, 1, 0, 0, 0], [0.5, 0.6, 1.4, 0.9, 0.8, 0.5], actual_q)
    (ep,) = metrics.violation_episodes(tr)
    assert (ep["start"], ep["end"], ep["steps"]) == (pytest.approx(0.3), pytest.approx(0.4), 2)
    assert ep["rows"] == ["box.x_max"] and ep["worst"] == "box.x_max"
    assert ep["max_violation"] == pytest.approx(5e-3) and ep["desired_max"] == pytest.approx(-1e-3)
    assert ep["saturated"] and ep["saturated_steps"] == 1 and ep["max_torque_ratio"] == pytest.approx(1.4)
    assert ep["tracked_before"]
    # the window starts at the last exact step (1): a saturation at step 0 did not cause it
    tr = episodes_trajectory([1, 0, 0, 0, 0, 0], [1.2, 0.6, 0.7, 0.9, 0.8, 0.5], actual_q)
    (ep,) = metrics.violation_episodes(tr)
    assert not ep["saturated"] and ep["max_torque_ratio"] == pytest.approx(0.9)
    # the lookback bounds a window whose robot never tracked exactly (0.1 s = the step before the episode)
    tr = episodes_trajectory([1, 0, 0, 0, 0, 0], [1.2, 0.6, 0.7, 0.9, 0.8, 0.5], actual_q + 1.0)
    (ep,) = metrics.violation_episodes(tr, lookback=0.1)
    assert not ep["tracked_before"] and not ep["saturated"] and ep["max_torque_ratio"] == pytest.approx(0.9)
    (ep,) = metrics.violation_episodes(tr, lookback=1.0)
    assert ep["saturated"] and ep["max_torque_ratio"] == pytest.approx(1.2)
    # no violation, no episode; a plant without a torque ratio reports nan
    tr = episodes_trajectory([0] * 6, [0.1] * 6, actual_q)
    tr.h_actual = tr.h
    assert metrics.violation_episodes(tr) == []
    tr = hand_trajectory()  # its h_actual = h + 0.1 is violated at step 1 only, and it has no torque_ratio
    (ep,) = metrics.violation_episodes(tr)
    assert ep["steps"] == 1 and np.isnan(ep["max_torque_ratio"]) and not ep["saturated"]


def test_unmet_counts_steps_whose_applied_command_misses_the_law():
    zhat = np.array([[-18.0, np.inf], [-18.0, -5.0], [-18.0, -5.0], [np.inf, np.inf]])
    active = np.isfinite(zhat)
    z = np.array([[-18.0, 3.0],  # met (the second row is inactive: anything goes)
                  [-17.99, -5.0],  # missed by 0.01 on the first row
                  [-18.0 + 1e-6, -5.0 - 1.0],  # within the relative tolerance (1e-6 * 18), and over-braked
                  [2.0, 2.0]])  # no active row
    assert metrics.unmet(z, zhat, active) == 1
    assert metrics.max_unmet(z, zhat, active) == pytest.approx(0.01)
    assert metrics.unmet(z, zhat, np.zeros_like(active)) == 0


# --- one tolerance for 'recovering', violation_time and the overshoots ------------------------------------------


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


def test_overshoot_and_violation_time_take_each_rows_tolerance():
    h = np.array([[5e-10, -1.0], [2e-9, 3e-6], [-1.0, 2e-5]])
    tol = np.array([1e-9, 1e-5])  # row 0: 1e-9 m; row 1: 1e-5 (its own)
    assert metrics.overshoot(h, tol) == pytest.approx(2e-5)  # 3e-6 on row 1 is within its tolerance
    assert metrics.overshoot(h[:2], tol) == pytest.approx(2e-9)
    assert metrics.overshoot(np.array([[5e-10, 3e-6]]), tol) == 0.0  # nothing above a tolerance: no overshoot
    assert metrics.violation_time(h, 0.5, tol) == pytest.approx(1.0)  # steps 1 and 2
    assert metrics.violation_time(h[:1], 0.5, tol) == 0.0


def _with_tolerances(scenario, box_tol, cone_tol):
    """The scenario's box and cone built again with these tolerances (parameters are fixed at construction)."""
    box, cone = scenario.constraints
    box = sf.CartesianBox(box.lower, box.upper, box.gamma, name=box.name, violation_tol=box_tol)
    cone = sf.OrientationCone(cone.axis, cone.reference, cone.max_angle, cone.gamma[0], name=cone.name,
                              through_axis=cone.through_axis, axis_zone=cone.axis_zone if cone.through_axis else None,
                              violation_tol=cone_tol)
    return scenario.replace(constraints=sf.ConstraintSet([box, cone]))


@settings(max_examples=12, deadline=None)
@given(law=st.sampled_from(["conventional", "reduced", "discrete"]),
       backend=st.sampled_from(["analytic", "qp:daqp"]),
       box_tol=st.floats(-9.0, -5.0).map(lambda e: 10.0 ** e), cone_tol=st.floats(-9.0, -5.0).map(lambda e: 10.0 ** e))
def test_violation_time_and_overshoot_count_the_steps_the_filter_reports_recovering(law, backend, box_tol, cone_tol):
    """paper-sim with a tolerance of its own on the box rows and on the cone rows: the filter's 'recovering'
    steps are exactly the steps some row has h above its tolerance, and so are violation_time's; a row's
    overshoot is 0 unless its h exceeds its tolerance."""
    scenario = _with_tolerances(sf.scenarios.get("paper-sim", duration=1.5), box_tol, cone_tol)
    traj = sf.simulate(scenario, law=law, backend=backend)
    tol = np.array([box_tol, box_tol, cone_tol, cone_tol])  # box.x_min, box.x_max, cone.angle, cone.far
    outside = (traj.h > tol).any(axis=1)
    if law != "discrete":  # both leave the box by more than 1e-5 m in these 1.5 s (3e-5 m and more)
        assert outside.any()
    status = np.asarray(traj.status)
    if status.dtype.kind in "iu":  # codes into the legend
        status = np.asarray(traj.status_legend)[status]
    row = sf.evaluate(traj)
    assert row["failures"] == 0 and row["relaxed"] == 0
    np.testing.assert_array_equal(status == "recovering", outside)
    assert row["recovering"] == int(outside.sum())
    assert row["violation_time"] == pytest.approx(outside.sum() * traj.dt, abs=1e-12)
    for j, (label, (des, _)) in enumerate(metrics.overshoot_by_row(traj).items()):
        h = traj.h[:, j]
        assert des == (float(h.max()) if (h > tol[j]).any() else 0.0), label
    assert metrics.set_summary(traj).startswith("left the set: " if outside.any() else "stayed in the set (")
