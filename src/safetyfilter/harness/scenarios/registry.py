"""Scenarios by name: ``get``, ``names``, ``register``, ``unregister``, ``describe``, ``summary``, ``available``."""

from __future__ import annotations

import inspect
from collections.abc import Callable

from ...errors import ConfigurationError
from .base import Scenario

_FACTORIES: dict[str, Callable[..., Scenario]] = {}
_REQUIRES: dict[str, Callable[[], object]] = {}
_SUMMARIES: dict[str, str] = {}


def register(name: str, factory: Callable[..., Scenario] | None = None, *, replace: bool = False,
             requires: Callable[[], object] | None = None, summary: str | None = None):
    """Register ``factory(**options) -> Scenario`` under ``name``; usable as a decorator.

    The factory builds fresh objects on every call (so runs never share a nominal or a plant) and its
    docstring states the scenario's source and every parameter it chooses. ``replace=True`` overrides an
    existing name. ``requires``: a check of what the scenario needs beyond the base install (e.g. robot
    models from an extra), called by :func:`get` and :func:`available`; it raises ``ImportError`` whose
    message says what is missing and how to install it. The name is listed by :func:`names` either way.
    ``summary``: the one-line description :func:`summary` returns (``safetyfilter list`` prints it) without
    building the scenario; give it when building is costly (e.g. it loads a robot model).

    Parameters
    ----------
    name : str
        The scenario's name: non-empty, no whitespace.
    factory : callable, optional
        ``factory(**options) -> Scenario``; without it, ``register`` returns a decorator.
    replace : bool
        Override a name that is already registered.
    requires : callable, optional
        ``requires()`` raises ``ImportError`` when the scenario cannot run on this install.
    summary : str, optional
        One line describing the scenario; default: the ``description`` of the scenario the factory builds.

    Returns
    -------
    callable
        ``factory`` when given, else a decorator that registers and returns the function it decorates.

    Raises
    ------
    TypeError
        ``requires`` or the factory is not callable, ``summary`` not a string.
    ValueError
        An invalid ``name``, or a registered one without ``replace=True`` (when the factory is registered:
        at once, or when the decorator is applied); a ``summary`` of more than one line.
    """
    if requires is not None and not callable(requires):
        raise TypeError(f"requires of scenario {name!r} must be callable")
    if not isinstance(name, str) or not name or any(c.isspace() for c in name):
        raise ConfigurationError(f"a scenario name must be a non-empty string without spaces, got {name!r}")
    if summary is not None:
        if not isinstance(summary, str):
            raise TypeError(f"summary of scenario {name!r} must be a str, got {type(summary).__name__}")
        if "\n" in summary.strip():
            raise ConfigurationError(f"summary of scenario {name!r} must be one line, got {summary!r}")

    def deco(f: Callable[..., Scenario]) -> Callable[..., Scenario]:
        if not callable(f):
            raise TypeError(f"the factory of scenario {name!r} must be callable")
        if name in _FACTORIES and not replace:
            raise ConfigurationError(f"scenario {name!r} is already registered (pass replace=True to override it)")
        _FACTORIES[name] = f
        _REQUIRES.pop(name, None)
        _SUMMARIES.pop(name, None)
        if requires is not None:
            _REQUIRES[name] = requires
        if summary is not None:
            _SUMMARIES[name] = summary.strip()
        return f

    return deco if factory is None else deco(factory)


def unregister(name: str) -> Callable[..., Scenario]:
    """Remove the scenario ``name`` (its factory, its ``requires`` check and its summary): the inverse of
    :func:`register`, e.g. for a scenario registered only for the duration of a test.

    Parameters
    ----------
    name : str
        A registered scenario name.

    Returns
    -------
    callable
        The factory that was registered under ``name``.

    Raises
    ------
    ValueError
        An unknown name (the message lists the registered ones).
    """
    factory = _factory(name)
    del _FACTORIES[name]
    _REQUIRES.pop(name, None)
    _SUMMARIES.pop(name, None)
    return factory


def names() -> list[str]:
    """The registered scenario names, in registration order (also those that cannot run here: see
    :func:`available`).

    Returns
    -------
    list of str
    """
    return list(_FACTORIES)


