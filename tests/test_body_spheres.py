"""The whole arm: the Panda's body spheres cover its collision meshes; ArmClearance and SelfClearance rows are the
derivatives of their h along joint motions; every law and backend runs them; the filter keeps the spheres apart."""

from __future__ import annotations

import copy
import importlib.util
import pickle
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from tests.test_manipulator import assert_rows_match_fd, random_motion

T = 1e-3
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def robot():
    return sf.Manipulator.panda(dt=T)


@pytest.fixture(scope="module")
def body(robot):
    return sf.BodySpheres.panda(robot)


def two_link() -> pin.Model:
    """A planar two-joint arm, not the Panda."""
    model = pin.Model()
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "j1")
    j2 = model.addJoint(j1, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([0.3, 0, 0])), "j2")
    model.addFrame(pin.Frame("tool", j2, 0, pin.SE3(np.eye(3), np.array([0.3, 0, 0])), pin.FrameType.OP_FRAME))
    return model


def fit_script():
    spec = importlib.util.spec_from_file_location("fit_panda_spheres", ROOT / "scripts" / "fit_panda_spheres.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def random_box(rng, name="shelf", **motion) -> sf.BoxObstacle:
    """A keep-out box about the arm's workspace (some spheres inside it, some in its face, edge and corner
    regions at random configurations)."""
    c = rng.uniform(-0.3, 0.3, 3) + np.array([0.3, 0.0, 0.5])
    half = rng.uniform(0.05, 0.3, 3)
    return sf.BoxObstacle(c - half, c + half, name=name, **motion)


def obstacles(rng, moving=False):
    """A tilted plane, a box, three keep-out balls about the arm, a keep-in workspace ball and a keep-out box."""
    kw = {}
    centres = rng.uniform(-0.5, 0.5, (3, 3)) + np.array([0.3, 0, 0.5])
    balls = sf.Sphere(centres, rng.uniform(0.03, 0.1, 3), -5.0, keep="out",
                      name="balls")
    out = [sf.HalfSpace([0.2, -0.1, -1.0], 0.05, -5.0, name="table"),
           sf.CartesianBox([-1.2, -1.0, -0.4], [1.0, 1.1, 1.6], -5.0, name="room"), balls,
           sf.Sphere([0.0, 0.0, 0.4], 1.4, -5.0, keep="in", name="ws"), random_box(rng)]
    if moving:
        if not hasattr(balls, "update"):
            pytest.skip("moving geometry (Sphere.update with velocity/acceleration) is not on this branch")
        kw = {"velocity": rng.normal(size=(3, 3)), "acceleration": rng.normal(size=(3, 3))}
        balls.update(center=balls.center.copy(), **kw)
    return out


# --- the sphere model -------------------------------------------------------------------------------------------


def test_the_panda_model_covers_every_face_on_a_fine_grid_in_the_links_frame(robot, body):
    """Every point of a 32-step barycentric grid on every collision triangle and box face (loaded by the fitting
    script, through pinocchio and coal) lies inside a sphere of the committed table on its own frame. The grid
    is independent of the fit's 4 mm sub-triangles (the old vertex-and-4-step-grid fit failed this by 15 mm)."""
    mod = fit_script()
    tris = mod.link_triangles(robot)
    assert set(tris) == set(body.links)
    for link, T in tris.items():
        P = mod.grid_points(T, 32)
        mine = [i for i, f in enumerate(body.links) if f == link]
        d = np.min([np.linalg.norm(P - body.offsets[i], axis=1) - body.radii[i] for i in mine], axis=0)
        assert d.max() <= 1e-12, (link, d.max())
    assert 20 <= body.size <= 30


def test_the_panda_model_covers_every_sub_triangle_in_one_sphere(robot, body):
    """The fit's guarantee: each sub-triangle's three corners lie in one sphere of its link, which (convex)
    then holds the whole sub-triangle, so the faces are covered everywhere, not only at samples."""
    mod = fit_script()
    for link, T in mod.link_triangles(robot).items():
        S = mod.subdivide(T, mod.SUB_EDGE)
        assert np.linalg.norm(S - np.roll(S, 1, axis=1), axis=2).max() <= mod.SUB_EDGE + 1e-12
        balls = [(body.offsets[i], body.radii[i]) for i, f in enumerate(body.links) if f == link]
        assert mod.uncovered(S, balls) == 0, link


def test_the_panda_model_covers_the_geometry_in_the_world_at_random_configurations(robot, body, rng):
    """Independently of the script's frame mapping: pinocchio's own geometry placements (oMg) at random q, every
    vertex (mesh) and corner (finger box) inside a sphere on the same joint, at body.positions(q)."""
    import coal

    urdf = sf.systems.panda.urdf_path()
    geom = pin.buildGeomFromUrdf(robot.model, str(urdf), pin.GeometryType.COLLISION,
                                 package_dirs=[str(urdf.parents[4])])
    gdata = geom.createData()
    joint_of = np.array([robot.model.frames[int(f)].parentJoint for f in body.frame_ids])
    data = robot.model.createData()
    for _ in range(3):
        q = robot.random_configuration(rng)
        pin.forwardKinematics(robot.model, data, q)
        pin.updateGeometryPlacements(robot.model, data, geom, gdata)
        centres = body.positions(q)
        for k, obj in enumerate(geom.geometryObjects):
            g = obj.geometry
            if isinstance(g, coal.Box):
                local = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * g.halfSide
            else:
                local = np.asarray(g.vertices())
            M = gdata.oMg[k]
            W = local @ M.rotation.T + M.translation
            mine = np.flatnonzero(joint_of == obj.parentJoint)
            d = np.min([np.linalg.norm(W - centres[i], axis=1) - body.radii[i] for i in mine], axis=0)
            assert d.max() <= 1e-9, (obj.name, d.max())


def test_body_spheres_attributes_and_positions(robot, body):
    assert body.frame_ids.dtype == np.int64 and body.offsets.shape == (body.size, 3)
    assert len(body.links) == len(body.spheres) == body.size
    with pytest.raises(ValueError, match="read-only"):
        body.offsets[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        body.spheres[0][1][0] = 1.0
    with pytest.raises(sf.ConfigurationError, match="fixed at construction"):
        body.radii = body.radii
    P = body.positions(robot.q_home)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.q_home)
    for i, (frame, o, _) in enumerate(body.spheres):
        np.testing.assert_allclose(P[i], data.oMf[robot.model.getFrameId(frame)].act(o), atol=1e-15)


@pytest.mark.parametrize(("spheres", "error", "match"), [
    ([], sf.ConfigurationError, "at least one"),
    ([("nope", [0, 0, 0], 0.1)], sf.ConfigurationError, "frame 'nope' is not a frame.*panda_link3"),
    ([("panda_link3", [0, 0], 0.1)], sf.ConfigurationError, r"spheres\[0\]: offset"),
    ([("panda_link3", [0, 0, np.nan], 0.1)], sf.ConfigurationError, r"spheres\[0\]: offset"),
    ([("panda_link3", [0, 0, 0], 0.0)], sf.ConfigurationError, r"spheres\[0\]: radius must be a finite number > 0"),
    ([("panda_link3", [0, 0, 0], np.inf)], sf.ConfigurationError, r"spheres\[0\]: radius"),
    ([("panda_link3", [0, 0, 0])], TypeError, r"spheres\[0\] must be a \(frame, offset, radius\)"),
])
def test_bad_spheres_are_refused_naming_the_parameter(robot, spheres, error, match):
    with pytest.raises(error, match=match):
        sf.BodySpheres(robot, spheres)


def test_panda_model_refuses_another_robot(robot, tmp_path):
    with pytest.raises(TypeError, match=r"robot must be a safetyfilter\.Manipulator"):
        sf.BodySpheres.panda(sf.CartesianSystem(T))
    free = sf.Manipulator.from_urdf(sf.systems.panda.urdf_path(), "panda_hand_tcp")
    with pytest.raises(sf.ConfigurationError, match="finger joints"):
        sf.BodySpheres.panda(free)
    for open_at in (0.04, 1e-4):
        opened = sf.Manipulator.from_urdf(sf.systems.panda.urdf_path(), "panda_hand_tcp", locked_joints={
            "panda_finger_joint1": open_at, "panda_finger_joint2": 0.0})
        with pytest.raises(sf.ConfigurationError, match=r"locked at panda_finger_joint1 = 0, panda_finger_joint2 = 0"
                                                        r".*panda_leftfinger is at"):
            sf.BodySpheres.panda(opened)
    model = two_link()
    with pytest.raises(sf.ConfigurationError, match="is not the Panda's: it has no frame panda_hand"):
        sf.BodySpheres.panda(sf.Manipulator(model, "tool"))


# --- the rows against finite differences ------------------------------------------------------------------------


def test_arm_and_self_rows_match_finite_differences(robot, body, rng):
    """A = dh/dq and b = (d/dt A) v along q(t) = q0 + v t + u t^2 / 2, every obstacle kind, random configurations."""
    cs = sf.ConstraintSet([sf.ArmClearance(body, obstacles(rng), -5.0, margin=0.02),
                           sf.SelfClearance(body, -5.0, margin=0.01)])
    for _ in range(8):
        assert_rows_match_fd(robot, cs, *random_motion(robot, rng))


def test_moving_obstacle_rows_match_finite_differences(robot, body, rng):
    """With the obstacles' own motion (c + cdot t + cddot t^2 / 2 advanced with the joints)."""
    obs = obstacles(rng, moving=True)
    con = sf.ArmClearance(body, obs, -5.0)
    balls = obs[2]
    c0, cv, ca = balls.center.copy(), balls.velocity.copy(), balls.acceleration.copy()
    q, v, a = random_motion(robot, rng)
    cs = sf.ConstraintSet([con])

    def at(t):
        balls.update(center=c0 + cv * t + 0.5 * ca * t * t, velocity=cv + ca * t, acceleration=ca)
        return cs.evaluate_state(robot, sf.JointState(q + v * t + 0.5 * a * t * t, v + a * t))

    d = 1e-4
    hm, hp = at(-d).h.copy(), at(d).h.copy()
    rows = at(0.0)
    np.testing.assert_allclose(rows.hdot, (hp - hm) / (2 * d), rtol=2e-5, atol=2e-5)
    np.testing.assert_allclose(rows.A @ a + rows.b, (hp - 2 * rows.h + hm) / d**2, rtol=2e-5, atol=2e-5)


def test_keepout_box_rows_match_finite_differences(robot, body, rng):
    """The box's signed-distance rows along joint motions, spheres inside the box and in its face, edge and
    corner regions (random boxes and configurations); a smaller step than the other rows' (a sphere near an
    edge has curvature |dd|^2 / d, which a step of 1e-4 resolves only to 1e-4 relative)."""
    regions = set()
    for _ in range(25):
        box = random_box(rng)
        cs = sf.ConstraintSet([sf.ArmClearance(body, box, -5.0, margin=0.01)])
        q, v, a = random_motion(robot, rng)
        assert_rows_match_fd(robot, cs, q, v, a, delta=1e-5)
        P = body.positions(q)
        regions |= set(((P < box.lower) | (P > box.upper)).sum(axis=1).tolist())
    assert regions == {0, 1, 2, 3}  # inside, a face's, an edge's and a corner's region were all checked


def _box_moved_with_the_joints(robot, box, q, v, a):
    """``at(t)``: the rows at time ``t`` with the box and the joints both advanced from ``t = 0`` (constant
    accelerations)."""
    lo, hi, bv, ba = box.lower.copy(), box.upper.copy(), box.velocity.copy(), box.acceleration.copy()
    cs = sf.ConstraintSet([sf.ArmClearance(sf.BodySpheres.panda(robot), box, -5.0)])

    def at(t):
        move = bv * t + 0.5 * ba * t * t
        box.update(lower=lo + move, upper=hi + move, velocity=bv + ba * t, acceleration=ba)
        return cs.evaluate_state(robot, sf.JointState(pin.integrate(robot.model, q, v * t + 0.5 * a * t * t),
                                                      v + a * t))

    return at


def test_moving_keepout_box_rows_match_finite_differences(robot, rng):
    """With the box's own motion (both corners + v t + a t^2 / 2) advanced with the joints."""
    d = 1e-5
    for _ in range(5):
        box = random_box(rng, velocity=rng.normal(size=3), acceleration=rng.normal(size=3))
        q, v, a = random_motion(robot, rng)
        at = _box_moved_with_the_joints(robot, box, q, v, a)
        hm, hp = at(-d).h.copy(), at(d).h.copy()
        rows = at(0.0)
        np.testing.assert_allclose(rows.hdot, (hp - hm) / (2 * d), rtol=2e-5, atol=2e-5)
        np.testing.assert_allclose(rows.A @ a + rows.b, (hp - 2 * rows.h + hm) / d**2, rtol=2e-5, atol=2e-5)


def test_a_predicted_keepout_box_is_where_its_motion_takes_it(robot, body, rng):
    """At a pose the discrete law's prediction evaluates t seconds ahead, the box is at corners + t v + t^2 / 2 a,
    moving at v + t a: the rows equal those of a still-moving box put there."""
    box = random_box(rng, velocity=rng.normal(size=3), acceleration=rng.normal(size=3))
    t = 2e-3
    shift = t * box.velocity + 0.5 * t * t * box.acceleration
    there = sf.BoxObstacle(box.lower + shift, box.upper + shift, name="shelf",
                           velocity=box.velocity + t * box.acceleration, acceleration=box.acceleration)
    a, b = sf.ArmClearance(body, box, -5.0), sf.ArmClearance(body, there, -5.0)
    kin = robot.bind().kinematics(robot.state(robot.random_configuration(rng), rng.normal(size=7)))
    out = []
    for con, ahead in ((a, t), (b, 0.0)):
        kin.ahead = ahead
        h, hdot, A, c = np.empty(con.size), np.empty(con.size), np.empty((con.size, 7)), np.empty(con.size)
        con.evaluate(kin, h, hdot, A, c)
        out.append((h, hdot, A, c))
    for x, y in zip(*out, strict=True):
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-13)


