"""benchmarks/cbfpy_compare.py: the logic under its timings (not a timed test).

Without CBFpy: the script's own rows against finite differences, the scene's row count, the self pairs' rule,
and its command line, which must say the CBFpy side is skipped and still time ours. With CBFpy (the ``cbfpy``
extra; skipped cleanly without it): the JAX forward kinematics against Pinocchio's frame placements, and the
two filters' commands on the same states.
"""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safetyfilter as sf

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "cbfpy_compare.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("cbfpy_compare", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["cbfpy_compare"] = mod  # dataclasses look their module up there
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.modules.pop("cbfpy_compare", None)


@pytest.fixture(scope="module")
def panda(bench):
    robot = sf.Manipulator.panda(dt=bench.DT)
    spheres, _ = bench.body_spheres(robot)
    return robot, spheres, bench.default_pairs(robot, spheres)


def _rows(con, q, v):
    m = con.size
    h, hdot, A, b = np.empty(m), np.empty(m), np.empty((m, q.size)), np.empty(m)
    kin = sf.systems.FrameKinematics(q=q, qd=v)
    con.evaluate(kin, h, hdot, A, b)
    return h, hdot, A, b


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_stand_in_rows_match_finite_differences(bench, panda, seed):
    # hdot = d/dt h along (q, v); A u + b = d/dt hdot along (q, v, u): central differences, every row kind
    robot, spheres, pairs = panda
    rng = np.random.default_rng(seed)
    con = bench.BodyRowsStandIn(robot, bench.arm_scene(robot, spheres, pairs, 220, seed=seed % 7))
    q, v, u = robot.random_configuration(rng), rng.normal(size=robot.nv), rng.normal(size=robot.nv)
    eps = 1e-6
    h, hdot, A, b = _rows(con, q, v)
    dh = (_rows(con, q + eps * v, v)[0] - _rows(con, q - eps * v, v)[0]) / (2 * eps)
    ddh = (_rows(con, q + eps * v, v + eps * u)[1] - _rows(con, q - eps * v, v - eps * u)[1]) / (2 * eps)
    assert np.abs(dh - hdot).max() <= 1e-6
    assert np.abs(ddh - (A @ u + b)).max() <= 1e-5 * max(1.0, np.abs(ddh).max())
    assert np.isfinite(h).all()


@pytest.mark.parametrize("target", [40, 200, 400, 800])
def test_scene_row_count_is_what_the_filter_builds_and_near_the_target(bench, panda, target):
    robot, spheres, pairs = panda
    scene = bench.arm_scene(robot, spheres, pairs, target)
    filt, _ = bench.arm_filter(robot, scene, "numpy")
    assert filt.constraints.size == scene.size
    assert abs(scene.size - target) <= len(spheres)
    # the run starts at home: every row safe there
    assert (filt.step(robot.state(), np.zeros(robot.nv)).h <= 0).all()


def test_default_pairs_follow_the_rule(bench, panda):
    robot, spheres, pairs = panda
    assert pairs.ndim == 2 and pairs.shape[1] == 2 and len(pairs) > 0
    assert len({tuple(p) for p in pairs}) == len(pairs)
    joints = [bench.link_chain_index(robot.model, f) for f, _, _ in spheres]
    home = bench.sphere_positions(robot, spheres, robot.q_home)
    radii = np.array([r for _, _, r in spheres])
    for i, j in pairs:
        assert i < j and abs(joints[i] - joints[j]) >= 2
        assert np.linalg.norm(home[i] - home[j]) > radii[i] + radii[j]


@pytest.mark.slow
def test_cli_without_cbfpy_says_skipped_and_times_ours(bench, monkeypatch, capsys):
    for name in ("cbfpy", "jax", "qpax"):
        monkeypatch.setitem(sys.modules, name, None)  # import raises ImportError: as if not installed
    args = ["--states", "40", "--n", "60", "--n-slow", "30", "--arm-states", "30", "--n-arm", "30", "--check", "10",
            "--sizes", "40", "--engine", "numpy"]
    assert bench.main(args) == 0
    out = capsys.readouterr().out
    assert "cbfpy: missing" in out and "SKIPPED the CBFpy side" in out
    assert not any(line.startswith("CBFpy (jit)") for line in out.splitlines()) and "skipped" in out
    assert "ours (numpy)" in out and "filter.engine = 'numpy'" in out
    for backend in ("analytic", "qp:daqp"):  # the box part's default backends, each on both engines
        assert f"ours, {backend} (numpy)" in out
        assert (f"ours, {backend} (compiled)" in out) == sf.engine.available()
    assert "analytic vs qp:daqp: max |du|" in out
    for text in ("machine:", "versions:", "p99.9", "40 rows"):
        assert text in out


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_box_analytic_is_the_qp_optimum(bench, seed):
    # the box part times analytic beside qp:daqp as the same QP: on its rows (one face per axis can bind, identity
    # input map, no input bounds) both return the optimum of min ||u - u_nom||^2 s.t. A u + b <= -k1 hdot - k0 h
    states = bench.box_states(80, seed=seed)
    engine = "compiled" if sf.engine.available() else "numpy"
    filters = {b: bench.box_filter(engine, backend=b) for b in ("analytic", "qp:daqp")}
    out = {b: [f.step(s, u) for s, u in states] for b, f in filters.items()}
    assert np.mean([r.binding.any() for r in out["analytic"]]) > 0.3  # the QPs do work
    for a, q in zip(out["analytic"], out["qp:daqp"], strict=True):
        assert str(a.status) == str(q.status)
        np.testing.assert_allclose(a.u, q.u, rtol=1e-12, atol=1e-12)
    for results in out.values():
        assert bench.box_kkt_residual(states, results) <= 1e-9


