"""The rows on recorded states, evaluated after a run: equal to the rows evaluated state by state.

``simulate`` evaluates ``h`` on the tracking robot's actual states (and, with measurement noise, on the true
desired states) after the run, along the whole recorded trajectory; these tests hold that against the filter's own
per-state evaluation (``ConstraintSet.evaluate_state``) of every recorded state. And the serial executor, which
needs no Dask, does not import it.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safetyfilter as sf

SRC = Path(__file__).resolve().parent.parent / "src"


def per_state(constraints, system, states: dict) -> np.ndarray:
    """``h`` of every recorded state, one ``evaluate_state`` each (the reference)."""
    return np.array([constraints.evaluate_state(system, sf.JointState(q, v)).h.copy()
                     for q, v in zip(states["q"], states["v"], strict=True)])


def panda_or_skip() -> None:
    try:
        sf.scenarios.get("panda-box", duration=0.3)
    except ImportError as exc:  # the robots extra (example-robot-data)
        pytest.skip(str(exc))


@pytest.mark.slow
@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 2**16), noise=st.sampled_from([0.0, 1e-3]), model_error=st.sampled_from([0.0, 0.3]),
       law=st.sampled_from(["conventional", "reduced", "discrete"]))
def test_a_manipulators_rows_after_the_run_equal_the_rows_state_by_state(seed, noise, model_error, law):
    panda_or_skip()
    sc = sf.scenarios.get("panda-box", duration=0.3, seed=seed, noise=noise, model_error=model_error)
    tr = sf.simulate(sc, law, "analytic")
    ref_actual = per_state(sc.constraints, sc.system, tr.actual)
    np.testing.assert_allclose(tr.h_actual, ref_actual, rtol=0, atol=1e-12)
    assert tr.h_actual.shape == (tr.steps, sc.constraints.size)
    # the metrics' h is on the true desired state (the filter's own, with noise, is h_seen)
    np.testing.assert_allclose(tr.h, per_state(sc.constraints, sc.system, tr.desired), rtol=0, atol=1e-12)
    assert (tr.h_seen is not None) == (noise > 0)


def test_the_serial_executor_does_not_import_dask():
    code = ("import sys; from safetyfilter.harness.executor import Executor\n"
            "with Executor(1) as ex: out = [o.value for o in ex.run(abs, [-1, 2])]\n"
            "assert out == [1, 2], out\n"
            "assert 'distributed' not in sys.modules, 'distributed imported'")
    done = subprocess.run([sys.executable, "-c", code], env={"PYTHONPATH": str(SRC), "PATH": ""},
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr


def test_the_worker_plugin_is_a_dask_plugin_that_pickles_by_name():
    pytest.importorskip("distributed")
    import pickle

    from distributed import WorkerPlugin

    from safetyfilter.harness import executor

    plugin = executor._NoSigintPlugin
    assert issubclass(plugin, WorkerPlugin)
    assert type(pickle.loads(pickle.dumps(plugin()))) is plugin
    with pytest.raises(AttributeError):
        executor.no_such_name  # noqa: B018


class _ElbowRow(sf.Constraint):
    """A task-space row of the user's that reads more than the frame pose (here joint 0's angle): it has no
    vectorized ``values_along`` of its own, so the simulation evaluates such a set state by state."""

    def __init__(self):
        super().__init__(1, -1.0, 2, ["q0"], "elbow")

    def prepare(self, G, c) -> None:
        G[:] = 0.0
        c[:] = 0.0

    def evaluate(self, kin, h, hdot, G, c) -> None:
        h[0] = kin.q[0] - 10.0
        hdot[0] = kin.qd[0]


def test_a_set_with_a_row_that_reads_the_joint_state_is_evaluated_state_by_state():
    from safetyfilter.constraints.batch import joint_rows_along

    panda_or_skip()
    sc = sf.scenarios.get("panda-box", duration=0.05)
    assert joint_rows_along(sc.constraints)
    elbow = _ElbowRow()
    cons = sf.ConstraintSet([*sc.constraints, elbow])
    assert not joint_rows_along(cons)
    tr = sf.simulate(sc.replace(constraints=cons), "reduced", "analytic")
    np.testing.assert_allclose(tr.h_actual, per_state(cons, sc.system, tr.actual), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(tr.h_actual[:, cons.rows_of(elbow)][:, 0], tr.actual["q"][:, 0] - 10.0)
