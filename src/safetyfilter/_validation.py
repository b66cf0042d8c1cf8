"""Argument checks shared by every public constructor.

Each check raises :class:`~safetyfilter.ConfigurationError` (a ``ValueError``; ``error=StateError`` where the
value is a state given at run time) or ``TypeError``, with a message that names the parameter and says what is
wrong, so bad input never turns into a silent wrong answer further down the pipeline. Booleans and complex
numbers are refused where a real number is meant (``True`` is not a 1 s step; an imaginary part is not dropped),
and so are strings (``"2"`` is not 2), also inside a list, with the parameter's error kind.
"""

from __future__ import annotations

import functools
import inspect
import math
from collections.abc import Callable, Iterable

import numpy as np

from .errors import ConfigurationError, check_options

QUATERNION_TOLERANCE = 1e-6
"""A quaternion whose norm differs from 1 by more than this is refused; within it, it is renormalized."""


HINTS = {"QPBackend": "a solver's own settings (tolerances, iteration limits) go in settings={...}"}
"""What the message of an unknown keyword adds for a constructor, by name (:func:`strict_keywords`)."""


def strict_keywords(obj):
    """Make a public class's constructor (or a public function) refuse an unknown keyword argument with a
    :class:`~safetyfilter.ConfigurationError` naming the valid ones, instead of Python's bare ``TypeError``.

    Parameters
    ----------
    obj : type or callable
        A class (its ``__init__`` is wrapped; the message names the class of the object being built, so a
        subclass that inherits the constructor is named as itself), or a function or method (named by its
        qualified name, e.g. ``SafetyFilter.step``; under ``@classmethod``, put this decorator below it). One
        that takes ``**kwargs`` is returned as it is (it checks its options itself, with
        :func:`~safetyfilter.errors.check_options`).

    Returns
    -------
    The same class (its ``__init__`` wrapped) or the wrapped function; ``inspect.signature`` and the docs see
    the original signature. Positional arguments, and a keyword that is valid, cost one ``if`` per call.

    Raises
    ------
    TypeError
        If ``obj`` is neither a class nor a callable.
    """
    target = obj.__init__ if isinstance(obj, type) else obj
    if not callable(target):
        raise TypeError(f"strict_keywords takes a class or a function, not {type(obj).__name__}")
    params = inspect.signature(target).parameters.values()
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
        return obj
    valid = frozenset(p.name for p in params if p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD,
                                                             inspect.Parameter.KEYWORD_ONLY)
                      and p.name not in ("self", "cls"))
    cls_name = obj.__name__

    def refuse(kwargs, name: str) -> None:
        hint = HINTS.get(name, HINTS.get(cls_name))
        try:
            check_options(kwargs, valid, name)
        except ConfigurationError as exc:
            raise ConfigurationError(f"{exc}" + (f" ({hint})" if hint else "")) from None

    wrapper: Callable
    if isinstance(obj, type):
        @functools.wraps(target)
        def wrapper(self, *args, **kwargs):
            if kwargs and not valid.issuperset(kwargs):
                refuse(kwargs, type(self).__name__)  # a subclass that inherits this constructor is named
            return target(self, *args, **kwargs)

        obj.__init__ = wrapper
        return obj

    qualname = obj.__qualname__  # a method: ``SafetyFilter.step``

    @functools.wraps(target)
    def wrapper(*args, **kwargs):
        if kwargs and not valid.issuperset(kwargs):
            refuse(kwargs, qualname)
        return target(*args, **kwargs)

    return wrapper


def own_keywords(func):
    """:func:`strict_keywords` for a method on a control loop's hot path, without the wrapper's call: ``func``
    ends in ``**unknown`` and calls :func:`refuse_keywords` when that is not empty (one ``if`` per call). Its
    signature (``inspect.signature``, the docs) is shown without ``**unknown``.

    The one difference from :func:`strict_keywords`: a call that gives an unknown keyword and also misses a
    required argument raises Python's ``TypeError`` for the missing argument (the arguments are bound first).

    Parameters
    ----------
    func : callable
        A function whose last parameter is ``**unknown``.

    Returns
    -------
    The same function, its ``__signature__`` without ``**unknown``.

    Raises
    ------
    TypeError
        If ``func`` has no ``**`` parameter last.
    """
    sig = inspect.signature(func)
    params = list(sig.parameters.values())
    if not params or params[-1].kind is not inspect.Parameter.VAR_KEYWORD:
        raise TypeError(f"own_keywords takes a function whose last parameter is **kwargs, not {func.__qualname__}")
    func.__signature__ = sig.replace(parameters=params[:-1])
    return func


