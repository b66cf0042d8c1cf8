"""The two engines agree on the whole-arm rows (:class:`~safetyfilter.ArmClearance`,
:class:`~safetyfilter.SelfClearance`) on the Panda's body spheres.

The compiled core computes the robot's kinematics (Pinocchio's C++ library), the spheres' point kinematics and
the rows; the numpy engine does it through Pinocchio's Python bindings and numpy (constraints/body.py, the
reference). Random states (configurations over the joint range, velocities up to a few rad/s, spheres placed
on obstacle centres and on each other), every law, the analytic backend and qp:daqp: the same rows (h, hdot,
A, b to 1e-12), the same command and status (``test_engines.assert_same``). A change to one engine alone breaks
these tests.
"""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import safetyfilter as sf
from tests.conftest import assert_no_growth

from .test_engines import LAWS, SETTINGS, T, assert_same, make_backend, make_law

if not hasattr(sf, "BodySpheres"):  # (the whole-arm rows: in the tree once their branch is merged)
    pytest.skip("no whole-arm rows (sf.BodySpheres) in this tree", allow_module_level=True)

ROBOT = sf.Manipulator.panda(dt=T)
BODY = sf.BodySpheres.panda(ROBOT)
P0, _ = ROBOT.frame_pose(ROBOT.q_home)
HOME = BODY.positions(ROBOT.q_home)
SPHERE12 = sf.BodySpheres(ROBOT, [BODY.spheres[12]])


KINDS = ("table", "balls", "room", "box", "keepout", "self")
SHELF = ([0.4, -0.4, 0.25], [0.75, 0.4, 0.3])
"""A keep-out box (a shelf board, 5 cm thick) in front of the hand at the home pose, clear of every sphere there."""


def scene(kinds=KINDS) -> list:
    """Whole-arm rows on the Panda: a table (half-space), balls to keep out of, a workspace ball to keep in,
    a box (linear rows), a keep-out box (a shelf), the self pairs; ``centre``: a ball on a sphere's home centre
    (the coincidence rule)."""
    rows = []
    obstacles = []
    if "table" in kinds:
        obstacles.append(sf.HalfSpace(normal=[0.0, 0.0, -1.0], offset=[0.1], gamma=-5.0, name="table"))
    if "balls" in kinds:
        centres = np.array([[0.45, 0.1, 0.3], [0.3, -0.25, 0.55], [-0.2, 0.4, 0.7]])
        obstacles.append(sf.Sphere(centres, [0.08, 0.1, 0.05], gamma=-5.0, keep="out", name="balls"))
    if "centre" in kinds:  # a small ball on sphere 12's centre at the home pose
        obstacles.append(sf.Sphere(HOME[12], 0.01, gamma=-5.0, keep="out", name="dot"))
    if "room" in kinds:
        obstacles.append(sf.Sphere([0.0, 0.0, 0.4], 1.3, gamma=-5.0, name="room"))
    if "box" in kinds:
        obstacles.append(sf.CartesianBox([-1.0, -1.0, -0.1], [1.0, 1.0, 1.4], gamma=-5.0, name="cell"))
    if "keepout" in kinds:
        obstacles.append(sf.BoxObstacle(*SHELF, name="shelf"))
    if obstacles:
        rows.append(sf.ArmClearance(BODY, obstacles, gamma=-6.0, margin=0.01))
    if "self" in kinds:
        rows.append(sf.SelfClearance(BODY, gamma=-6.0, margin=0.005))
    box = sf.CartesianBox(P0 + np.array([-0.3, -0.4, -0.3]), P0 + np.array([0.2, 0.4, 0.3]), gamma=-5.0)
    return [box, *rows, *sf.joint_limits(ROBOT)]


def pair(law: str, backend: str, kinds=KINDS, rows=None):
    """Both engines on ``scene(kinds)`` (or on ``rows()``)."""
    made = [sf.SafetyFilter(scene(kinds) if rows is None else rows(), make_law(law), make_backend(backend),
                            system=ROBOT, engine=engine)
            for engine in ("compiled", "numpy")]
    assert [f.engine for f in made] == ["compiled", "numpy"]
    return made


def assert_same_rows(a: sf.SafetyFilter, b: sf.SafetyFilter, where: str) -> None:
    for name in ("A", "b", "h", "hdot"):
        x, y = getattr(a._rows, name), getattr(b._rows, name)
        scale = 1.0 + float(np.abs(y).max())
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12 * scale, err_msg=f"{where}: {name}")


