"""Sphinx configuration: ``python -m sphinx -W --keep-going -b html docs docs/_build/html``.

Pages are MyST Markdown; the notebooks (``notebooks/*.ipynb``, committed with their outputs) are copied into
``docs/_notebooks/`` at build time and rendered by myst-nb without executing them (the test suite executes
them). The build is nitpicky: a cross-reference to a name that does not exist fails it.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT / "src"))  # the docstrings of this checkout (the compiled core is not needed)

import safetyfilter  # noqa: E402

project = "safetyfilter"
author = "safetyfilter developers"
copyright = "safetyfilter developers, BSD-3-Clause"
release = version = safetyfilter.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "myst_nb",
]

# the notebooks live in notebooks/ (tests execute them there); a fresh copy per build keeps the docs in step
# with them from a clean checkout, without symlinks
_NB = DOCS / "_notebooks"
shutil.rmtree(_NB, ignore_errors=True)
_NB.mkdir()
for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
    shutil.copy2(nb, _NB / nb.name)

# Objects are documented where users import them (``sf.SafetyFilter``, ``sf.harness.Plant``), not in the
# private module that defines them: naming them so makes type hints and docstring references resolve to one
# target (autodoc names an annotation by its ``__module__``); the first module listing a name claims it.
# Affects this build only.
_PUBLIC = ["safetyfilter", "safetyfilter.laws", "safetyfilter.backends", "safetyfilter.constraints",
           "safetyfilter.systems", "safetyfilter.harness", "safetyfilter.harness.scenarios"]


def _public_names() -> None:
    import importlib
    import inspect

    claimed: set[int] = set()
    for modname in _PUBLIC:
        module = importlib.import_module(modname)
        for name in module.__all__:
            obj = getattr(module, name)
            if (inspect.isclass(obj) or inspect.isfunction(obj)) and id(obj) not in claimed:
                if obj.__module__.startswith("safetyfilter"):
                    obj.__module__ = modname
                    claimed.add(id(obj))


_public_names()

templates_path = ["_templates"]
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "**.ipynb_checkpoints"]
root_doc = "index"

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
nb_execution_mode = "off"  # committed with outputs; tests/test_notebooks.py executes them
# widget state is not embedded in the committed notebooks: their static outputs render, the widgets do not
nb_mime_priority_overrides = [("html", "application/vnd.jupyter.widget-view+json", None)]

autosummary_generate = True
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_format = "short"
napoleon_numpy_docstring = True
napoleon_google_docstring = True
napoleon_use_rtype = False
# "Attributes" sections as fields: the class template lists the attributes already (:undoc-members:), an
# attribute directive per entry would describe each object twice
napoleon_use_ivar = True

# Every cross-reference must resolve; these are third-party types in signatures, which the site does not
# document (no intersphinx: the build needs no network)
nitpicky = True
nitpick_ignore_regex = [
    (r"py:.*", r"(np|numpy|npt|numpy\.typing|scipy|pinocchio|pin|matplotlib|collections\.abc|typing)(\..*)?"),
    (r"py:class", r"(pathlib|enum)\..*"),  # the standard library's, in signatures and base classes
    # Law.bind returns the law's private compiled form; users call it through SafetyFilter only
    (r"py:class", r"safetyfilter\.laws\.(base\.)?_Kernel"),
    # the private mixin that fixes parameters at construction (docs/concepts.md), a base class of the public ones
    (r"py:class", r"safetyfilter\._fixed\.FixedParameters"),
    # the private base of ArmClearance and SelfClearance (their shared row machinery), shown as their base class
    (r"py:class", r"safetyfilter\.constraints\.body\._BodyRows"),
    (r"py:class", r"(ArrayLike|NDArray|Callable|Iterable|Sequence|Mapping|Any|Path|TextIO|Figure|Axes)"),
    (r"py:class", r"(optional|default.*|array.like|array|float|int|bool|str|dict|list|tuple|None|callable)"),
    (r"py:class", r"(iterable|sequence)"),
]

html_theme = "furo"
html_title = f"safetyfilter {release}"
html_static_path: list[str] = []
