"""Shared test helpers: random states and finite-difference checks of constraint rows."""

from __future__ import annotations

import importlib.metadata
import os
import sys
import tracemalloc

import numpy as np
import pytest
from hypothesis import settings

import safetyfilter as sf
from safetyfilter.rotations import quat_exp, quat_multiply, quat_to_matrix, rotvec_to_matrix
from safetyfilter.systems import panda as panda_module

# CI runs the property tests on fixed seeds (``.ci/run`` sets HYPOTHESIS_PROFILE=ci): a landing's verdict is the
# same on every run, and what it found is reproducible; a local run draws new examples each time (the default
# profile) and keeps what it found in .hypothesis/
settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture
def no_robot_models(monkeypatch):
    """An install without the ``robots`` extra: example-robot-data is neither listed nor importable."""

    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(panda_module.importlib.metadata, "files", missing)
    monkeypatch.setitem(sys.modules, "example_robot_data", None)  # import fails too
    with pytest.raises(ImportError, match=r"safetyfilter\[robots\]"):  # forget the path found earlier
        panda_module.urdf_path(refresh=True)
    yield


def random_quaternion(rng) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def rotation_about(axis, angle) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return quat_exp(axis * angle)


def pose_along(state: sf.CartesianState, accel: np.ndarray, t: float):
    """Pose at time t of the frame with constant acceleration, exact to second order in t."""
    p = state.position + t * state.velocity + 0.5 * t * t * accel[:3]
    theta = t * state.angular_velocity + 0.5 * t * t * accel[3:]
    return p, rotvec_to_matrix(theta) @ quat_to_matrix(state.quaternion)


def fd_check(constraint, state: sf.CartesianState, accel: np.ndarray, delta: float = 1e-4):
    """Rows from the filter's pipeline vs central differences of h along the trajectory.

    Returns (rows, hdot_fd, hddot_fd): compare rows.hdot with hdot_fd and rows.A @ accel + rows.b with hddot_fd.
    """
    cs = sf.ConstraintSet([constraint])
    rows = cs.evaluate_state(sf.CartesianSystem(dt=1e-3), state)
    hp = constraint.value(*pose_along(state, accel, delta))
    h0 = constraint.value(*pose_along(state, accel, 0.0))
    hm = constraint.value(*pose_along(state, accel, -delta))
    return rows, (hp - hm) / (2 * delta), (hp - 2 * h0 + hm) / delta**2


__all__ = ["fd_check", "quat_multiply", "random_quaternion", "rotation_about"]


def assert_no_growth(step, n: int) -> None:
    """``step()`` ``n`` times keeps nothing allocated: traced memory of the package's own lines grows by less than
    1 KiB (a step with ``out=`` makes no Python object per call). A few calls first warm this call site."""
    for _ in range(20):
        step()
    tracemalloc.start()
    try:
        before = tracemalloc.take_snapshot()
        for _ in range(n):
            step()
        after = tracemalloc.take_snapshot()
    finally:
        tracemalloc.stop()
    grown = [s for s in after.compare_to(before, "lineno") if s.size_diff > 0
             and any("safetyfilter" in f.filename for f in s.traceback)]
    assert sum(s.size_diff for s in grown) < 1024, grown[:5]