def test_centre_coincidence_gives_finite_rows(robot, body):
    """A sphere centre exactly on an obstacle's centre (and two body spheres on one point): finite rows, the
    direction along the relative velocity, at rest along world x."""
    P = body.positions(robot.q_home)
    con = sf.ArmClearance(body, sf.Sphere(P[5], 0.05, -5.0, keep="out", name="ball"), -5.0)
    # a sphere of another link put on sphere 3's centre at the home pose (a pair of one link is refused)
    frame = next(f for f in ("panda_link5", "panda_link6") if f != body.spheres[3][0])
    p_f, R_f = _frame_pose(robot, frame, robot.q_home)
    offset = R_f.T @ (P[3] - p_f)
    pairs_body = sf.BodySpheres(robot, [body.spheres[3], (frame, offset, 0.03), body.spheres[12]])
    self_con = sf.SelfClearance(pairs_body, -5.0, pairs=[[0, 1], [0, 2]])
    cs = sf.ConstraintSet([con, self_con])
    for v in (np.zeros(7), np.linspace(0.2, 0.8, 7)):
        rows = cs.evaluate_state(robot, robot.state(v=v))
        assert np.isfinite(rows.A).all() and np.isfinite(rows.b).all() and np.isfinite(rows.hdot).all()
        i = cs.rows_of(con).start + 5
        assert rows.h[i] == pytest.approx(0.05 + body.radii[5], abs=1e-12)
        assert np.linalg.norm(rows.A[i]) > 0  # a direction to recover along
    kin = robot.kinematics(robot.state(v=np.linspace(0.2, 0.8, 7)))
    pdot = body.kinematics(kin.model, kin.data, kin.qd)["pdot"][5]
    rows = cs.evaluate_state(robot, robot.state(v=np.linspace(0.2, 0.8, 7)))
    assert rows.hdot[5] == pytest.approx(-np.linalg.norm(pdot), rel=1e-12)  # the exact one-sided rate