def refuse_keywords(unknown: dict, func) -> None:
    """Refuse the keywords ``unknown`` given to ``func`` (an :func:`own_keywords` function), as
    :func:`strict_keywords` does: a :class:`~safetyfilter.ConfigurationError` naming them and the valid ones.

    Parameters
    ----------
    unknown : dict
        The keywords ``func``'s ``**unknown`` collected (not empty).
    func : callable
        The function (its shown signature gives the valid keywords; its qualified name, the message's).

    Raises
    ------
    ConfigurationError
        Always.
    """
    valid = [p.name for p in inspect.signature(func).parameters.values()
             if p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
             and p.name not in ("self", "cls")]
    check_options(unknown, valid, func.__qualname__)
    raise ConfigurationError(f"{func.__qualname__} takes no options {sorted(unknown)}")  # (not reached)


def _has_bool_or_text(value) -> bool:
    """Whether ``value`` is, or holds, a bool or a string (numpy would read ``True`` as 1 and ``"2"`` as 2)."""
    if isinstance(value, (bool, np.bool_, str, bytes)):
        return True
    if isinstance(value, np.ndarray):
        return value.dtype.kind in "bUS" or (value.dtype.kind == "O" and any(map(_has_bool_or_text, value.flat)))
    if isinstance(value, (list, tuple)):
        return any(map(_has_bool_or_text, value))
    return False


def _real_array(value, name: str, error: type[ValueError] = ConfigurationError) -> np.ndarray:
    """``value`` as a float64 array; bools or strings (also inside a list): ``error``; other things that are not
    numbers: ``TypeError``; complex: ``error`` (naming ``name``)."""
    if _has_bool_or_text(value):
        raise error(f"{name} must be real numbers, got {value!r} (bools and strings are not taken as numbers)")
    try:
        if np.iscomplexobj(value):
            raise error(f"{name} must be real numbers, got complex {value!r} (the imaginary part is not dropped)")
        return np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, error):
            raise
        raise TypeError(f"{name} must be an array of numbers, got {value!r}") from exc


def real_array(value, name: str, what: str = "real numbers") -> np.ndarray:
    """``value`` as a float64 array of any shape; not numbers, complex or bool: :class:`ConfigurationError`
    naming ``name`` and saying it must be ``what``."""
    if isinstance(value, (bool, np.bool_)) or (isinstance(value, np.ndarray) and value.dtype.kind == "b"):
        raise ConfigurationError(f"{name} must be {what}, got {value!r}")
    try:
        return _real_array(value, name)
    except TypeError as exc:
        raise ConfigurationError(f"{name} must be {what}, got {value!r}") from exc


def user_array(value, name: str) -> np.ndarray:
    """What a user's function returned, as a float64 array of any shape: only real numbers are taken.

    Ints and floats of any precision (Python, numpy scalars or arrays, lists of them) are converted; a string or
    bytes (also one that reads as a number), ``None``, a masked array (its mask would be dropped), and arrays of
    objects, strings, bools or complex numbers are refused with a :class:`ConfigurationError` naming ``name``
    (e.g. ``"box: function"``) and what it returned, never converted."""
    what = None
    if isinstance(value, (str, bytes, bool, np.bool_)) or value is None:
        what = f"a {type(value).__name__}"
    elif isinstance(value, np.ma.MaskedArray):
        what = "a masked array (its mask would be dropped)"
    else:
        try:
            arr = np.asarray(value)
        except (TypeError, ValueError) as exc:  # ragged nested sequences
            raise ConfigurationError(f"{name} returned {value!r}, not real numbers ({exc})") from None
        if arr.dtype.kind not in "fiu":
            what = f"an array of dtype {arr.dtype}"
    if what is not None:
        raise ConfigurationError(f"{name} returned {what}: {value!r}; it must return real numbers (an int or float "
                                 "array, or a number)")
    return np.array(arr, dtype=float)


