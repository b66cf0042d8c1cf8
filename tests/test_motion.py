"""Seeded sphere paths: exact derivatives, bounded acceleration, continuity, validation."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safetyfilter.errors import ConfigurationError
from safetyfilter.harness.motion import PEAK, SpherePath

seeds = st.integers(0, 2**31 - 1)


def _path(seed, a_max=3.0, count=4, dwell=0.1):
    return SpherePath.random(seed, [0.5, 0.0, 0.3], [-0.5, -0.5, 0.0], [0.8, 0.5, 0.9], count, a_max, delay=0.05,
                             dwell=dwell)


def test_peak_of_the_profile():
    x = np.linspace(0, 1, 200001)
    assert np.max(np.abs(60 * x - 180 * x**2 + 120 * x**3)) == pytest.approx(PEAK, rel=1e-9)


@settings(max_examples=40, deadline=None)
@given(seeds, st.floats(0.5, 20.0))
def test_derivatives_are_exact_and_acceleration_bounded(seed, a_max):
    path = _path(seed, a_max)
    end = path.times[-1] + path.durations[-1] + 0.2
    ts = np.linspace(0.0, end, 2001)
    h = 1e-6
    worst = 0.0
    for t in ts:
        _, v, a = path.at(t)
        cp, vp, _ = path.at(t + h)
        cm, vm, _ = path.at(t - h)
        worst = max(worst, float(np.linalg.norm(a)))
        np.testing.assert_allclose((cp - cm) / (2 * h), v, atol=1e-6 * max(1.0, a_max))
        np.testing.assert_allclose((vp - vm) / (2 * h), a, atol=1e-4 * max(1.0, a_max))
    assert worst <= a_max * (1 + 1e-12)
    assert worst >= 0.9 * a_max  # the moves are timed to reach the bound (sampled near the peak)


@settings(max_examples=30, deadline=None)
@given(seeds)
def test_waypoints_are_reached_at_rest(seed):
    path = _path(seed, dwell=0.2)
    for k, wp in enumerate(path.waypoints):
        c, v, a = path.at(path.times[k] + path.durations[k] + 0.1)
        np.testing.assert_allclose(c, wp, atol=1e-15)
        assert not v.any() and not a.any()
    c, v, a = path.at(-1.0)
    np.testing.assert_array_equal(c, path.start)


def test_same_seed_same_path():
    np.testing.assert_array_equal(_path(3).waypoints, _path(3).waypoints)
    assert not np.array_equal(_path(3).waypoints, _path(4).waypoints)


@pytest.mark.parametrize(("kwargs", "word"), [
    ({"waypoints": [[0, 0]]}, "waypoints"), ({"waypoints": np.zeros((0, 3))}, "waypoints"),
    ({"max_acceleration": 0.0}, "max_acceleration"), ({"max_acceleration": np.inf}, "max_acceleration"),
    ({"delay": -1.0}, "delay"), ({"dwell": np.nan}, "dwell"), ({"start": [0, 0]}, "start"),
])
def test_bad_arguments_name_the_parameter(kwargs, word):
    args = {"start": [0, 0, 0], "waypoints": [[1, 0, 0]], "max_acceleration": 1.0, **kwargs}
    with pytest.raises(ConfigurationError, match=word):
        SpherePath(**args)