@st.composite
def joint_states(draw):
    """Configurations over the joint range (a margin of 0.05 rad), velocities of every size, and the corners:
    at rest, the home pose."""
    family = draw(st.sampled_from(("random", "home", "rest", "fast")))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    q = ROBOT.q_home.copy() if family == "home" else ROBOT.random_configuration(rng, margin=0.05)
    v = np.zeros(ROBOT.nv) if family in ("home", "rest") and draw(st.booleans()) else rng.normal(size=ROBOT.nv)
    if family == "fast":
        v *= 3.0
    u = rng.normal(size=ROBOT.nv) * draw(st.sampled_from((0.0, 5.0, 40.0)))
    return ROBOT.state(q=q, v=v), u


@SETTINGS
@given(law=st.sampled_from(LAWS), backend=st.sampled_from(("analytic", "qp:daqp")), sample=joint_states())
def test_one_step_on_the_body_rows_is_the_same_on_both_engines(law, backend, sample):
    state, u = sample
    compiled, reference = pair(law, backend)
    a, b = compiled.step(state, u), reference.step(state, u)
    assert_same(a, b, backend, f"{law} {backend}")
    assert_same_rows(compiled, reference, f"{law} {backend}")


@pytest.mark.parametrize("kinds", [("table",), ("balls",), ("room",), ("box",), ("keepout",), ("self",)])
def test_each_obstacle_kind_is_the_same_on_both_engines(kinds):
    """Each kind of body row alone (a sign or an index wrong in one of them shows here by name)."""
    rng = np.random.default_rng(3)
    compiled, reference = pair("reduced", "analytic", kinds)
    for k in range(40):
        state = ROBOT.state(q=ROBOT.random_configuration(rng, margin=0.05), v=rng.normal(size=ROBOT.nv))
        u = rng.normal(size=ROBOT.nv) * 5.0
        assert_same(compiled.step(state, u), reference.step(state, u), "analytic", f"{kinds} {k}")
        assert_same_rows(compiled, reference, f"{kinds} {k}")


def test_a_sphere_on_an_obstacle_centre_gives_the_same_finite_rows():
    """Sphere 12 exactly on a ball's centre at the home pose: the direction is chosen (relative velocity,
    at rest world x) the same way on both engines; nothing is NaN."""
    compiled, reference = pair("reduced", "analytic", ("centre",))
    for v in (np.zeros(ROBOT.nv), np.full(ROBOT.nv, 0.3)):
        state = ROBOT.state(v=v)
        a, b = compiled.step(state, np.zeros(ROBOT.nv)), reference.step(state, np.zeros(ROBOT.nv))
        assert np.isfinite(compiled._rows.A).all() and np.isfinite(compiled._rows.b).all()
        assert_same(a, b, "analytic", f"centre v={v[0]}")
        assert_same_rows(compiled, reference, f"centre v={v[0]}")


def keepout_at(where: str, velocity=None) -> list:
    """A keep-out box placed on sphere 12's home centre ``c``: that centre inside it (off-centre, or on its centre
    where all six faces tie), on a face, on an edge, on a corner (the singular points of the box's rows)."""
    c = HOME[12]
    below, above = {"inside": ([0.05, 0.1, 0.2], [0.2, 0.15, 0.1]), "centre": ([0.1] * 3, [0.1] * 3),
                    "face": ([0.1, 0.1, 0.0], [0.1, 0.1, 0.2]), "edge": ([0.0, 0.1, 0.0], [0.2] * 3),
                    "corner": ([0.0] * 3, [0.2] * 3)}[where]
    lower, upper = c - np.array(below), c + np.array(above)
    kw = {} if velocity is None else {"velocity": velocity, "acceleration": [0.0, 0.4, -0.2]}
    # (sphere 12 alone: its row is the one in question, and a recovery of one row is well conditioned, where
    # many spheres deep in the box would make the engines' commands differ by round-off times its condition)
    return [sf.ArmClearance(SPHERE12, sf.BoxObstacle(lower, upper, name="bin", **kw), gamma=-6.0)]


