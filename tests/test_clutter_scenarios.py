"""The whole-arm scenarios: panda-clutter (still balls, a table) and panda-hand (a moving hand) build, copy and
rerun identically; their motions move the geometry before each step; the body metrics group the rows by link and
constraint; the filter keeps every body sphere clear within the law's bound while the QP is feasible, and a hand
faster than the arm can brake is reported, never passed as ok."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter.harness import bench, metrics, simulate
from safetyfilter.harness.motion import ObstacleMotion, SpherePath
from safetyfilter.harness.scenarios import clutter
from safetyfilter.laws.cbf import ECBF_POLE

BOUND = {"discrete": 1e-9, "ecbf": 1e-5}
"""The penetration each law's documentation bounds while the QP is feasible (docs/whole-arm.md), metres."""
FEASIBLE = ("ok", "corrected")


def body_index(traj) -> np.ndarray:
    return np.array([r for r, _, _ in metrics.body_rows(traj)])


def test_row_counts_and_a_clear_start():
    sc = sf.scenarios.get("panda-clutter")
    assert sc.constraints.size == 417
    assert sf.scenarios.get("panda-clutter", obstacles=6).constraints.size == 417 - 6 * 22
    hand = sf.scenarios.get("panda-hand")
    assert hand.constraints.size == 175
    for s in (sc, hand):
        rows = s.constraints.evaluate_state(s.system, s.initial_state)
        body = [i for i, lab in enumerate(s.constraints.labels) if lab.split(".")[0] in ("arm", "table", "self")]
        assert len(body) == s.constraints.size - 28
        assert (rows.h[body] < 0).all()
    arm = sc.constraints.constraints[0]
    assert (arm.value_at(sc.initial_state.q) <= -clutter.START_CLEARANCE + 1e-12).all()


def test_the_scenarios_copy_and_rerun_identically():
    sc = sf.scenarios.get("panda-hand", duration=0.6)  # the hand starts moving at 0.3 s
    first = simulate(sc, "discrete", "qp:daqp")
    again = simulate(sc, "discrete", "qp:daqp")  # the hand left where the first run ended: apply(0) resets it
    copied = simulate(copy.deepcopy(sc), "discrete", "qp:daqp")
    pickled = simulate(pickle.loads(pickle.dumps(sc)), "discrete", "qp:daqp")
    for run in (again, copied, pickled):
        np.testing.assert_array_equal(run.h, first.h)
        np.testing.assert_array_equal(run.u, first.u)
    hand = [i for i, lab in enumerate(first.labels) if lab.startswith("arm.hand")]
    assert np.ptp(first.h[:, hand], axis=0).max() > 1e-3  # the hand did move
    assert sc.describe()["motions"][0]["sphere"] == "hand"
    clut = sf.scenarios.get("panda-clutter", duration=0.05)
    np.testing.assert_array_equal(simulate(pickle.loads(pickle.dumps(clut)), "reduced", "qp:daqp").h,
                                  simulate(clut, "reduced", "qp:daqp").h)


def test_motions_move_the_geometry_before_each_step():
    sc = sf.scenarios.get("panda-hand", duration=0.6)
    traj = simulate(sc, "discrete", "qp:daqp")
    motion = sc.motions[0]
    arm = sc.constraints.constraints[0]
    for k in (0, 350, 599):  # each step's rows see the hand where its path is at t_k
        motion.apply(traj.t[k])
        expected = arm.value_at(traj.desired["q"][k])
        np.testing.assert_allclose(traj.h[k, :arm.size], expected, atol=1e-12)
    with pytest.raises(TypeError, match="apply"):
        sc.replace(motions=(object(),))