def available(name: str) -> tuple[bool, str]:
    """Whether the scenario ``name`` can run on this install: ``(True, "")``, or ``(False, reason)`` with a
    one-line reason naming what to install (e.g. ``pip install 'safetyfilter[robots]'``).

    Parameters
    ----------
    name : str
        A registered scenario name.

    Returns
    -------
    tuple
        ``(ok, reason)``: a bool and a str (empty when ``ok``).

    Raises
    ------
    ValueError
        An unknown name (the message lists the registered ones).
    """
    _factory(name)
    check = _REQUIRES.get(name)
    if check is None:
        return True, ""
    try:
        check()
    except ImportError as exc:
        return False, f"scenario {name!r} is not available here: {exc}"
    return True, ""


def _factory(name: str) -> Callable[..., Scenario]:
    try:
        return _FACTORIES[name]
    except (KeyError, TypeError):
        raise ConfigurationError(f"unknown scenario {name!r}; choose one of {', '.join(_FACTORIES)}") from None


def option_names(name: str) -> list[str]:
    """Every option :func:`get` takes for scenario ``name``: its factory's parameters, then the perturbations
    every scenario takes (:data:`~safetyfilter.harness.perturbations.PERTURBATION_OPTIONS`: ``delay``, ``noise``,
    ``model_error``, ``noise_seed``)."""
    from ..perturbations import PERTURBATION_OPTIONS

    return [*inspect.signature(_factory(name)).parameters, *PERTURBATION_OPTIONS]


def get(name: str, **options) -> Scenario:
    """A fresh instance of the scenario ``name``; ``options`` go to its factory (e.g. ``duration``, ``seed``),
    except the perturbations (``delay``, ``noise``, ``model_error``, ``noise_seed``), which every scenario
    takes and :func:`~safetyfilter.harness.perturbations.perturb` applies to the factory's scenario.

    Parameters
    ----------
    name : str
        A registered scenario name (:func:`names`).
    **options
        Keyword arguments of the scenario's factory, and the perturbations.

    Returns
    -------
    safetyfilter.harness.scenarios.Scenario

    Raises
    ------
    ValueError
        An unknown name, or an option the factory does not take (the messages list the valid choices); an
        option value the factory refuses.
    ImportError
        The scenario needs what this install lacks (the message says what to install).
    TypeError
        The factory returned something other than a :class:`Scenario`.
    """
    from ..perturbations import PERTURBATION_OPTIONS, perturb
    factory = _factory(name)
    ok, reason = available(name)
    if not ok:
        raise ImportError(reason)
    perturbations = {k: options.pop(k) for k in PERTURBATION_OPTIONS if k in options}
    accepted = inspect.signature(factory).parameters
    takes_any = any(p.kind is p.VAR_KEYWORD for p in accepted.values())
    bad = [k for k in options if k not in accepted and not takes_any]
    if bad:
        raise ConfigurationError(f"scenario {name!r} takes no option {bad}; it takes {option_names(name)}")
    scenario = factory(**options)
    if not isinstance(scenario, Scenario):
        raise TypeError(f"the factory of scenario {name!r} returned {type(scenario).__name__}, not a Scenario")
    return perturb(scenario, **perturbations) if perturbations else scenario


def summary(name: str) -> str:
    """The scenario's one-line description (what ``safetyfilter list`` prints): the ``summary`` given to
    :func:`register`, else the ``description`` of a fresh instance (:func:`get` with the defaults).

    Parameters
    ----------
    name : str
        A registered scenario name.

    Returns
    -------
    str

    Raises
    ------
    ValueError
        An unknown name.
    ImportError
        The scenario has no registered summary and cannot be built on this install (see :func:`available`).
    """
    _factory(name)
    if name in _SUMMARIES:
        return _SUMMARIES[name]
    return get(name).description


def describe(name: str) -> str:
    """The factory's docstring: the scenario's source and parameters.

    Parameters
    ----------
    name : str
        A registered scenario name.

    Returns
    -------
    str
        The cleaned docstring (empty if the factory has none).

    Raises
    ------
    ValueError
        An unknown name.
    """
    return inspect.cleandoc(_factory(name).__doc__ or "")