def test_value_at_is_h_of_the_step(robot, body, rng):
    obs = obstacles(rng)
    arm, selfc = sf.ArmClearance(body, obs, -5.0, margin=0.01), sf.SelfClearance(body, -5.0)
    cs = sf.ConstraintSet([arm, selfc])
    Q = np.array([robot.random_configuration(rng) for _ in range(3)])
    for q in Q:
        rows = cs.evaluate_state(robot, robot.state(q))
        np.testing.assert_allclose(arm.value_at(q), rows.h[cs.rows_of(arm)], atol=1e-14)
        np.testing.assert_allclose(selfc.value_at(q), rows.h[cs.rows_of(selfc)], atol=1e-14)
    assert arm.value_at(Q).shape == (3, arm.size)
    with pytest.raises(TypeError, match="value_at"):
        arm.value(np.zeros(3), np.eye(3))


def test_rows_labels_and_order(robot, body, rng):
    obs = obstacles(rng)
    arm = sf.ArmClearance(body, obs, -5.0)
    n = body.size
    assert arm.size == n * sum(o.size for o in obs)
    assert arm.labels[0] == "arm.table.plane.0" and arm.labels[n] == "arm.room.x_min.0"
    assert arm.labels[n * 7 + 3] == "arm.balls.out0.3"
    assert arm.labels[n * 11 + 3] == "arm.shelf.out.3" and arm.size == n * 12  # a keep-out box: one row a sphere
    selfc = sf.SelfClearance(body, -5.0)
    i, j = selfc.pairs[0]
    assert selfc.labels[0] == f"self.{i}-{j}"


