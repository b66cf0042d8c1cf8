"""Each published measurement names its own machine, in the words of the code that measured: the sweep page
includes the record ``benchmarks/sweep_throughput.py --record`` wrote, header and all, instead of a machine
typed by hand (it named an Intel Xeon while the performance page named an AMD EPYC)."""

import re
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st

from safetyfilter.harness import report

ROOT = Path(__file__).resolve().parent.parent
RECORD = ROOT / "benchmarks" / "results" / "sweep_throughput.md"


def test_the_header_names_date_machine_versions_and_load_then_the_settings():
    lines = report.measurement_header(runs="40 of paper-exp")
    keys = [line.split(":", 1)[0] for line in lines]
    assert keys[:4] == ["date", "machine", "python", "packages"] and keys[-1] == "runs"
    assert lines[1] == f"machine: {report.environment()['machine']}"


@given(st.dictionaries(st.from_regex(r"[a-z]{1,8}", fullmatch=True), st.text(min_size=1, max_size=20).filter(
    lambda t: "\n" not in t and "\r" not in t), max_size=4))
def test_settings_come_after_the_environment_in_order(settings):
    settings = {k: v for k, v in settings.items() if k not in ("date", "machine", "python", "packages", "load")}
    lines = report.measurement_header(**settings)
    assert lines[len(lines) - len(settings):] == [f"{k}: {v}" for k, v in settings.items()]


def test_the_sweep_page_includes_the_record_and_types_no_machine():
    page = (ROOT / "docs" / "sweeps.md").read_text()
    assert "```{include} ../benchmarks/results/sweep_throughput.md" in page
    assert not re.search(r"Xeon|EPYC|\d-core", page), "a machine named by hand"
    record = RECORD.read_text()
    head = record.split("```text\n", 1)[1].split("```", 1)[0].splitlines()
    assert [line.split(":", 1)[0] for line in head[:4]] == ["date", "machine", "python", "packages"]
    assert "| mode | runs/min | s per run | cluster |" in record
