"""A QP step in the compiled core (``src/core/qp.hpp``): the core builds the QP into the backend's arrays, the
solver solves it through its own API, and the core checks the solution; everything that is not plainly met
is resumed by ``_BoundQP`` in Python. The two engines agree on binding steps (daqp, osqp; with and without input
bounds; the compacted QP of more than 32 rows, with its rounds of added rows), on the steps the core hands
back (infeasible, a solver error, an inaccurate solution), and a compiled step with ``out=`` leaves nothing
behind in memory.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter.backends import daqp_adapter
from safetyfilter.backends import qp as qp_backend
from tests.conftest import assert_no_growth
from tests.test_engines import assert_same

T = 1e-3
SETTINGS = settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
BOXES = {"paper": ([0.57, 0.13, -0.5], [0.7, 0.4, -0.35])}


def planes(m: int, seed: int = 3) -> sf.HalfSpace:
    """``m`` planes, 12 of them 1 cm ahead of the origin with normals within 30 deg of +x, the rest 1 m away."""
    rng = np.random.default_rng(seed)
    N = rng.normal(size=(m, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    k = min(12, m)
    cone = np.array([1.0, 0.0, 0.0]) + np.tan(np.deg2rad(30)) * rng.uniform(-1, 1, (k, 3)) * [0, 1, 1]
    N[:k] = cone / np.linalg.norm(cone, axis=1, keepdims=True)
    d = np.full(m, 1.0)
    d[:k] = 0.01
    return sf.HalfSpace(N, d, gamma=-18.0, name="planes")


def rows_of(kind: str) -> list:
    if kind == "paper":
        return [sf.CartesianBox(*BOXES["paper"], gamma=-18.0),
                sf.OrientationCone([0, 1, 0], [0, 1, 0], np.deg2rad(9.0), gamma=-12.0)]
    return [planes(int(kind))]


def pair(kind: str, solver: str, bounded: bool, law: str = "reduced"):
    bounds = {"u_min": -80.0, "u_max": 80.0} if bounded else {}
    made = []
    for engine in ("compiled", "numpy"):
        made.append(sf.SafetyFilter(rows_of(kind), sf.make_law(law, dt=T), sf.QPBackend(solver, **bounds),
                                    check_braking=False, engine=engine))
    return made


@st.composite
def near(draw, kind: str):
    """A state near the rows, moving towards them, and a nominal command of up to 60 per input."""
    u = np.array(draw(st.lists(st.floats(-60, 60), min_size=6, max_size=6)))
    if kind == "paper":
        lo, hi = np.array(BOXES["paper"][0]), np.array(BOXES["paper"][1])
        p = lo + (hi - lo) * np.array(draw(st.lists(st.floats(0, 1), min_size=3, max_size=3)))
        ax = draw(st.integers(0, 2))
        p[ax] = hi[ax] - draw(st.sampled_from((1e-3, 1e-4, 0.0, -1e-4)))
        v = np.zeros(3)
        v[ax] = draw(st.floats(0.05, 0.6))
        angle = draw(st.floats(0.0, np.deg2rad(9.5)))
        q = np.array([np.cos(angle / 2), np.sin(angle / 2), 0.0, 0.0])
        return sf.CartesianState(p, q, v, [draw(st.floats(-0.5, 0.5)), 0.0, 0.0]), u
    p = np.array(draw(st.lists(st.floats(-0.003, 0.003), min_size=3, max_size=3)))
    v = np.array([draw(st.floats(0.2, 1.0)), draw(st.floats(-0.1, 0.1)), draw(st.floats(-0.1, 0.1))])
    return sf.CartesianState(p, velocity=v), u


def _steps_agree(kind, solver, bounded, samples):
    compiled, reference = pair(kind, solver, bounded)
    ra, rb = compiled.new_result(), reference.new_result()
    core_checked = 0
    for state, u in samples:
        a, b = compiled.step(state, u, out=ra), reference.step(state, u, out=rb)
        assert_same(a, b, solver, f"{kind} {solver} bounded={bounded}")
        if a.binding.any() and a.status in ("corrected", "recovering"):
            core_checked += int(compiled.bound_backend._fresh[0])
            assert compiled.bound_backend.detail == reference.bound_backend.detail
            assert compiled.bound_backend.violation == pytest.approx(reference.bound_backend.violation, abs=1e-9)
    return core_checked


@SETTINGS
@given(kind=st.sampled_from(("paper", "40")), solver=st.sampled_from(("daqp", "osqp")), bounded=st.booleans(),
       data=st.data())
def test_binding_qp_steps_are_the_same_on_both_engines(kind, solver, bounded, data):
    samples = data.draw(st.lists(near(kind), min_size=3, max_size=8))
    _steps_agree(kind, solver, bounded, samples)


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
@pytest.mark.parametrize("kind", ["paper", "10", "40", "200"])
@pytest.mark.parametrize("bounded", [False, True])
def test_the_core_checks_the_binding_steps_itself(kind, solver, bounded):
    """Over a sequence of states near the rows, the engines agree on every step, and the binding steps that
    end ``corrected`` were checked by the core (not resumed in Python)."""
    rng = np.random.default_rng(5)
    samples = []
    for _ in range(60):
        u = rng.uniform(-90, 90, 6)
        if kind == "paper":
            lo, hi = np.array(BOXES["paper"][0]), np.array(BOXES["paper"][1])
            p = rng.uniform(lo, hi)
            ax = rng.integers(3)
            p[ax] = hi[ax] - rng.uniform(-1e-4, 1e-3)
            v = np.zeros(3)
            v[ax] = rng.uniform(0.05, 0.6)
            angle = rng.uniform(0, np.deg2rad(9.5))
            state = sf.CartesianState(p, [np.cos(angle / 2), np.sin(angle / 2), 0, 0], v)
        else:
            state = sf.CartesianState(rng.normal(0, 0.002, 3), velocity=[rng.uniform(0.2, 1.0), *rng.normal(0, 0.1, 2)])
        samples.append((state, u))
    assert _steps_agree(kind, solver, bounded, samples) > 10


def test_a_compacted_qp_that_outgrows_its_block_is_rebuilt_and_the_core_follows():
    """More rows with a bound than the compacted block holds (32): Python rebuilds a bigger QP, the core is
    given its arrays, and the engines still agree on the next steps."""
    rng = np.random.default_rng(2)
    normals = np.array([1.0, 0.0, 0.0]) + 0.3 * rng.uniform(-1, 1, (60, 3)) * [0, 1, 1]
    # 60 planes 1 cm ahead, normals within ~17 deg of +x: all of them active at a fast approach along +x
    many = sf.HalfSpace(normals / np.linalg.norm(normals, axis=1, keepdims=True), np.full(60, 0.01), gamma=-18.0)
    compiled = sf.SafetyFilter(many, sf.make_law("reduced", dt=T), sf.QPBackend("daqp"), engine="compiled")
    reference = sf.SafetyFilter(many, sf.make_law("reduced", dt=T), sf.QPBackend("daqp"), engine="numpy")
    rows_before = compiled.bound_backend.rows
    state = sf.CartesianState([0.0, 0.0, 0.0], velocity=[0.8, 0.0, 0.0])
    for k in range(4):
        u = np.full(6, 5.0 * (k + 1))
        assert_same(compiled.step(state, u), reference.step(state, u), "daqp", f"step {k}")
    assert compiled.bound_backend.rows > rows_before and compiled._qp_rows == compiled.bound_backend.rows


def tight_planes(seed: int, m: int = 60) -> sf.HalfSpace:
    """``planes(m)`` with 20 more planes 0.1-1 mm away, normals all around: inactive at the states below (moving
    along +x away from most of them), with guards a large correction of the planes ahead crosses, so that the
    compacted QP needs its rounds of added rows."""
    rng = np.random.default_rng(seed)
    N = rng.normal(size=(m, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    cone = np.array([1.0, 0.0, 0.0]) + np.tan(np.deg2rad(30)) * rng.uniform(-1, 1, (12, 3)) * [0, 1, 1]
    N[:12] = cone / np.linalg.norm(cone, axis=1, keepdims=True)
    d = np.full(m, 1.0)
    d[:12] = 0.01
    d[12:32] = rng.uniform(1e-4, 1e-3, 20)
    return sf.HalfSpace(N, d, gamma=-18.0, name="tight")


small = st.floats(-2e-5, 2e-5)


@st.composite
def approach(draw):
    """A state at the origin (+-20 um) moving along +x, and a nominal command of up to 3000 per input."""
    p = [draw(small) for _ in range(3)]
    v = [draw(st.floats(0.2, 1.0)), draw(st.floats(-0.05, 0.05)), draw(st.floats(-0.05, 0.05))]
    u = np.array(draw(st.lists(st.floats(-3000, 3000), min_size=6, max_size=6)))
    return sf.CartesianState(p, velocity=v), u


def guards_met(filt: sf.SafetyFilter, state, res: sf.FilterResult, law) -> tuple[float, int]:
    """The largest ``A u + b - bound`` over every row (the law's bound of each row, from its pure evaluate on rows
    evaluated anew), and how many inactive rows end at their guard (within 1e-6: a row the QP had to hold)."""
    cs = filt.constraints
    rows = cs.evaluate_state(filt.system, state)
    ref = law.evaluate(rows.h, rows.hdot, rows.A @ res.u_nom + rows.b, cs.gamma, cs.relative_degree)
    excess = rows.A @ res.u + rows.b - ref.bound
    return float(excess.max()), int((np.abs(excess[~ref.active]) <= 1e-6).sum())


@SETTINGS
@given(seed=st.integers(0, 3), bounded=st.booleans(), data=st.data())
def test_a_compacted_qp_leaves_out_no_row_its_command_pushes_past_the_bound(seed, bounded, data):
    """The compacted QP gathers the active rows and adds, round by round, the rows its solution pushes past
    their guard (qp.hpp reads a row's bound only where ``A_i du`` exceeds the check tolerance: a row outside the
    block has a bound of at least ``z_nom``). On every corrected step, every row of the set meets its bound
    (recomputed independently on all rows), and the engines agree."""
    bounds = {"u_min": -4000.0, "u_max": 4000.0} if bounded else {}
    compiled, reference = (sf.SafetyFilter(tight_planes(seed), sf.make_law("reduced", dt=T),
                                           sf.QPBackend("daqp", **bounds), check_braking=False, engine=e)
                           for e in ("compiled", "numpy"))
    law = sf.make_law("reduced", dt=T)
    for state, u in data.draw(st.lists(approach(), min_size=2, max_size=6)):
        a, b = compiled.step(state, u), reference.step(state, u)
        assert_same(a, b, "daqp", f"seed {seed} bounded={bounded}")
        if a.status == "corrected":
            excess, _ = guards_met(compiled, state, a, law)
            assert excess <= 1e-6, f"a row left out of the compacted QP misses its bound by {excess:.3g}"


def test_the_compacted_qp_holds_rows_it_did_not_start_with():
    """The states of the property above do reach the rounds: along a sequence, many corrected steps end with an
    inactive row held at its guard (a row the first solve pushed past it), and every row meets its bound."""
    law = sf.make_law("reduced", dt=T)
    held = 0
    for seed in range(2):
        filt = sf.SafetyFilter(tight_planes(seed), sf.make_law("reduced", dt=T), sf.QPBackend("daqp"),
                               check_braking=False, engine="compiled")
        rng = np.random.default_rng(seed)
        for _ in range(100):
            state = sf.CartesianState(rng.uniform(-2e-5, 2e-5, 3),
                                      velocity=[rng.uniform(0.2, 1.0), *rng.uniform(-0.05, 0.05, 2)])
            res = filt.step(state, rng.uniform(-3000, 3000, 6))
            assert res.status in ("ok", "corrected")
            excess, at_guard = guards_met(filt, state, res, law)
            assert excess <= 1e-6
            held += at_guard > 0
    assert held > 40


def test_rows_still_crossed_after_the_last_round_are_the_backends_as_on_the_numpy_engine(monkeypatch):
    """After its last round of added rows the compacted QP's solution is still tested against the guards: rows
    it still pushes past them are Python's, whose backend says so in its detail, as the numpy engine's does
    (MAX_ROUNDS set to 0 here: the first solve's round is the last)."""
    monkeypatch.setattr(qp_backend, "MAX_ROUNDS", 0)
    compiled, reference = (sf.SafetyFilter(tight_planes(0), sf.make_law("reduced", dt=T), sf.QPBackend("daqp"),
                                           check_braking=False, engine=e) for e in ("compiled", "numpy"))
    rng = np.random.default_rng(0)
    reported = 0
    for _ in range(60):
        state = sf.CartesianState(rng.uniform(-2e-5, 2e-5, 3),
                                  velocity=[rng.uniform(0.2, 1.0), *rng.uniform(-0.05, 0.05, 2)])
        u = rng.uniform(-3000, 3000, 6)
        a, b = compiled.step(state, u), reference.step(state, u)
        assert_same(a, b, "daqp", "MAX_ROUNDS 0")
        if a.status == "corrected":
            assert compiled.bound_backend.detail == reference.bound_backend.detail
            reported += reference.bound_backend.detail is not None
    assert reported > 10


@pytest.mark.parametrize("fault", ["raise", "none", "nan", "off", "way-off", "short", "list"])
@pytest.mark.parametrize("kind", ["paper", "40"])
def test_the_steps_the_core_hands_back_are_the_same_on_both_engines(monkeypatch, fault, kind):
    """A solver that raises, finds nothing, returns NaN, a point off its rows or not an array: the core hands the
    step back to ``_BoundQP``, whose statuses and details are the numpy engine's."""
    real = daqp_adapter.DaqpSolver.solve

    def solve(self, A):
        x = real(self, A)
        if x is None or fault == "none":
            return None
        x = x.copy()
        if fault == "raise":
            raise RuntimeError("boom")
        if fault == "nan":
            x[0] = np.nan
        elif fault == "off":
            x += 1e-4
        elif fault == "way-off":
            x += 1.0
        elif fault == "short":
            return x[:-1]
        elif fault == "list":
            return x.tolist()
        return x

    monkeypatch.setattr(daqp_adapter.DaqpSolver, "solve", solve)
    rng = np.random.default_rng(11)
    for bounded in (False, True):
        compiled, reference = pair(kind, "daqp", bounded)
        for _ in range(15):
            if kind == "paper":
                state = sf.CartesianState([0.6995, 0.2, -0.4], velocity=[rng.uniform(0.2, 0.6), 0, 0])
            else:
                state = sf.CartesianState(rng.normal(0, 0.002, 3), velocity=[rng.uniform(0.3, 1.0), 0.0, 0.0])
            u = rng.uniform(-30, 30, 6)
            a, b = compiled.step(state, u), reference.step(state, u)
            assert_same(a, b, "daqp", f"{fault} {kind} bounded={bounded}")
            if a.binding.any():  # the solver ran, and the core handed the step back
                assert not compiled.bound_backend._fresh[0] and a.status not in ("ok", "corrected")


def test_a_compiled_qp_step_with_out_leaves_nothing_behind():
    """2,000 binding qp:daqp steps with ``out=``: the memory traced inside safetyfilter does not grow (daqp's
    binding returns a new solution array and info dict per solve, freed within the step)."""
    filt = sf.SafetyFilter(rows_of("paper"), sf.ChatteringReduction(dt=T), sf.QPBackend("daqp"))
    assert filt.engine == "compiled"
    state = sf.CartesianState(position=[0.6995, 0.2, -0.4], velocity=[0.5, 0, 0])
    u, out = np.zeros(6), filt.new_result()
    for _ in range(100):
        filt.step(state, u, out=out)
    assert out.status == "corrected" and out.binding.any() and filt.bound_backend._fresh[0]
    assert_no_growth(lambda: filt.step(state, u, out=out), 2000)


def test_equality_mode_stays_in_python_and_agrees():
    compiled, reference = (sf.SafetyFilter(rows_of("paper"), sf.make_law("reduced", dt=T),
                                           sf.QPBackend("daqp", mode="equality"), engine=e)
                           for e in ("compiled", "numpy"))
    assert compiled._qp_rows is None  # the core builds no equality QP
    state = sf.CartesianState([0.6995, 0.2, -0.4], velocity=[0.5, 0, 0])
    for k in range(5):
        u = np.full(6, 3.0 * k)
        assert_same(compiled.step(state, u), reference.step(state, u), "daqp", f"step {k}")