# --- pairs and validation ---------------------------------------------------------------------------------------


def test_default_pairs_follow_the_documented_rule(robot, body):
    pairs = sf.SelfClearance.default_pairs(body)
    model = robot.model
    joint = [model.frames[int(f)].parentJoint for f in body.frame_ids]
    P = body.positions(robot.q_home)
    chosen = {tuple(p) for p in pairs.tolist()}
    for i in range(body.size):
        for j in range(i + 1, body.size):
            a, b = joint[i], joint[j]
            adjacent = a == b or model.parents[a] == b or model.parents[b] == a
            overlap = np.linalg.norm(P[i] - P[j]) <= body.radii[i] + body.radii[j]
            assert ((i, j) in chosen) == (not adjacent and not overlap)
    selfc = sf.SelfClearance(body, -5.0)
    np.testing.assert_array_equal(selfc.pairs, pairs)
    with pytest.raises(ValueError, match="read-only"):
        selfc.pairs[0, 0] = 1
    edited = sf.SelfClearance(body, -5.0, pairs=[*pairs[:4].tolist(), [0, 20]])
    assert edited.size == 5
    assert (selfc.value_at(robot.q_home) < 0).all()  # the home pose is clear on every default pair


@pytest.mark.parametrize(("pairs", "match"), [
    ([[0, 24]], r"self: pairs \[\[0, 24\]\] index spheres out of range 0 .. 23"),
    ([[-1, 3]], "out of range"),
    ([[3, 3]], "with itself"),
    ([[1, 5], [5, 1]], "more than once"),
    ([[1.5, 2]], r"self: pairs must be \(P, 2\) integer"),
    ([1, 2, 3], r"\(P, 2\)"),
    ([], "no pair"),
])
def test_bad_pairs_are_refused(body, pairs, match):
    with pytest.raises(sf.ConfigurationError, match=match):
        sf.SelfClearance(body, -5.0, pairs=pairs)