def test_box_kkt_residual_sees_a_command_off_the_optimum(bench):
    # the check above can fail: u_nom itself (no correction) violates the binding rows' bounds
    states = bench.box_states(40, seed=3)
    filt = bench.box_filter("numpy", backend="analytic")
    results = [filt.step(s, u) for s, u in states]
    assert bench.box_kkt_residual(states, results) <= 1e-9
    for r, (_, u) in zip(results, states, strict=True):
        r.u[:] = u
    assert bench.box_kkt_residual(states, results) > 1e-3


@pytest.mark.slow
def test_box_part_times_the_backends_asked_for(bench, monkeypatch, capsys):
    for name in ("cbfpy", "jax", "qpax"):
        monkeypatch.setitem(sys.modules, name, None)
    args = ["--part", "box", "--states", "40", "--n", "60", "--n-slow", "30", "--check", "10", "--backend", "analytic"]
    assert bench.main(args) == 0
    out = capsys.readouterr().out
    assert "ours, analytic (numpy)" in out and "qp:daqp" not in out.split("## a.")[1]


# ---------------------------------------------------------------------------------------------------------------
# with CBFpy


@pytest.fixture(scope="module")
def jax_mods():
    pytest.importorskip("cbfpy")
    jax = pytest.importorskip("jax")
    return jax


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_jax_forward_kinematics_is_pinocchios(bench, panda, jax_mods, seed):
    robot, spheres, _ = panda
    fk = bench.JaxKinematics(robot.model, spheres)
    q = robot.random_configuration(np.random.default_rng(seed))
    err = np.abs(np.asarray(fk.positions(q)) - bench.sphere_positions(robot, spheres, q)).max()
    assert err <= 1e-10


def test_box_commands_agree(bench, jax_mods):
    states = bench.box_states(60, seed=4)
    filt = bench.box_filter("numpy")
    results = [filt.step(s, u) for s, u in states]
    assert np.mean([r.binding.any() for r in results]) > 0.3  # the QPs do work
    # at CBFpy's default solver_tol (1e-3; from about 1e-5 on qpax hits its 30-iteration cap): agreement to that
    # tolerance, and closer at the tight check's
    tol = bench.CBFPY_TOL
    a = bench.agreement(results, bench.cbfpy_box(tol=tol), bench.box_inputs(states), tol)
    assert a["unconverged"] <= len(states) // 10
    assert a["max_du"] <= 1e-2
    t = bench.agreement(results, bench.cbfpy_box(tol=bench.CHECK_TOL), bench.box_inputs(states), bench.CHECK_TOL)
    assert t["compared"] >= len(states) // 2 and t["max_du"] <= 1e-3
    # the analytic backend's commands agree with CBFpy's to the same tolerance
    filt = bench.box_filter("numpy", backend="analytic")
    analytic = [filt.step(s, u) for s, u in states]
    b = bench.agreement(analytic, bench.cbfpy_box(tol=tol), bench.box_inputs(states), tol)
    assert b["compared"] >= len(states) // 2 and b["max_du"] <= 1e-2


def test_arm_commands_agree(bench, panda, jax_mods):
    robot, spheres, pairs = panda
    scene = bench.arm_scene(robot, spheres, pairs, 40)
    filt, _ = bench.arm_filter(robot, scene, "numpy")
    states = bench.arm_states(robot, filt, 40)
    results = [filt.step(s, u) for s, u in states]
    cbf, _ = bench.cbfpy_arm(robot, scene)
    # CBFpy's barriers are ours with the sign turned
    h2 = np.asarray(cbf.h_2(np.concatenate([states[5][0].q, states[5][0].v])))
    np.testing.assert_allclose(h2, -results[5].h, atol=1e-12)
    inputs = [(np.concatenate([s.q, s.v]), u) for s, u in states]
    a = bench.agreement(results, cbf, inputs, bench.CBFPY_TOL)
    assert a["unconverged"] <= len(states) // 10
    assert a["max_du"] <= 5e-2
