"""The slack augmentation every QP adapter uses (``backends.adapter.slack_problem``): for random problems,
the ``[du, s]`` cost, rows and bounds are exactly ``1/2 du'H du + rho/2 |s|^2``, ``A du - s`` and ``s >= 0``."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from safetyfilter.backends.adapter import slack_problem

vals = st.floats(-10.0, 10.0, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(data=st.data(), nu=st.integers(1, 7), m=st.integers(0, 9), soft=st.booleans(), bounded=st.booleans(),
       order=st.sampled_from(["C", "F"]))
def test_the_augmented_problem_is_the_slack_problem(data, nu, m, soft, bounded, order):
    B = data.draw(arrays(float, (nu, nu), elements=vals))
    H = B @ B.T + np.eye(nu)
    rho = data.draw(st.floats(1e-3, 1e8)) if soft else None
    lo = data.draw(arrays(float, nu, elements=st.floats(-5.0, 0.0))) if bounded else None
    hi = data.draw(arrays(float, nu, elements=st.floats(0.0, 5.0))) if bounded else None
    sp = slack_problem(H, m, rho, lo, hi, order=order)
    n = nu + m if soft else nu
    assert (sp.n, sp.nu, sp.soft) == (n, nu, soft)
    assert sp.H.shape == (n, n) and sp.rows.shape == (m, n) and sp.lower.shape == sp.upper.shape == (n,)
    assert sp.H.flags.f_contiguous if order == "F" else sp.H.flags.c_contiguous
    du = data.draw(arrays(float, nu, elements=vals))
    s = data.draw(arrays(float, n - nu, elements=vals))
    A = data.draw(arrays(float, (m, nu), elements=vals))
    x = np.concatenate([du, s])
    cost = 0.5 * du @ H @ du + (0.5 * rho * s @ s if soft else 0.0)
    np.testing.assert_allclose(0.5 * x @ sp.H @ x, cost, rtol=1e-12, atol=1e-9)
    rows = sp.rows.copy()
    rows[:, :nu] = A  # what an adapter writes every step
    np.testing.assert_allclose(rows @ x, A @ du - (s if soft else 0.0), rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(sp.lower[:nu], lo if bounded else -np.inf)
    np.testing.assert_array_equal(sp.upper[:nu], hi if bounded else np.inf)
    np.testing.assert_array_equal(sp.lower[nu:], 0.0)  # s >= 0
    np.testing.assert_array_equal(sp.upper[nu:], np.inf)
    assert not sp.rows[:, :nu].any()  # the adapter's A goes there; nothing of a previous problem