def test_bad_arm_clearance_is_refused_naming_the_parameter(robot, body):
    ball = sf.Sphere([0, 0, 0], 0.1, -5.0, keep="out", name="ball")
    with pytest.raises(TypeError, match=r"arm: obstacles\[0\] must be a safetyfilter.Sphere, HalfSpace, CartesianBox"):
        sf.ArmClearance(body, [sf.OrientationCone([0, 0, 1], [0, 0, 1], 0.3, -5.0)], -5.0)
    with pytest.raises(sf.ConfigurationError, match="arm: obstacles: give at least one"):
        sf.ArmClearance(body, [], -5.0)
    with pytest.raises(sf.ConfigurationError, match="names must be unique"):
        sf.ArmClearance(body, [ball, ball], -5.0)
    with pytest.raises(sf.ConfigurationError, match="arm: margin must be a finite number >= 0"):
        sf.ArmClearance(body, ball, -5.0, margin=-0.1)
    with pytest.raises(sf.ConfigurationError, match="arm: gamma"):
        sf.ArmClearance(body, ball, 5.0)
    with pytest.raises(sf.ConfigurationError, match=r"'ws': keep-in ball 0 .* has no room for body sphere"):
        sf.ArmClearance(body, sf.Sphere([0, 0, 0], 0.1, -5.0, keep="in", name="ws"), -5.0)
    with pytest.raises(TypeError, match=r"arm: body must be a safetyfilter\.BodySpheres"):
        sf.ArmClearance(robot, ball, -5.0)
    with pytest.raises(TypeError, match="self: body must be"):
        sf.SelfClearance(robot, -5.0)
    with pytest.raises(sf.ConfigurationError, match="self: margin"):
        sf.SelfClearance(body, -5.0, margin=np.nan)
    with pytest.raises(sf.ConfigurationError, match="fixed at construction"):
        sf.ArmClearance(body, ball, -5.0).margin = 0.1
    with pytest.raises(sf.ConfigurationError, match="joint-space constraints need a system with joints"):
        sf.SafetyFilter(sf.ArmClearance(body, ball, -5.0), system=sf.CartesianSystem(T))


@pytest.mark.parametrize(("args", "kw", "match"), [
    (([0, 0, 0], [1, 1, 1]), {"name": ""}, "name must be a non-empty string"),
    (([0, 0, 0], [1, 0, 1]), {}, r"box: lower must be < upper on every axis .*not on axis y \(lower="),
    (([0, 2, 3], [1, 1, 1]), {}, "not on axis y, z"),
    (([0, 0], [1, 1]), {}, r"box: lower must have shape \(3,\)"),
    (([0, 0, 0], [1, 1, np.inf]), {}, "box: upper contains NaN or inf"),
    (([0, 0, np.nan], [1, 1, 1]), {}, "box: lower contains NaN"),
    (([0, 0, 0], [1, 1, 1]), {"velocity": [1, 2]}, r"box: velocity must have shape \(3,\)"),
    (([0, 0, 0], [1, 1, 1]), {"acceleration": [0, np.nan, 0]}, "box: acceleration contains NaN"),
    (([0, 0, 0], ["a", 1, 1]), {}, "box: upper must be real numbers"),
])
def test_bad_keepout_boxes_are_refused_naming_the_parameter(args, kw, match):
    with pytest.raises(sf.ConfigurationError, match=match):
        sf.BoxObstacle(*args, **kw)


def test_keepout_box_update_follows_the_motion_rule_and_refuses_bad_values():
    """``update``: a keyword not given keeps its value, new corners without their motion make the box still; a
    bad value is refused with the constructor's message and nothing is written; the arrays stay read-only."""
    box = sf.BoxObstacle([0, 0, 0], [1, 1, 1], name="bin", velocity=[1, 0, 0], acceleration=[0, 1, 0])
    assert box.size == 1 and box.labels == ("bin.out",) and "bin" in repr(box)
    box.update(velocity=[0, 0, 2])
    np.testing.assert_array_equal(box.acceleration, [0, 1, 0])
    np.testing.assert_array_equal(box.velocity, [0, 0, 2])
    box.update(upper=[2, 2, 2])  # a new place without its motion: still
    np.testing.assert_array_equal(box.lower, [0, 0, 0])
    np.testing.assert_array_equal(box.upper, [2, 2, 2])
    assert not box.velocity.any() and not box.acceleration.any()
    box.update(acceleration=[0, 0, -1])  # (a box built still takes an acceleration too: the rows are predicted)
    for bad, match in (({"lower": [3, 0, 0]}, "not on axis x"), ({"velocity": [np.nan] * 3}, "velocity"),
                       ({"lower": [0.5, 0.5, 0.5], "velocity": [1, 2]}, r"velocity must have shape")):
        with pytest.raises(sf.ConfigurationError, match=match):
            box.update(**bad)
        np.testing.assert_array_equal(box.lower, [0, 0, 0])  # nothing written
        np.testing.assert_array_equal(box.acceleration, [0, 0, -1])
    with pytest.raises(ValueError, match="read-only"):
        box.lower[0] = 1.0
    with pytest.raises(sf.ConfigurationError, match="fixed at construction"):
        box.upper = np.ones(3)
    with pytest.raises(sf.ConfigurationError, match="takes no option 'centre'; valid options: acceleration, lower"):
        box.update(centre=[0, 0, 0])
    with pytest.raises(sf.ConfigurationError, match="BoxObstacle takes no option 'gamma'"):
        sf.BoxObstacle([0, 0, 0], [1, 1, 1], gamma=-5.0)  # (the rows' braking is ArmClearance's)


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_copies_of_a_keepout_box_are_independent_and_the_same(robot, body, rng, how):
    copier = copy.deepcopy if how == "deepcopy" else (lambda x: pickle.loads(pickle.dumps(x)))
    box = random_box(rng, velocity=[0.1, 0.0, 0.0])
    twin = copier(box)
    for name in ("lower", "upper", "velocity", "acceleration"):
        np.testing.assert_array_equal(getattr(twin, name), getattr(box, name))
    with pytest.raises(ValueError, match="read-only"):
        twin.upper[0] = 0.0
    q = robot.random_configuration(rng)
    np.testing.assert_array_equal(sf.ArmClearance(body, twin, -5.0).value_at(q),
                                  sf.ArmClearance(body, box, -5.0).value_at(q))
    twin.update(lower=twin.lower - 1.0)
    assert not np.array_equal(twin.lower, box.lower)  # the copy's arrays are its own


