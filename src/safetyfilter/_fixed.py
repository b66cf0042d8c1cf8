"""Parameters fixed at construction: read-only arrays, and attributes that refuse to be rebound.

A filter compiles its constraints, law and backend once (stacked rows, a law kernel, a solver): a parameter
changed afterwards would be ignored by every filter already built on the object. So each parameter array is a
read-only copy (an in-place write raises numpy's ``ValueError: assignment destination is read-only`` at once)
and rebinding a parameter attribute raises a :class:`~safetyfilter.ConfigurationError`. Copies
(``copy.copy``, ``copy.deepcopy``, ``pickle``) keep the rule: numpy's deep copy of a read-only array is
writeable, so :meth:`FixedParameters.__setstate__` makes the copy's arrays read-only again.

A class lists its parameter attributes in ``_parameters`` (the lists of its bases are included); the first
assignment of each (in the constructor) stores it, frozen (:func:`frozen`); later ones raise.
"""

from __future__ import annotations

import numpy as np

from .errors import ConfigurationError

_NAMES: dict[type, frozenset[str]] = {}


def frozen(value):
    """A read-only copy of an array (the caller's array is left writeable); anything else as it is."""
    if isinstance(value, np.ndarray):
        if value.flags.writeable or value.base is not None:
            value = value.copy()
        value.flags.writeable = False
    return value


def parameter_names(cls: type) -> frozenset[str]:
    """The parameter attributes of ``cls``: the union of ``_parameters`` over its MRO."""
    names = _NAMES.get(cls)
    if names is None:
        names = _NAMES[cls] = frozenset(n for klass in cls.__mro__ for n in klass.__dict__.get("_parameters", ()))
    return names


class FixedParameters:
    """Mixin: the attributes named in ``_parameters`` are fixed at construction (see the module docstring)."""

    __slots__ = ()
    _parameters: tuple[str, ...] = ()

    def __setattr__(self, name: str, value) -> None:
        if name in parameter_names(type(self)):
            if name in self.__dict__:
                raise ConfigurationError(
                    f"{type(self).__name__}.{name}: parameters are fixed at construction (a filter built on this "
                    f"object compiled them already); build a new {type(self).__name__} with the new value")
            value = frozen(value)
        object.__setattr__(self, name, value)

    def __delattr__(self, name: str) -> None:
        if name in parameter_names(type(self)):
            raise ConfigurationError(f"{type(self).__name__}.{name}: parameters are fixed at construction; it cannot "
                                     "be deleted")
        object.__delattr__(self, name)

    def _store(self, **parameters) -> None:
        """Store validated parameters, frozen; the one place a later ``update`` would write them through."""
        for name, value in parameters.items():
            object.__setattr__(self, name, frozen(value))

    def _write(self, **values) -> None:
        """Write validated values IN PLACE into stored parameter arrays of the same shape (an ``update``): every
        filter holding the array, or the compiled core's pointer to it, reads the new values on its next step.
        The arrays stay read-only to everyone else."""
        for name, value in values.items():
            buf = self.__dict__[name]
            buf.flags.writeable = True  # (the stored arrays own their data: frozen() copied views)
            try:
                buf[...] = value
            finally:
                buf.flags.writeable = False

    def __setstate__(self, state: dict) -> None:
        names = parameter_names(type(self))
        # a copy of its own of every parameter array, also in a shallow copy: an update() writes in place, and a
        # copy keeps the values it had
        self.__dict__.update({k: frozen(v.copy() if isinstance(v, np.ndarray) else v) if k in names else v
                              for k, v in state.items()})
