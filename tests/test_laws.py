"""Laws against the seed's equations, written here case by case as printed, and against their own claims."""

import math

import numpy as np
import pytest

import safetyfilter as sf

T = 1e-3


def phi6(h, hdot, gamma):
    return h if hdot <= 0 else h - hdot**2 / (2 * gamma)


def eq13(h, hdot, z_nom, gamma):
    """Seed eq. (13), literally."""
    phi = phi6(h, hdot, gamma)
    if phi < 0 or (hdot < 0 and z_nom <= 0) or z_nom <= gamma:
        return z_nom
    if hdot < 0 and z_nom > 0:
        return 0.0
    return gamma


def eq23_24(h, hdot, z_nom, gamma, n, g, gamma_min):
    """Seed eqs. (23)-(24) as printed, except the root taken with + (docs/laws.md): for active rows."""
    phi = phi6(h, hdot, gamma)
    if phi < 0:
        return z_nom
    disc = h * h - 4 * T * T * hdot * hdot
    if hdot > 0 and phi > 0 and h <= 0 and disc >= 0:
        z = (h + math.sqrt(disc)) / T**2
    elif hdot > 0 and phi > 0 and h > 0:
        z = -g * hdot / (n * T) - (1 - g) * (h + n * T * hdot) / ((n - 1) * T * T)
    elif hdot < 0 and z_nom > 0:
        return 0.0
    else:
        return z_nom
    return max(z, gamma_min)


def samples(rng, count=4000):
    """States around a boundary: h within +-2 mm, hdot within +-0.3 m/s, some exact zeros."""
    h = rng.uniform(-2e-3, 2e-3, count)
    hdot = rng.uniform(-0.3, 0.3, count)
    z_nom = rng.uniform(-60, 60, count)
    h[::17] = 0.0
    hdot[::23] = 0.0
    return h, hdot, z_nom


def test_invariance_function_eq_6():
    np.testing.assert_allclose(sf.invariance_function([-0.1, -0.1, 0.2], [-1.0, 2.0, 3.0], -10.0),
                               [-0.1, -0.1 + 4 / 20, 0.2 + 9 / 20])
    np.testing.assert_allclose(sf.invariance_function([-0.1], [2.0], -10.0, relative_degree=1), [-0.1])


def eq13_outside(h, hdot, z_nom, gamma):
    """The conventional law on a violated row (h > 0): (13) with "moving away" read as returning at least at
    sqrt(2 |gamma| h), so that a row outside the set comes back whatever the nominal command does."""
    away = hdot < -math.sqrt(2 * abs(gamma) * h)
    if z_nom <= gamma or (away and z_nom <= 0):
        return z_nom
    return 0.0 if away else gamma


def test_conventional_reproduces_every_case_of_eq_13(rng):
    h, hdot, z_nom = samples(rng)
    res = sf.InvarianceLaw().evaluate(h, hdot, z_nom, -18.0)
    expected = [eq13(*args, -18.0) if args[0] <= 0 else eq13_outside(*args, -18.0)
                for args in zip(h, hdot, z_nom, strict=True)]
    np.testing.assert_array_equal(res.z, expected)
    inside = h <= 0
    np.testing.assert_array_equal(res.z[inside], [eq13(*a, -18.0) for a in zip(h[inside], hdot[inside],
                                                                               z_nom[inside], strict=True)])
    # and each case is exercised
    cases = {("nominal" if e == zn else "zero" if e == 0 else "gamma") for e, zn in zip(expected, z_nom, strict=True)}
    assert cases == {"nominal", "zero", "gamma"}
    np.testing.assert_array_equal(res.active, res.phi >= 0)
    np.testing.assert_array_equal(res.binding, res.z != z_nom)


def test_paper_variant_reproduces_eqs_23_24_as_printed(rng):
    law = sf.ChatteringReduction(T, n=10, g=0.5, gamma_min=-200.0, variant="paper")
    h, hdot, z_nom = samples(rng)
    res = law.evaluate(h, hdot, z_nom, -18.0)
    expected = [eq23_24(*args, -18.0, 10, 0.5, -200.0) for args in zip(h, hdot, z_nom, strict=True)]
    np.testing.assert_allclose(res.z, expected, rtol=1e-12, atol=1e-9)
    # as printed, (23) may replace z_nom by a *larger* value (less braking than nominal)
    assert np.any(res.z > z_nom + 1e-9)


def corrected(h, hdot, z_nom, gamma=-18.0, **kw):
    law = sf.ChatteringReduction(T, **{"n": 10, "g": 0.5, "gamma_min": -200.0, **kw})
    return law.evaluate(np.atleast_1d(h), np.atleast_1d(hdot), np.atleast_1d(z_nom), gamma)