@pytest.mark.parametrize("moving", [False, True])
@pytest.mark.parametrize("where", ["inside", "centre", "face", "edge", "corner"])
def test_a_sphere_on_a_keepout_boxs_face_edge_or_corner_gives_the_same_finite_rows(where, moving):
    """Sphere 12's centre inside a keep-out box, on its face, edge or corner (still, or the box moving): finite
    rows, the nearest face's normal (ties: the first of x-, x+, y-, y+, z-, z+) on both engines; h is the
    documented signed distance there."""
    velocity = [0.3, -0.2, 0.1] if moving else None
    compiled, reference = pair("reduced", "analytic", rows=lambda: keepout_at(where, velocity))
    depth = {"inside": 0.05, "centre": 0.1}.get(where, 0.0)
    for v in (np.zeros(ROBOT.nv), np.full(ROBOT.nv, 0.3), np.full(ROBOT.nv, -0.3)):
        state = ROBOT.state(v=v)
        a, b = compiled.step(state, np.zeros(ROBOT.nv)), reference.step(state, np.zeros(ROBOT.nv))
        for f in (compiled, reference):
            assert np.isfinite(f._rows.A).all() and np.isfinite(f._rows.b).all() and np.isfinite(f._rows.hdot).all()
            assert f._rows.h[0] == pytest.approx(BODY.radii[12] + depth, abs=1e-12)
            assert np.linalg.norm(f._rows.A[0]) > 0  # a direction to recover along
        assert_same(a, b, "analytic", f"{where} v={v[0]}")
        assert_same_rows(compiled, reference, f"{where} v={v[0]}")
    if where == "centre":  # a six-way tie: the first face, x-
        kin = ROBOT.bind().kinematics(ROBOT.state())
        J = BODY.kinematics(kin.model, kin.data, np.zeros(ROBOT.nv))["J"][12]
        np.testing.assert_allclose(reference._rows.A[0], J[0], rtol=0, atol=1e-12)


@pytest.mark.parametrize("backend", ["analytic", "qp:daqp"])
@pytest.mark.parametrize("law", LAWS)
def test_an_episode_against_the_table_is_the_same_on_both_engines(law, backend):
    """A closed loop pushed down onto the table and into the balls: the numpy engine's command drives the
    state, the compiled engine steps on the same states."""
    compiled, reference = pair(law, backend)
    state = ROBOT.state(v=np.zeros(ROBOT.nv))
    rng = np.random.default_rng(LAWS.index(law))
    push = np.zeros(ROBOT.nv)
    ra, rb = compiled.new_result(), reference.new_result()
    for k in range(150):
        if k % 30 == 0:
            push = rng.normal(size=ROBOT.nv) * 20.0
        a, b = compiled.step(state, push, out=ra), reference.step(state, push, out=rb)
        assert_same(a, b, backend, f"{law} {backend} step {k}")
        ROBOT.step(state, b.u, out=state)


def test_the_body_rows_read_the_obstacles_live_arrays():
    """The core reads an obstacle's geometry by pointer (the arrays the constraint keeps), not a copy taken
    when the filter was built: an update in place of those arrays is seen by the next compiled step."""
    ball = sf.Sphere([0.45, 0.1, 0.3], 0.08, gamma=-5.0, keep="out", name="ball")
    arm = sf.ArmClearance(BODY, [ball], gamma=-6.0)
    filt = sf.SafetyFilter([arm], sf.ChatteringReduction(dt=T), system=ROBOT, engine="compiled")
    state = ROBOT.state()
    before = filt.step(state, np.zeros(ROBOT.nv)).h.copy()
    centre = ball.center
    writeable = centre.flags.writeable
    centre.flags.writeable = True
    try:
        centre[0, 0] += 0.1
        after = filt.step(state, np.zeros(ROBOT.nv)).h.copy()
        reference = sf.SafetyFilter([sf.ArmClearance(BODY, [ball], gamma=-6.0)], sf.ChatteringReduction(dt=T),
                                    system=ROBOT, engine="numpy").step(state, np.zeros(ROBOT.nv)).h
    finally:
        centre[0, 0] -= 0.1
        centre.flags.writeable = writeable
    assert not np.array_equal(before, after)
    np.testing.assert_allclose(after, reference, rtol=0, atol=1e-12)


