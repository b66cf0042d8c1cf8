"""The pre-0.2 module paths (``safetyfilter.sim``, ``safetyfilter.control``, ``safetyfilter.scenarios``, ...)
as aliases of the modules that now hold the code, under :mod:`safetyfilter.harness`.

An import of an old path returns the *same* module object as the new one (no second copy of its classes),
so ``from safetyfilter.sim import simulate`` and ``mock.patch("safetyfilter.sim.time")`` keep working. Nothing
is imported until an old path is used.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys

_H = "safetyfilter.harness"

ALIASES: dict[str, str] = {
    "safetyfilter.sim": f"{_H}.simulation",
    "safetyfilter.metrics": f"{_H}.metrics",
    "safetyfilter.bench": f"{_H}.bench",
    "safetyfilter.report": f"{_H}.report",
    "safetyfilter.suites": f"{_H}.suites",
    "safetyfilter.plotting": f"{_H}.plotting",
    "safetyfilter.cli": f"{_H}.cli",
    "safetyfilter.control": f"{_H}.control",
    "safetyfilter.control.nominal": f"{_H}.nominal.base",
    "safetyfilter.control.admittance": f"{_H}.nominal.admittance",
    "safetyfilter.control.joint_nominal": f"{_H}.nominal.joint_space",
    "safetyfilter.control.reference": f"{_H}.nominal.references",
    "safetyfilter.control.plant": f"{_H}.plants.base",
    "safetyfilter.control.pd": f"{_H}.plants.double_integrator",
    "safetyfilter.control.computed_torque": f"{_H}.plants.computed_torque",
    "safetyfilter.control.wrench": f"{_H}.wrenches",
    "safetyfilter.scenarios": f"{_H}.scenarios",
}
"""Old module path -> the module that holds it now. ``safetyfilter.scenarios.<x>`` maps to
``safetyfilter.harness.scenarios.<x>``."""


def target(fullname: str) -> str | None:
    """The module an old path names, or ``None`` if ``fullname`` is not an old path."""
    if fullname in ALIASES:
        return ALIASES[fullname]
    if fullname.startswith(f"{_H}.control."):  # ``from safetyfilter.control import plant`` asks for this name
        return ALIASES.get("safetyfilter.control." + fullname[len(f"{_H}.control."):])
    if fullname.startswith("safetyfilter.scenarios."):
        return _H + fullname[len("safetyfilter"):]
    return None


class _AliasFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    # first on sys.meta_path: otherwise the path finder would load ``safetyfilter.scenarios.base`` a second
    # time from the aliased package's __path__, as a distinct module
    def find_spec(self, fullname, path=None, target_=None):
        new = target(fullname)
        if new is None:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def __init__(self):
        self._specs: dict[str, importlib.machinery.ModuleSpec] = {}  # by real name: imports may interleave

    def create_module(self, spec):
        module = importlib.import_module(target(spec.name))
        self._specs[module.__name__] = module.__spec__
        return module

    def exec_module(self, module):
        # the import system set the alias's spec on the real module: give it its own back
        module.__spec__ = self._specs.pop(module.__name__, module.__spec__)
        if module.__name__ == f"{_H}.control" and not hasattr(module, "__path__"):
            # the old ``safetyfilter.control`` was a package: its submodule paths need a (here empty) __path__
            # to be looked up at all, and this finder answers them
            module.__path__ = []


def install() -> None:
    """Put the alias finder first on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, _AliasFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _AliasFinder())