def reduced_as_documented(h, hdot, z_nom, gamma, n=10, g=0.5, gamma_min=-200.0):
    """The corrected reduction (docs/laws.md), case by case, for one row of relative degree 2."""
    if phi6(h, hdot, gamma) < 0:
        return z_nom
    disc = h * h - T * T * hdot * hdot
    if h <= 0 and hdot > 0 and disc >= 0:
        z = (h + math.sqrt(disc)) / T**2  # (19), the smaller-magnitude root
    elif h <= 0 and hdot <= 0:
        z = 0.0  # on the boundary, moving along or away: as (13)
    else:
        z = -g * hdot / (n * T) - (1 - g) * (h + n * T * hdot) / ((n - 1) * T * T)  # (22)
    return min(z_nom, max(z, gamma_min))


def test_corrected_reproduces_every_case_as_documented(rng):
    h, hdot, z_nom = samples(rng)
    h[::29], hdot[::29] = 0.0, -np.abs(hdot[::29])  # on the boundary, moving along or away
    res = corrected(h, hdot, z_nom)
    expected = np.array([reduced_as_documented(*a, -18.0) for a in zip(h, hdot, z_nom, strict=True)])
    np.testing.assert_allclose(res.z, expected, rtol=1e-12, atol=1e-9)
    zero_case = (h == 0.0) & (hdot <= 0.0) & (z_nom > 0.0)
    assert zero_case.sum() > 100 and np.all(res.z[zero_case] == 0.0)  # exactly 0, as (13)
    np.testing.assert_array_equal(res.active, res.phi >= 0)


def test_corrected_case_1_lands_on_phi_zero_after_one_euler_step(rng):
    checked = 0
    for _ in range(2000):
        h, hdot = -rng.uniform(1e-4, 5e-3), rng.uniform(0.01, 0.5)
        gamma = -rng.uniform(1, 30)
        if phi6(h, hdot, gamma) < 0 or h * h < T * T * hdot * hdot:
            continue
        res = corrected(h, hdot, 1e3, gamma=gamma, gamma_min=-1e9)
        zhat = res.zhat[0]
        h1, hdot1 = h + T * hdot, hdot + T * zhat
        phi1 = h1 - hdot1**2 / (2 * zhat)  # (6) at the next step with the adapted gamma
        assert hdot1 > 0 and abs(phi1) <= 1e-12 * max(1.0, abs(h)) + 1e-15
        # the smaller-magnitude root of the two (the other is a bang of about 2h/T^2)
        other = (h - math.sqrt(h * h - T * T * hdot * hdot)) / T**2
        assert abs(zhat) <= abs(other)
        checked += 1
    assert checked > 500


def test_printed_19_does_not_land_on_phi_zero():
    """The discriminant with 4 T^2 hdot^2 is the seed's error: its root misses Phi_{k+1} = 0."""
    h, hdot = -2e-3, 0.3
    zhat = (h + math.sqrt(h * h - 4 * T * T * hdot * hdot)) / T**2
    h1, hdot1 = h + T * hdot, hdot + T * zhat
    assert abs(h1 - hdot1**2 / (2 * zhat)) > 1e-5


def test_corrected_handles_the_case_printed_23_misses():
    """h <= 0, hdot > 0, Phi > 0 and a negative discriminant: the printed (23) returns z_nom; corrected (22)."""
    h, hdot, z_nom = -1e-4, 0.2, 5.0
    assert h * h - T * T * hdot * hdot < 0 and phi6(h, hdot, -18.0) > 0
    assert eq23_24(h, hdot, z_nom, -18.0, 10, 0.5, -200.0) == z_nom
    n, g = 10, 0.5
    eq22 = -g * hdot / (n * T) - (1 - g) * (h + n * T * hdot) / ((n - 1) * T * T)
    res = corrected(h, hdot, z_nom)
    assert res.z[0] == pytest.approx(max(eq22, -200.0)) and res.binding[0]


def test_corrected_violated_rows_use_22_whatever_hdot():
    n, g = 10, 0.5
    for h, hdot in [(1e-4, 0.0), (1e-4, -0.01), (3e-4, 0.05)]:
        eq22 = -g * hdot / (n * T) - (1 - g) * (h + n * T * hdot) / ((n - 1) * T * T)
        res = corrected(h, hdot, 10.0, gamma_min=-1e6)
        assert res.active[0] and res.zhat[0] == pytest.approx(eq22)