def state_array_problem(value, size: int) -> str | None:
    """What is wrong with a state's array that was replaced in place (``None``: a plain real array of ``size``
    entries): a masked array, another shape, or entries that are not real numbers (bool, complex, text, objects).
    Lists and tuples of numbers, other float or int dtypes, views and read-only arrays are fine."""
    if type(value) is np.ndarray and value.shape == (size,) and value.dtype.kind in "fiu":
        return None  # the common case, first (a plain ndarray is no masked array: the checks below pass)
    if np.ma.isMaskedArray(value):
        return "a masked array"
    arr = value if isinstance(value, np.ndarray) else np.asarray(value, dtype=object)
    if arr.shape != (size,):
        return f"{type(value).__name__} of shape {arr.shape}"
    if arr.dtype == object and not isinstance(value, np.ndarray):  # a list or tuple: its entries
        if not all(isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))
                   for x in arr.tolist()):
            return f"{type(value).__name__} holding non-numbers"
        return None
    if arr.dtype.kind not in "fiu":
        return f"an array of dtype {arr.dtype}"
    return None


def as_vector(value, name: str, size: int | None = None, *, allow_inf: bool = False,
              error: type[ValueError] = ConfigurationError) -> np.ndarray:
    """Return ``value`` as a float64 1-D array, refusing wrong shapes, complex numbers and NaN (and inf unless
    allowed); ``error``: the class raised for a wrong shape or value (``StateError`` for a state)."""
    arr = _real_array(value, name, error)
    if arr.ndim == 0 and size is None:
        arr = arr.reshape(1)
    if arr.ndim != 1 or (size is not None and arr.shape[0] != size):
        want = f"shape ({size},)" if size is not None else "a 1-D array"
        raise error(f"{name} must have {want}, got shape {arr.shape}")
    check_finite(arr, name, allow_inf=allow_inf, error=error)
    return arr


def as_matrix(value, name: str, cols: int) -> np.ndarray:
    """Return ``value`` as a float64 (m, cols) array; a single row of length ``cols`` becomes (1, cols)."""
    arr = _real_array(value, name)
    if arr.ndim == 1 and arr.shape[0] == cols:
        arr = arr.reshape(1, cols)
    if arr.ndim != 2 or arr.shape[1] != cols:
        raise ConfigurationError(f"{name} must have shape (m, {cols}), got shape {arr.shape}")
    check_finite(arr, name)
    return arr


def check_finite(arr: np.ndarray, name: str, *, allow_inf: bool = False,
                 error: type[ValueError] = ConfigurationError) -> None:
    """Refuse NaN (and inf unless allowed) in ``arr`` with ``error``."""
    if allow_inf:
        if np.isnan(arr).any():
            raise error(f"{name} contains NaN")
    elif not np.isfinite(arr).all():
        raise error(f"{name} contains NaN or inf")


def as_unit_quaternion(value, name: str = "quaternion", *, error: type[ValueError] = ConfigurationError) -> np.ndarray:
    """A (w, x, y, z) quaternion; renormalized if its norm is within 1e-6 of 1, refused (``error``) otherwise."""
    q = as_vector(value, name, 4, error=error)
    norm = math.sqrt(float(q @ q))
    if abs(norm - 1.0) > QUATERNION_TOLERANCE:
        raise error(
            f"{name} must be a unit quaternion (w, x, y, z); its norm is {norm:.9g} "
            f"(tolerance {QUATERNION_TOLERANCE:g})"
        )
    return q / norm


def as_gamma(value, name: str, rows: int) -> np.ndarray:
    """Per-row braking parameter: a scalar or one value per row, every one finite and < 0."""
    g = real_array(value, name, "a number < 0 (or one per row)")
    if g.ndim == 0:
        g = np.full(rows, float(g))
    if g.shape != (rows,):
        raise ConfigurationError(f"{name} must be a scalar or have shape ({rows},), got shape {g.shape}")
    if not np.isfinite(g).all():
        raise ConfigurationError(f"{name} contains NaN or inf")
    if (g >= 0).any():
        raise ConfigurationError(f"{name} must be < 0 (the braking a row may count on), got {g.tolist()}")
    return g


