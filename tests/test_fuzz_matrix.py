"""The standing fuzz matrix (issue 20 item 7): row types x laws x backends x bounds x state families, each step
checked against the documented invariants (tests/fuzz_matrix.py says which and where they are documented).

The fast slice (the default run) tries a few derandomized examples per cell and one short episode per
Cartesian cell, on both engines; the long run (``slow``) tries more, and longer episodes, the Panda's too, on the
default engine. Both add to one
tally, printed at the end of the module (``pytest -s``) and written to ``fuzz_matrix.json`` in pytest's base
temporary directory. ``python benchmarks/fuzz_matrix.py`` runs the long matrix outside pytest and prints the
figures.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st

from tests import fuzz_matrix as fm

TALLY = fm.Tally()
CELLS = fm.cells()
CARTESIAN = [c for c in CELLS if c[0] not in fm.PANDA_ROWS]
PANDA = [c for c in CELLS if c[0] in fm.PANDA_ROWS]

# derandomized (reproducible in CI), no shrinking: the examples are seeds, and a failure prints its state
fast = settings(max_examples=3, deadline=None, derandomize=True, database=None,
                phases=[Phase.explicit, Phase.generate], suppress_health_check=[HealthCheck.too_slow])
one_fast = settings(fast, max_examples=1)
# the long run in the test suite: a budget that fits CI (a few minutes); benchmarks/fuzz_matrix.py runs as long as
# asked and prints the figures
long_run = settings(max_examples=12, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])
seeds = st.integers(0, 2**32 - 1)
families = st.sampled_from(fm.FAMILIES)


@pytest.fixture(scope="module", autouse=True)
def figures(tmp_path_factory):
    """Print the tally at the end of the module and write it to fuzz_matrix.json."""
    yield
    print("\nfuzz matrix:\n" + fm.summary(TALLY))
    path = tmp_path_factory.getbasetemp() / "fuzz_matrix.json"
    path.write_text(json.dumps({
        "steps": TALLY.steps, "episodes": TALLY.episodes, "checks": dict(TALLY.checks),
        "statuses": dict(TALLY.statuses), "unbounded_episodes": TALLY.unbounded_episodes,
        "excluded_episodes": TALLY.excluded_episodes, "worst_measured": TALLY.worst_measured,
        "diverged": dict(TALLY.diverged),
        "failures": {f"{c} [{i}]": len(v) for (c, i), v in TALLY.failures.items()}}, indent=1))


ENGINES = ("compiled", "numpy")  # every built-in row, law and backend runs on both (tests/test_engines.py)


def one_step(cell, family, seed, engine="auto"):
    c = fm.make_cell(*cell, engine=engine)
    rng = np.random.default_rng(seed)
    state, u_nom = fm.draw_state(c, family, rng)
    res = c.filt.step(state, u_nom)
    fails = fm.check_step(c, state, u_nom, res, TALLY)
    assert not fails, "\n".join(fails)


def run_episode(cell, seed, steps, start, engine="auto"):
    c = fm.make_cell(*cell, engine=engine)
    fails = fm.episode(c, np.random.default_rng(seed), steps, TALLY, start=start)
    assert not fails, "\n".join(fails)


def test_the_matrix_is_complete():
    """Every row type, law, backend and bound setting is a cell (5 backend settings: analytic has no bounds)."""
    assert len(CELLS) == len(fm.ROW_TYPES) * len(fm.LAWS) * 5 == 240
    assert set(fm.LAWS) == {"conventional", "reduced", "reduced-paper", "discrete", "ecbf", "dcbf"}


# --- the fast slice -------------------------------------------------------------------------------------------


def each_family(test):
    """Each family once with seed 0 (explicit examples), so that the centres, axes and far outside are always hit."""
    for family in fm.FAMILIES:
        test = example(family=family, seed=0)(test)
    return test


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("cell", CELLS, ids=fm.cell_id)
@fast
@given(family=families, seed=seeds)
@each_family
def test_step_invariants(cell, engine, family, seed):
    one_step(cell, family, seed, engine)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("cell", CARTESIAN, ids=fm.cell_id)
@one_fast
@given(seed=seeds, start=st.sampled_from(["outside", "outward"]))
def test_episodes(cell, engine, seed, start):
    """One episode from an admissible start (penetration), one from outside (recovery)."""
    run_episode(cell, seed, 60, "inside", engine)
    run_episode(cell, seed, 25, start, engine)


MOVING = fm.moving_cells()


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("cell", MOVING, ids=fm.cell_id)
@fast
@given(family=families, seed=seeds)
@each_family
def test_step_invariants_moving_geometry(cell, engine, family, seed):
    """The moving-geometry slice (moving half-spaces and keep-out spheres, updated every step): the same
    invariants on one step with the geometry in motion."""
    one_step(cell, family, seed, engine)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("cell", MOVING, ids=fm.cell_id)
@one_fast
@given(seed=seeds, start=st.sampled_from(["outside", "outward"]))
def test_episodes_moving_geometry(cell, engine, seed, start):
    """Episodes with the geometry moving (``update()`` before every step): the penetration invariant from an
    admissible start (exact for ``discrete``, the Euler bound for ``conventional``), recovery from outside."""
    run_episode(cell, seed, 60, "inside", engine)
    run_episode(cell, seed, 25, start, engine)


# --- the long run ---------------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("cell", CELLS, ids=fm.cell_id)
@long_run
@given(family=families, seed=seeds)
def test_step_invariants_long(cell, family, seed):
    one_step(cell, family, seed)


@pytest.mark.slow
@pytest.mark.parametrize("cell", CELLS, ids=fm.cell_id)
@settings(long_run, max_examples=1)
@given(seed=seeds)
def test_episode_from_inside_long(cell, seed):
    run_episode(cell, seed, 300, "inside")


@pytest.mark.slow
@pytest.mark.parametrize("cell", CELLS, ids=fm.cell_id)
@settings(long_run, max_examples=1)
@given(seed=seeds, start=st.sampled_from(["outside", "outward"]))
def test_episode_recovering_long(cell, seed, start):
    run_episode(cell, seed, 120, start)