def test_the_body_rows_read_a_keepout_boxs_update():
    """BoxObstacle.update writes the corners and the motion in place: the next compiled step reads them (the
    same rows as a numpy filter built on the moved box); the copy a filter was not built on is not moved."""
    shelf = sf.BoxObstacle(*SHELF, name="shelf")
    arm = sf.ArmClearance(BODY, [shelf], gamma=-6.0)
    law = sf.DiscreteInvarianceLaw(dt=T)  # (its prediction reads the box's motion too)
    compiled = sf.SafetyFilter([arm], law, system=ROBOT, engine="compiled")
    twin = copy.deepcopy(compiled)
    state = ROBOT.state(v=np.full(ROBOT.nv, 0.2))
    before = compiled.step(state, np.zeros(ROBOT.nv)).h.copy()
    shelf.update(lower=np.array(SHELF[0]) - np.array([0.1, 0.0, 0.05]), velocity=[-0.5, 0.0, 0.2],
                 acceleration=[0, 0, 1.0])
    after = compiled.step(state, np.zeros(ROBOT.nv))
    reference = sf.SafetyFilter([sf.ArmClearance(BODY, [shelf], gamma=-6.0)], law, system=ROBOT,
                                engine="numpy").step(state, np.zeros(ROBOT.nv))
    assert not np.array_equal(before, after.h)
    np.testing.assert_allclose(after.h, reference.h, rtol=0, atol=1e-12)
    np.testing.assert_allclose(after.u, reference.u, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(twin.step(state, np.zeros(ROBOT.nv)).h, before)


def test_a_compiled_body_step_allocates_nothing_and_releases_the_gil():

    # (no ball on a sphere's centre: the step is ok, not recovering, whose detail Python composes when read)
    filt = sf.SafetyFilter(scene(("table", "room", "box", "keepout", "self")), sf.ChatteringReduction(dt=T),
                           system=ROBOT, engine="compiled")
    state, u, out = ROBOT.state(v=np.full(ROBOT.nv, 0.2)), np.zeros(ROBOT.nv), filt.new_result()
    for _ in range(50):
        filt.step(state, u, out=out)
    assert out.status in ("ok", "corrected")
    assert filt._core.released_gil
    assert_no_growth(lambda: filt.step(state, u, out=out), 500)


def test_body_rows_of_another_robot_are_refused():
    """The body's spheres sit where its own robot puts them: a filter on another model (a moved base, a renamed
    frame) is refused at construction on both engines, naming the mismatch; the same model (another object,
    another controlled frame) runs compiled."""
    import pinocchio as pin

    arm = sf.ArmClearance(BODY, [sf.HalfSpace(normal=[0, 0, -1.0], offset=[0.1], gamma=-5.0, name="t")], gamma=-5.0)
    same = sf.Manipulator.panda(dt=T, frame="panda_link7")
    assert sf.SafetyFilter([arm], sf.ChatteringReduction(dt=T), system=same).engine == "compiled"
    moved = sf.Manipulator.panda(dt=T, base_position=[0.1, 0.0, 0.0])
    model = pin.Model(ROBOT.model)
    fid = int(BODY.frame_ids[5])
    frame = model.frames[fid]
    frame.name = "renamed"
    model.frames[fid] = frame
    renamed = sf.Manipulator(model, "panda_hand_tcp", dt=T)
    for other in (moved, renamed):
        for engine in ("auto", "numpy", "compiled"):
            with pytest.raises(sf.ConfigurationError, match=r"arm: the system's model .*not the body's robot"):
                sf.SafetyFilter([arm], sf.ChatteringReduction(dt=T), system=other, engine=engine)


@SETTINGS
@given(sample=joint_states())
def test_the_cores_body_points_are_the_numpy_ones(sample):
    """The spheres' point kinematics the core computes (p, pdot, drift, J_p) equal BodySpheres.kinematics on
    Pinocchio's Python bindings to 1e-12."""
    state, u = sample
    filt = sf.SafetyFilter(scene(("table",)), sf.ChatteringReduction(dt=T), system=ROBOT, engine="compiled")
    filt.step(state, u)
    p, pdot, drift, J = filt._core.body_points(0)
    kin = ROBOT.bind().kinematics(state)
    ref = BODY.kinematics(kin.model, kin.data, state.v)
    for x, name in ((p, "p"), (pdot, "pdot"), (drift, "drift"), (J, "J")):
        y = ref[name]
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12 * (1.0 + np.abs(y).max()), err_msg=name)


@pytest.mark.parametrize("clone", [copy.deepcopy, lambda f: pickle.loads(pickle.dumps(f))])
def test_copies_of_a_compiled_arm_filter_step_the_same(clone):
    """A copy builds its own core (the model handed over again, its own Pinocchio data): the same step."""
    filt = sf.SafetyFilter(scene(), sf.ChatteringReduction(dt=T), system=ROBOT, engine="compiled")
    twin = clone(filt)
    assert twin.engine == "compiled" and twin._core is not filt._core and twin._core.computes_kinematics
    rng = np.random.default_rng(11)
    for _ in range(5):
        state = ROBOT.state(q=ROBOT.random_configuration(rng, margin=0.05), v=rng.normal(size=ROBOT.nv))
        u = rng.normal(size=ROBOT.nv) * 5.0
        a, b = filt.step(state, u), twin.step(state, u)
        np.testing.assert_array_equal(a.u, b.u)
        assert a.status == b.status