def as_violation_tol(value, name: str, rows: int) -> np.ndarray:
    """Per-row violation tolerance: a scalar or one value per row, every one finite and >= 0."""
    if np.asarray(value).dtype.kind in "SU":  # numpy would parse "1e-9"
        raise ConfigurationError(f"{name} must be a finite number >= 0 (or one per row), got {value!r}")
    t = real_array(value, name, "a finite number >= 0 (or one per row)")
    if t.ndim == 0:
        t = np.full(rows, float(t))
    if t.shape != (rows,):
        raise ConfigurationError(f"{name} must be a scalar or have shape ({rows},), got shape {t.shape}")
    if not np.isfinite(t).all() or (t < 0).any():
        raise ConfigurationError(f"{name} must be finite and >= 0 (h above it, in the row's unit, counts as "
                                 f"outside the set), got {t.tolist()}")
    return t


def real_number(value, name: str, what: str = "a real number") -> float:
    """``value`` as a float; a bool, a string, a complex number or anything ``float()`` refuses raises
    :class:`ConfigurationError` naming ``name`` and ``what`` is valid (nothing else is checked)."""
    if isinstance(value, (bool, np.bool_, str, bytes)) or np.iscomplexobj(value):  # float("1e-3") would parse
        raise ConfigurationError(f"{name} must be {what}, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{name} must be {what}, got {value!r}") from exc


def positive(value, name: str) -> float:
    """A finite number > 0 (not a bool)."""
    v = real_number(value, name, "a finite number > 0")
    if not math.isfinite(v) or v <= 0:
        raise ConfigurationError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def unit_vector(value, name: str) -> np.ndarray:
    """A non-zero 3-vector, normalized."""
    v = as_vector(value, name, 3)
    norm = float(np.linalg.norm(v))
    if norm < 1e-12:
        raise ConfigurationError(f"{name} must be a non-zero 3-vector, got {v.tolist()}")
    return v / norm


def as_poses(positions, quaternions) -> tuple[np.ndarray, np.ndarray]:
    """Poses along a trajectory: ``positions`` (N, 3) and unit ``quaternions`` (w, x, y, z) (N, 4), one N, finite.

    Quaternions are taken as given (a recorded trajectory is normalized by the system that produced it)."""
    P = _real_array(positions, "positions")
    Q = _real_array(quaternions, "quaternions")
    if P.ndim != 2 or P.shape[1] != 3:
        raise ConfigurationError(f"positions must have shape (N, 3), got shape {P.shape}")
    if Q.ndim != 2 or Q.shape[1] != 4:
        raise ConfigurationError(f"quaternions must have shape (N, 4) (w, x, y, z), got shape {Q.shape}")
    if P.shape[0] != Q.shape[0]:
        raise ConfigurationError(f"positions and quaternions must have one length, got {P.shape[0]} and {Q.shape[0]}")
    check_finite(P, "positions")
    check_finite(Q, "quaternions")
    return P, Q


def nonnegative(value, name: str) -> float:
    """A finite number >= 0 (not a bool)."""
    v = real_number(value, name, "a finite number >= 0")
    if not math.isfinite(v) or v < 0:
        raise ConfigurationError(f"{name} must be a finite number >= 0, got {value!r}")
    return v


def as_diagonal(value, name: str, *, strict: bool) -> tuple[float, float, float]:
    """A scalar or three diagonal entries; > 0 if ``strict``, else >= 0."""
    v = np.broadcast_to(real_array(value, name), (3,)) if np.ndim(value) == 0 else as_vector(value, name, 3)
    if not np.isfinite(v).all() or (v <= 0 if strict else v < 0).any():
        raise ConfigurationError(f"{name} must be finite and {'> 0' if strict else '>= 0'} (a scalar or 3 diagonal "
                                 f"entries), got {np.asarray(value).tolist()}")
    return tuple(float(x) for x in v)


def nonnegative_vector(value, name: str, n: int) -> np.ndarray:
    """A scalar or ``n`` values, every one finite and >= 0, as an (n,) array."""
    m = np.broadcast_to(real_array(value, name), (n,)) if np.ndim(value) == 0 else \
        as_vector(value, name, n)
    if not np.isfinite(m).all() or (m < 0).any():
        raise ConfigurationError(f"{name} must be finite and >= 0, got {np.asarray(value).tolist()}")
    return m


