"""The documentation site's sources stay in step with the code: the CLI page lists every flag, the API reference
lists every public name, and nothing cites a document that is not in the repository. (The build itself,
``python -m sphinx -W --keep-going -b html docs docs/_build/html``, runs in ``.ci/run``.)"""

import re
import subprocess
import sys
from pathlib import Path

import pytest

import safetyfilter as sf

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
SUBCOMMANDS = ("bench", "sweep", "run", "list")


def help_text(*args: str) -> str:
    out = subprocess.run([sys.executable, "-m", "safetyfilter", *args, "--help"], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    return out.stdout


@pytest.mark.parametrize("command", [(), *((s,) for s in SUBCOMMANDS)], ids=lambda c: " ".join(c) or "top")
def test_cli_page_lists_every_flag(command):
    page = (DOCS / "cli.md").read_text()
    text = help_text(*command)
    flags = set(re.findall(r"(?<![\w-])(--[a-z][a-z-]*)", text))
    assert "--help" in flags
    missing = sorted(f for f in flags if f"`{f}" not in page)
    assert not missing, f"docs/cli.md does not document {missing} of `safetyfilter {' '.join(command)}`"


def test_cli_page_has_every_subcommand_and_the_positional():
    page = (DOCS / "cli.md").read_text()
    top = help_text()
    listed = re.search(r"\{([a-z,]+)\}", top).group(1).split(",")
    assert sorted(listed) == sorted(SUBCOMMANDS)
    for sub in listed:
        assert f"## `safetyfilter {sub}`" in page
    assert "| `scenario` |" in page  # run's positional argument


def test_api_reference_lists_every_public_name():
    pages = (DOCS / "api" / "index.rst").read_text() + (DOCS / "api" / "harness.rst").read_text()
    modules = {"control", "metrics", "plotting", "scenarios"}
    for name in sf.__all__:
        if name == "__version__":
            continue
        if name in modules:
            assert f"safetyfilter.{name}" in pages, name
        else:
            assert re.search(rf"^\s+{re.escape(name)}$|``(safetyfilter\.)?{re.escape(name)}``", pages, re.M), name


def test_nothing_cites_a_document_outside_the_repository():
    design = "DESIGN" + ".md"
    shared = "../" + "shared"
    found = []
    for path in ROOT.rglob("*"):
        rel = path.relative_to(ROOT)
        hidden = any(part.startswith(".") and part != ".ci" for part in rel.parts)
        if hidden or {"_build", "_notebooks"} & set(rel.parts):
            continue
        if path.suffix in {".py", ".md", ".rst", ".ipynb", ".toml", ".txt"} or path.name == "run":
            text = path.read_text(errors="replace")
            if design in text or shared in text:
                found.append(str(rel))
    assert not found, found
