"""Every public constructor (and factory) of ``safetyfilter.__all__`` refuses an unknown keyword with a
ConfigurationError that names it and the valid ones, as the options of laws and backends always did."""

import copy
import inspect
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safetyfilter as sf

FACTORY_ARGS = {"backend": ("qp:daqp",), "make_law": ("reduced", 1e-3)}  # the options depend on the name
NOT_CONSTRUCTORS = {"Status"}  # an enum: Status("ok") looks a member up, it builds nothing
PUBLIC = [n for n in sf.__all__ if n not in NOT_CONSTRUCTORS
          and not (isinstance(getattr(sf, n), type) and issubclass(getattr(sf, n), BaseException))]


def valid_keywords(obj) -> list[str]:
    params = inspect.signature(obj).parameters.values()
    return sorted(p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))


@pytest.mark.parametrize("name", PUBLIC)
def test_an_unknown_keyword_is_a_configuration_error_naming_the_valid_ones(name):
    obj = getattr(sf, name)
    with pytest.raises(sf.ConfigurationError, match="takes no option 'bogus_option'") as info:
        obj(*FACTORY_ARGS.get(name, ()), bogus_option=1)
    message = str(info.value)
    takes_var_kw = any(p.kind is p.VAR_KEYWORD for p in inspect.signature(obj).parameters.values())
    if not takes_var_kw:  # backend() and make_law() name the options of the backend or law they were asked for
        assert "valid options: " + ", ".join(valid_keywords(obj)) in message


@pytest.mark.parametrize("name", PUBLIC)
def test_a_misspelt_keyword_is_refused_before_a_missing_argument(name):
    obj = getattr(sf, name)
    with pytest.raises(sf.ConfigurationError):
        obj(*FACTORY_ARGS.get(name, ()), nme="x")


def test_the_qp_backend_says_where_solver_settings_go():
    with pytest.raises(sf.ConfigurationError) as info:
        sf.QPBackend("daqp", tol=1e-6)
    assert str(info.value) == ("QPBackend takes no option 'tol'; valid options: check_tol, mode, settings, "
                               "slack_penalty, solver, u_max, u_min, weight (a solver's own settings "
                               "(tolerances, iteration limits) go in settings={...})")
    assert isinstance(info.value, ValueError)


@settings(max_examples=30, deadline=None)
@given(st.floats(1e-9, 1e-3), st.floats(1.0, 1e9))
def test_valid_keywords_build_the_same_object_as_before(check_tol, penalty):
    backend = sf.QPBackend(solver="daqp", check_tol=check_tol, slack_penalty=penalty, u_min=-3.0, u_max=3.0)
    assert backend.describe()["check_tol"] == check_tol and backend.describe()["slack_penalty"] == penalty
    for twin in (copy.deepcopy(backend), pickle.loads(pickle.dumps(backend))):
        assert twin.describe() == backend.describe()


def test_signatures_are_the_documented_ones():
    # the wrapper is invisible to inspect (and so to the API pages): the class's own parameters
    assert list(inspect.signature(sf.Sphere).parameters) == ["center", "radius", "gamma", "keep", "name", "center_zone",
                                                             "velocity", "acceleration", "violation_tol"]
    box = sf.CartesianBox(lower=np.zeros(3), upper=np.ones(3), gamma=-2.0)
    assert pickle.loads(pickle.dumps(box)).labels == box.labels
