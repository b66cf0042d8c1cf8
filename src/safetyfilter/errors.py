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
  the message names the pip extra that installs it;
- :class:`StoreError` (a :class:`ConfigurationError`, also ``ValueError``): a results store of
  ``safetyfilter sweep`` that cannot be used: not a results store, damaged (truncated, fails SQLite's
  integrity check, a row that does not parse), of another schema version, holding another grid, or a write to
  it that failed (a full disk); the message names the path.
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


class StoreError(ConfigurationError):
    """A results store that cannot be read or written (a :class:`ConfigurationError`, so also a ``ValueError``);
    the message names its path.

    Parameters
    ----------
    path : str or pathlib.Path
        The store's file.
    message : str
        What is wrong with it; the message is ``"results store <path>: <message>"``.

    Attributes
    ----------
    path : str
        The store's file.
    """

    def __init__(self, path, message: str) -> None:
        super().__init__(f"results store {path}: {message}")
        self.path = str(path)

    def __reduce__(self):
        return (_store_error, (self.path, str(self)))


def _store_error(path: str, text: str) -> StoreError:
    err = StoreError.__new__(StoreError)
    Exception.__init__(err, text)
    err.path = path
    return err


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
