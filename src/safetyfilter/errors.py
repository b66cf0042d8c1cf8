"""The exceptions this library raises on purpose, so that a caller can catch them by kind.

Each one also derives from the built-in type the library raised before (``ValueError``, ``ImportError``), so
``except ValueError`` keeps working.

- :class:`SafetyFilterError`: the base of all of them;
- :class:`ConfigurationError` (also ``ValueError``): a bad constructor argument or option, raised when the
  object is built (an unknown option, a wrong shape, a value out of range); the message names the parameter
  and the valid choices;
- :class:`StateError` (also ``ValueError``): a state or nominal command given to a step that cannot be used
  (wrong shape, not numbers, NaN or inf, or values whose products overflow); the message names the rows or
  the input at fault;
- :class:`SolverNotInstalledError` (also ``ImportError``): a known solver whose Python package is missing;
  the message names the pip extra that installs it.
"""

from __future__ import annotations


class SafetyFilterError(Exception):
    """Base class of every exception this library raises on purpose."""


class ConfigurationError(SafetyFilterError, ValueError):
    """A bad argument or option (also a ``ValueError``); the message names it and the valid choices."""


class StateError(SafetyFilterError, ValueError):
    """A state or nominal command that a step cannot use (also a ``ValueError``)."""


class SolverNotInstalledError(SafetyFilterError, ImportError):
    """A known solver whose package is not installed (also an ``ImportError``); the message names the pip extra."""


def check_options(given, valid, what: str) -> None:
    """Refuse any key of ``given`` not in ``valid``.

    Parameters
    ----------
    given : the option names passed (a mapping or an iterable of names).
    valid : the option names ``what`` takes.
    what : who takes them, for the message (e.g. ``"the 'discrete' law"``).

    Raises
    ------
    ConfigurationError
        naming the unknown options and the valid ones.
    """
    unknown = sorted(set(given) - set(valid))
    if unknown:
        choices = ", ".join(sorted(valid)) if valid else "none"
        raise ConfigurationError(f"{what} takes no option {', '.join(map(repr, unknown))}; valid options: {choices}")