def test_rows_refuse_another_robots_model(body):
    other = sf.Manipulator.panda(dt=T)
    model = two_link()
    con = sf.ArmClearance(body, sf.Sphere([0, 0, 0], 0.1, -5.0, keep="out", name="ball"), -5.0)
    sf.ConstraintSet([con]).evaluate_state(other, other.state())  # the same Panda, another object: fine
    with pytest.raises(sf.ConfigurationError, match="nv = 7 joints but the system has 2 inputs"):
        sf.ConstraintSet([con]).evaluate_state(sf.Manipulator(model, "tool"), sf.JointState(np.zeros(2), np.zeros(2)))


# --- copies -----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_copies_behave_the_same(robot, body, rng, how):
    copier = copy.deepcopy if how == "deepcopy" else (lambda x: pickle.loads(pickle.dumps(x)))
    cons = [sf.ArmClearance(body, obstacles(rng), -5.0, margin=0.01), sf.SelfClearance(body, -4.0)]
    filt = sf.SafetyFilter(cons, law=sf.DiscreteInvarianceLaw(dt=T), system=robot)
    twin = copier(filt)
    body2 = copier(body)
    np.testing.assert_array_equal(body2.positions(robot.q_home), body.positions(robot.q_home))
    with pytest.raises(ValueError, match="read-only"):
        body2.offsets[0, 0] = 0.0
    state = robot.state(robot.random_configuration(rng), rng.normal(size=7))
    u = rng.normal(size=7) * 5
    a, b = filt.step(state, u), twin.step(state.copy(), u)
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.h, b.h)
    assert a.status == b.status
    c = copier(cons[1])
    np.testing.assert_array_equal(c.pairs, cons[1].pairs)
    with pytest.raises(ValueError, match="read-only"):
        c.pairs[0, 0] = 0


# --- every law and backend --------------------------------------------------------------------------------------


def scene(robot, body):
    """The table (below every sphere but the base's), a ball in front of the hand, self-clearance."""
    arm_body = sf.BodySpheres(robot, [s for s in body.spheres if s[0] != "panda_link0"])
    p_tcp, _ = robot.frame_pose(robot.q_home)
    table = sf.ArmClearance(arm_body, sf.HalfSpace([0, 0, -1.0], 0.0, -2.0, name="table"), -2.0, name="table")
    ball = sf.Sphere(p_tcp + np.array([0.16, 0.0, 0.0]), 0.04, -2.0, keep="out", name="ball")
    return [table, sf.ArmClearance(body, ball, -2.0, margin=0.01), sf.SelfClearance(body, -2.0),
            *sf.joint_limits(robot)]


@pytest.mark.parametrize("backend", ["analytic", "qp:daqp"])
@pytest.mark.parametrize("law", sf.laws.LAW_NAMES)
def test_every_law_and_backend_runs_the_body_rows(robot, body, law, backend):
    """From home, pushed at 3 rad/s^2 on every joint towards the ball for 0.2 s: finite commands, statuses ok or
    corrected (the qp backend with the Panda's acceleration limits), and the ball's rows bind."""
    be = sf.backend(backend, u_min=robot.u_min, u_max=robot.u_max) if backend != "analytic" else sf.AnalyticBackend()
    filt = sf.SafetyFilter(scene(robot, body), law=sf.make_law(law, dt=T), backend=be, system=robot)
    state = robot.state()
    J = robot.frame_jacobian(state.q)
    u_nom = np.linalg.pinv(J[:3]) @ np.array([3.0, 0.0, 0.0])
    statuses = set()
    for _ in range(200):
        res = filt.step(state, u_nom)
        assert np.isfinite(res.u).all()
        statuses.add(res.status)
        if res.status is sf.Status.FALLBACK:
            assert "cannot brake rows [arm.ball" in res.detail  # names the row and the braking it lacks
        robot.step(state, res.u, out=state)
    allowed = {sf.Status.OK, sf.Status.CORRECTED}
    if backend == "qp:daqp" and law in ("reduced-paper", "ecbf", "dcbf"):
        # documented (docs/whole-arm.md): these three ask the ball's row for more braking than the acceleration
        # limits reach (the seed's (22) past its bound; the CBFs' poles, blind to gamma): infeasible, fallback,
        # and the CBFs then recover from a crossing
        allowed |= {sf.Status.FALLBACK, sf.Status.RECOVERING}
    assert statuses <= allowed, statuses
    assert statuses & {sf.Status.CORRECTED, sf.Status.FALLBACK}  # the ball's rows bind


