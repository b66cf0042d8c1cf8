"""The API index's one-line summaries are whole first sentences: Sphinx's autosummary ends a summary at the first
'. ' it can, so an abbreviation such as "eq." in a first sentence cut it ("A block of constraint rows h(x) <= 0
(seed eq.")."""

import importlib
import inspect
import re
from pathlib import Path

import pytest

autosummary = pytest.importorskip("sphinx.ext.autosummary", reason="the docs extra (Sphinx) is not installed")
from docutils.frontend import get_default_settings  # noqa: E402  (with Sphinx, docutils is there)
from docutils.parsers.rst import Parser  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
ABBREVIATION = re.compile(r"\b(eq|Eq|eqs|Fig|Figs|fig|cf|vs|approx|resp|no|Sec|al|Ref|ch)\.$")


def api_entries() -> list[tuple[str, str]]:
    """(module, name) of every autosummary entry of the API pages."""
    out = []
    for page in ("index.rst", "harness.rst"):
        module = None
        for line in (ROOT / "docs" / "api" / page).read_text().splitlines():
            if m := re.match(r"\.\. currentmodule:: (\S+)", line):
                module = m.group(1)
            elif (m := re.match(r"   ([A-Za-z_][\w.]*)$", line)) and module:
                out.append((module, m.group(1)))
    return out


def resolve(module: str, name: str):
    try:
        return importlib.import_module(f"{module}.{name}")
    except ImportError:
        obj = importlib.import_module(module)
        for part in name.split("."):
            obj = getattr(obj, part)
        return obj


ENTRIES = api_entries()


def test_the_pages_list_entries():
    assert len(ENTRIES) > 50 and ("safetyfilter", "Constraint") in ENTRIES


@pytest.mark.parametrize("module, name", ENTRIES, ids=[f"{m}.{n}" for m, n in ENTRIES])
def test_each_summary_is_a_whole_first_sentence(module, name):
    doc = inspect.getdoc(resolve(module, name)) or ""
    summary = autosummary.extract_summary(doc.splitlines(), get_default_settings(Parser))
    assert summary, f"{module}.{name} has no docstring summary"
    first = " ".join(doc.split("\n\n")[0].split())
    assert first.startswith(summary.rstrip(".")), (summary, first)
    assert summary.count("(") == summary.count(")"), f"cut inside parentheses: {summary!r}"
    assert summary.count("``") % 2 == 0, f"cut inside a literal: {summary!r}"
    assert not ABBREVIATION.search(summary), f"cut at an abbreviation: {summary!r}"