def test_body_clearance_groups_every_body_row_by_link_and_by_constraint():
    traj = simulate(sf.scenarios.get("panda-clutter", duration=0.1), "reduced", "qp:daqp")
    by_link = metrics.body_clearance_by_group(traj)
    by_con = metrics.body_clearance_by_group(traj, by="constraint")
    # the labels, independently: arm/table rows end with the sphere's index in their body, self rows with i-j
    cons = {c.name: c for c in traj.constraints}
    brute: dict[str, float] = {}
    for r, lab in enumerate(traj.labels):
        name = lab.split(".")[0]
        if name not in ("arm", "table", "self"):
            continue
        con = cons[name]
        idx = [int(i) for i in lab.rsplit(".", 1)[1].split("-")]
        for link in {con.body.links[i] for i in idx}:
            brute[link] = min(brute.get(link, np.inf), -traj.h[:, r].max())
    assert set(by_link) == set(brute)
    for link, v in by_link.items():
        assert v["clearance"] == pytest.approx(brute[link], abs=0)
    assert set(by_con) == {"arm", "table", "self"}
    assert min(v["clearance"] for v in by_con.values()) == pytest.approx(-traj.h[:, body_index(traj)].max(), abs=0)
    with pytest.raises(ValueError, match="link"):
        metrics.body_clearance_by_group(traj, by="sphere")


@pytest.mark.parametrize("law", sf.LAW_NAMES)
def test_a_short_run_of_every_law_shows_the_body_metrics(law):
    traj, row = bench.run_cell("panda-clutter", law, "qp:daqp", {"duration": 0.05})
    assert row["n_rows"] == 417 and row["body_rows"] == 389
    assert row["body_clearance_mm"] == pytest.approx(-traj.h[:, body_index(traj)].max() * 1e3)
    assert set(row["body_clearance_links"]) <= set(traj.constraints.constraints[0].body.links) | {"panda_link0"}
    assert set(row["body_clearance_constraints"]) == {"arm", "table", "self"}
    assert "overshoot_body_mm" in row and "max_unmet_body" in row
    assert set(bench.schema()) >= {"body_clearance_mm", "body_clearance_links", "n_rows"}


def test_the_default_suite_leaves_the_whole_arm_scenarios_out():
    scen, _, _ = bench.resolve(bench.suite("default"), None, None, None)
    assert not set(scen) & {"panda-clutter", "panda-hand"}
    scen, _, _ = bench.resolve(bench.suite("whole-arm"), None, None, None)
    assert scen == ["panda-clutter", "panda-hand"]


def _flagged_before_penetration(traj, bound: float) -> None:
    """Every step after which a body row is deeper than ``bound`` was not reported feasible (ok/corrected)."""
    idx = body_index(traj)
    deep = (traj.h[1:, idx] > bound).any(axis=1)
    statuses = traj.status[:-1]
    bad = np.flatnonzero(deep & np.isin(statuses, FEASIBLE))
    assert bad.size == 0, (f"step {bad[0]} {statuses[bad[0]]}: next h {traj.h[bad[0] + 1, idx].max():.3g} m", )


def jerk_bound(path: SpherePath, dt: float) -> float:
    """docs/laws.md's bound on the discrete law's miss of geometry whose acceleration varies: ``|j| (2T)^3 / 6``,
    with the path's largest jerk (a minimum-jerk move's third derivative is at most 60: ``60 D / T_move^3``)."""
    lengths = np.linalg.norm(path.waypoints - np.vstack([path.start, path.waypoints[:-1]]), axis=1)
    moving = path.durations > 0
    jerk = float((60.0 * lengths[moving] / path.durations[moving] ** 3).max()) if moving.any() else 0.0
    return jerk * (2.0 * dt) ** 3 / 6.0


def _hand_scenario(seed: int, acceleration: float, duration: float):
    """panda-hand with a path that starts 0.15-0.3 m from the TCP at once and moves through it."""
    sc = sf.scenarios.get("panda-hand", duration=duration, seed=seed)
    rng = np.random.default_rng(seed)
    p, _ = sc.system.frame_pose(sc.initial_state.q)
    d = rng.normal(size=3)
    start = p + rng.uniform(0.2, 0.35) * d / np.linalg.norm(d)
    path = SpherePath(start, [p + rng.uniform(-0.05, 0.05, 3), start], acceleration)
    motion = ObstacleMotion(sc.motions[0].sphere, path)
    motion.apply(0.0)
    clear = bool(sc.constraints.constraints[0].value_at(sc.initial_state.q).max() < -0.01)  # the hand starts clear
    return sc.replace(motions=(motion,)), clear


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(law=st.sampled_from(["discrete", "ecbf"]), seed=st.integers(0, 10_000),
       acceleration=st.floats(1.5, 3.5))