# --- the filter keeps the spheres clear -------------------------------------------------------------------------

BOUND = {"discrete": 1e-9, "ecbf": 1e-5}
"""The documented penetration bounds on body rows (m, docs/whole-arm.md): the discrete law's exact prediction
(round-off), the exponential CBF's first-order Euler model of the nonlinear rows."""


def _balls(rng, body, q0, n: int) -> list:
    """``n`` keep-out balls that clear every sphere by 2 cm at ``q0``, as one Sphere."""
    P = body.positions(q0)
    centres, radii = [], []
    while len(centres) < n:
        c = rng.uniform([-0.2, -0.6, 0.05], [0.8, 0.6, 1.0])
        r = rng.uniform(0.03, 0.12)
        if (np.linalg.norm(P - c, axis=1) - body.radii - r > 0.02).all():
            centres.append(c)
            radii.append(r)
    return [sf.Sphere(np.array(centres), np.array(radii), -2.0, keep="out", name="balls")]


def _boxes(rng, body, q0, n: int, speed: float = 0.0) -> list:
    """``n`` keep-out boxes (3 to 30 cm a side) that clear every sphere by 2 cm at ``q0``, moving at up to
    ``speed`` (m/s, a constant velocity) in random directions."""
    out = []
    while len(out) < n:
        c = rng.uniform([-0.2, -0.6, 0.05], [0.8, 0.6, 1.0])
        half = rng.uniform(0.015, 0.15, 3)
        v = _unit(rng) * rng.uniform(0.0, speed)
        box = sf.BoxObstacle(c - half, c + half, name=f"box{len(out)}", **({"velocity": v} if speed else {}))
        if sf.ArmClearance(body, box, -2.0).value_at(q0).max() < -0.02:
            out.append(box)
    return out


def _unit(rng) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _advance(obstacles, dt: float) -> None:
    """Move the moving keep-out boxes by one step of their constant velocity (as a user's loop would)."""
    for box in obstacles:
        if isinstance(box, sf.BoxObstacle) and box.velocity.any():
            box.update(lower=box.lower + dt * box.velocity, upper=box.upper + dt * box.velocity,
                       velocity=box.velocity)


def run_pushes(robot, body, seed, law, steps, n_balls, kind="balls"):
    """Random pushes (changed every 50 steps) among ``n_balls`` obstacles of ``kind`` (``"balls"``,
    ``"boxes"``, ``"moving-boxes"``: at up to 0.3 m/s), the table and self-clearance, on qp:daqp with the
    Panda's acceleration limits; the largest body row ``h`` while every step is ok or corrected."""
    rng = np.random.default_rng(seed)
    q0 = robot.q_home + rng.uniform(-0.3, 0.3, 7)
    obstacles = (_balls(rng, body, q0, n_balls) if kind == "balls" else
                 _boxes(rng, body, q0, n_balls, speed=0.3 if kind == "moving-boxes" else 0.0))
    arm_body = sf.BodySpheres(robot, [s for s in body.spheres if s[0] != "panda_link0"])
    cons = [sf.ArmClearance(arm_body, sf.HalfSpace([0, 0, -1.0], 0.0, -2.0, name="table"), -2.0, name="table"),
            sf.ArmClearance(body, obstacles, -2.0), sf.SelfClearance(body, -2.0), *sf.joint_limits(robot)]
    filt = sf.SafetyFilter(cons, law=sf.make_law(law, dt=T),
                           backend=sf.backend("qp:daqp", u_min=robot.u_min, u_max=robot.u_max), system=robot)
    body_rows = np.concatenate([np.arange(filt.constraints.rows_of(c).start, filt.constraints.rows_of(c).stop)
                                for c in cons[:3]])
    state = robot.state(q0)
    worst = -np.inf
    for k in range(steps):
        if k % 50 == 0:
            u_nom = rng.uniform(-1, 1, 7) * robot.acceleration_limit * 0.5
        res = filt.step(state, u_nom)
        if res.status not in (sf.Status.OK, sf.Status.CORRECTED):
            break  # the claim holds while the QP is feasible
        robot.step(state, res.u, out=state)
        _advance(obstacles, T)
        h = filt.constraints.evaluate_state(robot, state).h[body_rows]
        worst = max(worst, float(h.max()))
    return worst


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), law=st.sampled_from(["discrete", "ecbf"]))
def test_no_sphere_penetrates_beyond_the_laws_bound(robot, body, seed, law):
    assert run_pushes(robot, body, seed, law, 150, 2) <= BOUND[law]