def _predicted_episode(law_rows, backend: str, steps: int, rtol: float, seed: int = 3):
    """A closed loop of the discrete law on the Panda (random pushes, changed every 150 steps), both engines
    on the numpy engine's states: the same status, detail kind and command on every step; the core's counters."""
    from .test_engines import kind_of

    made = [sf.SafetyFilter(law_rows(), sf.DiscreteInvarianceLaw(dt=T), make_backend(backend), system=ROBOT,
                            engine=engine) for engine in ("compiled", "numpy")]
    compiled, reference = made
    assert compiled._pred is not None and compiled._core.predicts
    rng = np.random.default_rng(seed)
    state = ROBOT.state(ROBOT.q_home.copy(), np.zeros(ROBOT.nv))
    push = np.zeros(ROBOT.nv)
    for k in range(steps):
        if k % 150 == 0:
            push = rng.normal(0.0, 20.0, ROBOT.nv)
        a, b = compiled.step(state, push), reference.step(state, push)
        assert a.status == b.status, f"step {k}: {a.status} != {b.status}; {a.detail!r} / {b.detail!r}"
        assert kind_of(a.detail) == kind_of(b.detail), f"step {k}: {a.detail!r} != {b.detail!r}"
        scale = 1.0 + float(np.abs(b.u).max())
        assert float(np.abs(a.u - b.u).max()) <= rtol * scale, f"step {k}: u {a.u} != {b.u}"
        ROBOT.step(state, b.u, out=state)
    return compiled._core


def _panda_box() -> list:
    box = sf.CartesianBox(P0 + np.array([-0.3, -0.4, -0.3]), P0 + np.array([0.2, 0.4, 0.3]), gamma=-5.0)
    return [box, *sf.joint_limits(ROBOT)]


def _moving_scene() -> list:
    rows = scene(("table", "balls", "self"))
    ball = sf.Sphere([0.45, 0.0, 0.45], 0.06, gamma=-5.0, keep="out", name="mover", velocity=[-0.3, 0.1, 0.0],
                     acceleration=[0.0, 0.0, -0.5])
    shelf = sf.BoxObstacle([0.45, -0.3, 0.55], [0.7, 0.3, 0.75], name="lift", velocity=[-0.2, 0.05, -0.1],
                           acceleration=[0.0, 0.2, -0.3])
    rows.insert(1, sf.ArmClearance(BODY, [ball, shelf], gamma=-6.0, margin=0.01, name="moving"))
    return rows


@pytest.mark.parametrize("backend", ["analytic", "qp:daqp", "qp:daqp+bounds"])
def test_the_predicted_steps_on_the_panda_box_run_in_the_core_and_are_the_numpy_ones(backend):
    """The Panda's task rows (a box on the hand): the core predicts through Pinocchio at q+ and q++ (its own
    Data) and maps the rows by the frame Jacobian at q++; no predicted step goes to the numpy engine (but those
    whose QP Python resumes)."""
    core = _predicted_episode(_panda_box, backend, 600, 1e-11 if backend == "analytic" else 1e-6)
    assert core.predicted_steps > 100
    if "bounds" not in backend:
        assert core.numpy_steps == 0


@pytest.mark.parametrize("backend", ["analytic", "qp:daqp"])
@pytest.mark.parametrize("rows", ["body", "moving"])
def test_the_predicted_steps_on_the_body_rows_run_in_the_core_and_are_the_numpy_ones(rows, backend):
    """The whole-arm rows (ArmClearance against a table and balls, a moving ball, SelfClearance): the sampled
    pseudo input (h2 - 2 h1 + h) / T^2 divides the last bit of h at the predicted body points (the engines
    compute them with other summation orders: 1e-16 m) by T^2 = 1e-6, so the commands agree to 1e-8 relative
    there (1e-11 on the task rows above, whose h is bit for bit Pinocchio's pose)."""
    make = {"body": lambda: scene(KINDS), "moving": _moving_scene}[rows]
    core = _predicted_episode(make, backend, 450, 1e-8 if backend == "analytic" else 1e-6)
    assert core.predicted_steps > 100
    assert core.numpy_steps == 0
