"""docs/cli.md's tables of arguments are the parser's (docs/cli_reference.py), so the page cannot drift."""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
spec = importlib.util.spec_from_file_location("cli_reference", ROOT / "docs" / "cli_reference.py")
cli_reference = importlib.util.module_from_spec(spec)
spec.loader.exec_module(cli_reference)


def test_the_committed_page_is_what_the_parser_generates():
    page = (ROOT / "docs" / "cli.md").read_text()
    assert cli_reference.render(page) == page, "run python docs/cli_reference.py"


def test_every_command_has_its_generated_block():
    page = (ROOT / "docs" / "cli.md").read_text()
    blocks = [m["name"] for m in cli_reference.BLOCK.finditer(page)]
    assert sorted(blocks) == sorted(["safetyfilter", "bench", "sweep", "run"])  # list takes no arguments


def test_run_lists_every_law_and_bench_every_suite():
    from safetyfilter.harness.suites import SUITES
    from safetyfilter.laws import LAW_NAMES

    page = (ROOT / "docs" / "cli.md").read_text()
    run = page[page.index("<!-- cli-reference: run -->"):]
    law = next(line for line in run.splitlines() if line.startswith("| `--law LAW`"))
    assert all(name in law for name in LAW_NAMES)
    suite = next(line for line in page.splitlines() if line.startswith("| `--suite SUITE`"))
    assert all(name in suite for name in SUITES)


def test_a_stale_table_is_caught():
    page = (ROOT / "docs" / "cli.md").read_text()
    stale = page.replace("| `--full` |", "| `--fuller` |")
    assert cli_reference.render(stale) != stale


def test_a_block_for_a_command_that_does_not_exist_is_an_error():
    with pytest.raises(KeyError, match="no command 'nosuch'"):
        cli_reference.render("<!-- cli-reference: nosuch -->\n<!-- /cli-reference -->")