@pytest.mark.slow
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), law=st.sampled_from(["discrete", "ecbf"]))
def test_no_sphere_penetrates_beyond_the_laws_bound_long(robot, body, seed, law):
    assert run_pushes(robot, body, seed, law, 1000, 6) <= BOUND[law]


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), law=st.sampled_from(["discrete", "ecbf"]),
       kind=st.sampled_from(["boxes", "moving-boxes"]))
def test_no_sphere_penetrates_a_keepout_box_beyond_the_laws_bound(robot, body, seed, law, kind):
    """The ball test's claim for keep-out boxes, still and moving: while the QP is feasible no body sphere
    enters a box by more than the law's documented bound."""
    assert run_pushes(robot, body, seed, law, 150, 3, kind) <= BOUND[law]


@pytest.mark.slow
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), law=st.sampled_from(["discrete", "ecbf"]),
       kind=st.sampled_from(["boxes", "moving-boxes"]))
def test_no_sphere_penetrates_a_keepout_box_beyond_the_laws_bound_long(robot, body, seed, law, kind):
    assert run_pushes(robot, body, seed, law, 1000, 6, kind) <= BOUND[law]


def test_the_discrete_laws_exact_prediction_covers_the_body_rows(robot, body):
    """The body rows are nonlinear in q: the discrete law predicts them (joint limits, linear in q, it does not)."""
    from safetyfilter.prediction import prediction_constraints

    cons = scene(robot, body)
    cs = sf.ConstraintSet(cons)
    assert prediction_constraints(cs, robot) == cons[:3]


def test_bad_inputs_found_by_the_probe_are_refused(robot, body):
    """Pairs of one link (always overlapping), a sphere given twice, an empty or non-string name, obstacles that
    are not iterable: each refused, naming what is wrong."""
    same_link = [i for i, link in enumerate(body.links) if link == "panda_link0"][:2]
    with pytest.raises(sf.ConfigurationError, match="two spheres of one rigid body"):
        sf.SelfClearance(body, -2.0, pairs=[same_link])
    with pytest.raises(sf.ConfigurationError, match="given twice"):
        sf.BodySpheres(robot, [("panda_link3", [0, 0, 0], 0.05), ("panda_link3", [0, 0, 0], 0.05)])
    ball = sf.Sphere([0.5, 0, 0.4], 0.05, -2.0, keep="out", name="ball")
    for name in ("", 5):
        with pytest.raises(sf.ConfigurationError, match="name must be a non-empty string"):
            sf.ArmClearance(body, ball, -2.0, name=name)
        with pytest.raises(sf.ConfigurationError, match="name must be a non-empty string"):
            sf.SelfClearance(body, -2.0, name=name)
    with pytest.raises(TypeError, match="obstacles must be"):
        sf.ArmClearance(body, None, -2.0)


def _frame_pose(robot, frame: str, q) -> tuple:
    """A frame's world position and rotation at ``q`` (Pinocchio's forward kinematics on a data of its own)."""
    import pinocchio as pin

    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    M = data.oMf[robot.model.getFrameId(frame)]
    return M.translation.copy(), M.rotation.copy()


def test_more_bad_inputs_found_by_the_second_probe_are_refused(robot, body):
    """A self pair on one rigid body under two frame names (panda_link7 and panda_hand hang on one joint), a
    bool as a sphere index, two rows given one label through dotted names, and a moved base: refused, saying
    what is wrong."""
    l7 = body.links.index("panda_link7")
    hand = body.links.index("panda_hand")
    with pytest.raises(sf.ConfigurationError, match="one rigid body"):
        sf.SelfClearance(body, -2.0, pairs=[[l7, hand]])
    with pytest.raises(sf.ConfigurationError, match="integer sphere indices"):
        sf.SelfClearance(body, -2.0, pairs=np.array([[True, 20]], dtype=object))
    ball = lambda name: sf.Sphere([0.5, 0, 0.4], 0.05, -2.0, keep="out", name=name)  # noqa: E731
    a1 = sf.ArmClearance(body, ball("a.b"), -2.0, name="arm")
    a2 = sf.ArmClearance(body, ball("b"), -2.0, name="arm.a")
    with pytest.raises(sf.ConfigurationError, match="row labels must be unique"):
        sf.ConstraintSet([a1, a2])
    moved = sf.Manipulator.panda(dt=T, base_position=[0.1, 0.0, 0.0])
    with pytest.raises(sf.ConfigurationError, match="the base is placed elsewhere"):
        sf.SafetyFilter([a1], dt=T, system=moved)