def test_the_hand_is_kept_clear_within_the_laws_bound_while_feasible(law, seed, acceleration):
    sc, clear = _hand_scenario(seed, acceleration, 0.5)
    assume(clear)
    traj = simulate(sc, law, "qp:daqp")
    if law == "discrete":  # exact for constant accelerations; the hand's jerk costs it at most |j| (2T)^3 / 6
        bound = BOUND[law] + jerk_bound(sc.motions[0].path, sc.dt)
    else:  # the still-layout figure plus the moving-plane term T a_g (1/p1 + 1/p2) / 2 (docs/whole-arm.md)
        p1, p2 = (abs(p) for p in traj.meta.get("poles", (ECBF_POLE, ECBF_POLE)))
        bound = BOUND[law] + sc.dt * acceleration * (1.0 / p1 + 1.0 / p2) / 2.0
    _flagged_before_penetration(traj, bound)


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(law=st.sampled_from(["discrete", "ecbf"]), seed=st.integers(0, 10_000), force=st.floats(20.0, 60.0))
def test_the_clutter_is_kept_clear_within_the_laws_bound_while_feasible(law, seed, force):
    sc = sf.scenarios.get("panda-clutter", duration=0.4, seed=seed, max_force=force)
    _flagged_before_penetration(simulate(sc, law, "qp:daqp"), BOUND[law])


@pytest.mark.slow
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(law=st.sampled_from(["discrete", "ecbf"]), seed=st.integers(0, 10_000))
def test_the_long_runs_keep_the_arm_clear_within_the_laws_bound_while_feasible(law, seed):
    for name in ("panda-clutter", "panda-hand"):
        sc = sf.scenarios.get(name, duration=2.5, seed=seed)
        bound = BOUND[law]
        if sc.motions and law == "discrete":  # the moving hand's jerk: |j| (2T)^3 / 6 (docs/laws.md)
            bound += jerk_bound(sc.motions[0].path, sc.dt)  # (a run at seed 7241 reached 2.6e-9 m, its bound 5e-9)
        elif sc.motions:  # ecbf: the moving-plane term, as in the hand test above
            bound += sc.dt * sc.motions[0].path.max_acceleration * 2.0 / ECBF_POLE / 2.0
        _flagged_before_penetration(simulate(sc, law, "qp:daqp"), bound)


def test_a_hand_faster_than_the_arm_can_brake_is_reported_in_detail():
    sc, clear = _hand_scenario(3, 40.0, 0.3)
    assert clear
    robot, motion = sc.system, sc.motions[0]
    filt = sf.SafetyFilter(sc.constraints, law=sf.DiscreteInvarianceLaw(dt=sc.dt),
                           backend=sf.backend("qp:daqp", u_min=robot.u_min, u_max=robot.u_max, slack_penalty=1e6),
                           system=robot)
    x, nominal = sc.initial_state.copy(), sc.nominal
    times = np.arange(sc.steps) * sc.dt
    nominal.reset(times)
    u_nom = np.zeros(robot.nv)
    W = sc.wrench.sample(times)
    arm = sc.constraints.constraints[0]
    flagged = 0
    for k, t in enumerate(times):
        motion.apply(t)
        nominal.command(t, x, W[k], u_nom)
        inside = arm.value_at(x.q).max()
        res = filt.step(x, u_nom)
        if str(res.status) not in FEASIBLE:
            flagged += 1
            assert res.detail, res.status
        else:
            assert inside <= 1e-9, (t, res.status, inside)  # never ok/corrected inside the hand
        x = robot.step(x, np.clip(res.u, robot.u_min, robot.u_max))
    assert flagged > 0