def test_corrected_clamps_at_gamma_min_and_never_exceeds_nominal(rng):
    res = corrected(-1e-3, 2.0, 0.0, gamma_min=-200.0)  # needs about -2000 m/s^2
    assert res.zhat[0] == -200.0 and res.z[0] == -200.0
    h, hdot, z_nom = samples(rng)
    law = sf.ChatteringReduction(T, gamma_min=-200.0)
    res = law.evaluate(h, hdot, z_nom, -18.0)
    assert np.all(res.z <= z_nom)
    assert np.all(res.z[res.active] >= np.minimum(z_nom[res.active], -200.0))
    np.testing.assert_array_equal(res.z[~res.active], z_nom[~res.active])


def test_relative_degree_1_rows_use_the_exact_one_step_bound():
    for law in (sf.ChatteringReduction(T), sf.ChatteringReduction(T, variant="paper"), sf.DiscreteInvarianceLaw(T)):
        h = np.array([-0.01, -0.01, 0.002])
        z_nom = np.array([5.0, 20.0, 0.0])  # 5: stays inside, 20: would cross, 0: already beyond
        res = law.evaluate(h, 0.0, z_nom, -18.0, relative_degree=1)
        np.testing.assert_array_equal(res.active, [False, True, True])
        np.testing.assert_allclose(res.z, [5.0, 10.0, -2.0])
        assert np.all(h + T * res.z <= 1e-15)


def test_rows_on_or_past_their_boundary_stay_active_while_the_nominal_returns():
    """A violated row whose nominal already returns does not bind, but stays in the active set, so that (14)
    holds its pseudo input at the nominal one instead of letting other rows' corrections push it out further
    (the Panda's joint velocity rows did so: 2.4e-3 rad/s past a limit, over the Euler bound)."""
    h = np.array([0.002, 0.0, -1e-3])
    z_nom = np.array([-5.0, -1.0, -5.0])  # every nominal returns (or stays inside)
    for law in (sf.ChatteringReduction(T), sf.DiscreteInvarianceLaw(T)):
        res = law.evaluate(h, 0.0, z_nom, -18.0, relative_degree=1)
        np.testing.assert_array_equal(res.active, [True, True, False])
        np.testing.assert_array_equal(res.binding, [False, False, False])
        np.testing.assert_array_equal(res.z, z_nom)
    # the discrete law's relative-degree-2 rows too (the continuous laws' Phi >= h >= 0 makes them active)
    res = sf.DiscreteInvarianceLaw(T).evaluate([1e-4, -0.05], [-1.0, 0.0], [0.0, 0.0], -18.0)
    np.testing.assert_array_equal(res.active, [True, False])
    np.testing.assert_array_equal(res.z, [0.0, 0.0])


def test_conventional_relative_degree_1_uses_gamma():
    res = sf.InvarianceLaw().evaluate([0.0, -0.1], [0.0, 0.0], [3.0, 3.0], -2.0, relative_degree=1)
    np.testing.assert_array_equal(res.z, [-2.0, 3.0])


@pytest.mark.parametrize("kwargs, match", [
    ({"dt": 0.0}, "dt"), ({"dt": float("nan")}, "dt"), ({"n": 1}, "n must"), ({"n": 2.5}, "n must"),
    ({"g": -0.1}, "g must"), ({"g": 1.5}, "g must"), ({"gamma_min": 0.0}, "gamma_min"),
    ({"gamma_min": float("-inf")}, "gamma_min"), ({"variant": "printed"}, "variant"),
])
def test_reduction_refuses_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sf.ChatteringReduction(**{"dt": T, **kwargs})


def test_gamma_min_above_a_rows_gamma_is_refused():
    with pytest.raises(ValueError, match="gamma_min"):
        sf.ChatteringReduction(T, gamma_min=-10.0).bind([-18.0, -5.0], [2, 2])
    with pytest.raises(ValueError, match="gamma"):
        sf.InvarianceLaw().bind([-18.0, 0.0], [2, 2])


def test_make_law_by_name():
    assert isinstance(sf.make_law("conventional"), sf.InvarianceLaw)
    red = sf.make_law("reduced", T, n=5, g=0.2, gamma_min=-100.0)
    assert (red.variant, red.n, red.g, red.gamma_min) == ("corrected", 5, 0.2, -100.0)
    assert sf.make_law("reduced-paper", T).variant == "paper"
    assert sf.make_law("discrete", T, gamma_min=-50.0).gamma_min == -50.0
    with pytest.raises(sf.ConfigurationError, match=r"'n'.*valid options: gamma_min"):
        sf.make_law("discrete", T, n=5)  # an option the law does not take is refused, not dropped
    with pytest.raises(ValueError, match="unknown law 'nope'; choose one of conventional"):
        sf.make_law("nope", T)
    with pytest.raises(ValueError, match="needs dt"):
        sf.make_law("discrete")