def as_indices(value, name: str, n: int) -> np.ndarray:
    """``n`` distinct non-negative integer indices."""
    arr = np.asarray(value)
    if arr.shape != (n,) or (arr.size and not np.issubdtype(arr.dtype, np.integer)):
        raise ConfigurationError(f"{name} must be {n} integers, got {value!r}")
    arr = arr.astype(np.intp)
    if (arr < 0).any() or np.unique(arr).size != n:
        raise ConfigurationError(f"{name} must be distinct and >= 0, got {arr.tolist()}")
    return arr


def as_input_bounds(bounds: Iterable, nu: int) -> tuple[np.ndarray, np.ndarray]:
    """An ``input_bounds`` pair ``(u_min, u_max)``, each a scalar or (nu,), as two (nu,) arrays, u_min <= u_max."""
    try:
        lo, hi = bounds
    except (TypeError, ValueError) as exc:
        raise ConfigurationError("input_bounds must be a pair (u_min, u_max)") from exc
    lo = np.broadcast_to(as_vector(np.atleast_1d(lo), "u_min", allow_inf=True), (nu,)).copy() if np.ndim(lo) == 0 \
        else as_vector(lo, "u_min", nu, allow_inf=True)
    hi = np.broadcast_to(as_vector(np.atleast_1d(hi), "u_max", allow_inf=True), (nu,)).copy() if np.ndim(hi) == 0 \
        else as_vector(hi, "u_max", nu, allow_inf=True)
    if (lo > hi).any():
        raise ConfigurationError(f"input_bounds: u_min > u_max at inputs {np.flatnonzero(lo > hi).tolist()}")
    return lo, hi


def input_bound(value, name: str, sign: float) -> np.ndarray | None:
    """``u_min``/``u_max``: None, a scalar or a 1-D array; NaN refused, and the infinity on the wrong side."""
    if value is None:
        return None
    if _has_bool_or_text(value):
        raise ConfigurationError(f"{name} must be a number or an array of numbers, got {value!r} (bools and strings "
                                 "are not taken as numbers)")
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a number or an array of numbers, got {value!r}") from exc
    if arr.ndim > 1:
        raise ConfigurationError(f"{name} must be a scalar or 1-D, got shape {arr.shape}")
    if np.isnan(arr).any():
        raise ConfigurationError(f"{name} contains NaN")
    if (arr == -sign * np.inf).any():
        raise ConfigurationError(f"{name} may not be {'+' if sign < 0 else '-'}inf (that would leave no admissible "
                                 "input)")
    return arr


def weight_matrix(value) -> np.ndarray | None:
    """The QP cost weight ``W``: None, a positive scalar or vector (diagonal), or a symmetric positive definite
    matrix."""
    if value is None:
        return None
    if _has_bool_or_text(value):
        raise ConfigurationError(f"weight must be a number or an array of numbers, got {value!r} (bools and strings "
                                 "are not taken as numbers)")
    try:
        W = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"weight must be a number or an array of numbers, got {value!r}") from exc
    if not np.isfinite(W).all():
        raise ConfigurationError("weight contains NaN or inf")
    if W.ndim <= 1:
        if (W <= 0).any():
            raise ConfigurationError(f"weight must be > 0 (a diagonal W), got {W.tolist()}")
        return W
    if W.ndim != 2 or W.shape[0] != W.shape[1]:
        raise ConfigurationError(f"weight must be a scalar, a vector or a square matrix, got shape {W.shape}")
    if not np.allclose(W, W.T, rtol=1e-12, atol=1e-12 * np.abs(W).max()):
        raise ConfigurationError("weight must be symmetric")
    try:
        np.linalg.cholesky(W)
    except np.linalg.LinAlgError:
        raise ConfigurationError("weight must be positive definite") from None
    return W


def broadcast_to_inputs(value: np.ndarray | None, nu: int, name: str, default: float) -> np.ndarray:
    """``value`` (None, a scalar or (nu,)) as an (nu,) array; ``default`` where it is None."""
    if value is None:
        return np.full(nu, default)
    if value.ndim == 0:
        return np.full(nu, float(value))
    if value.shape != (nu,):
        raise ConfigurationError(f"{name} must be a scalar or have shape ({nu},) (the input size), got {value.shape}")
    return value.astype(float, copy=True)
