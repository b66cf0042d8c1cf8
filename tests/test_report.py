import csv
import io
import json

import pytest

from safetyfilter import report

ROWS = [
    {"scenario": "s1", "law": "reduced", "backend": "analytic", "switches": 4, "tv_u": 12.3456, "overshoot": 0.0,
     "step_us_median": 25.1, "note": "x"},
    {"scenario": "s1", "law": "conventional", "backend": "qp:daqp", "switches": 120, "tv_u": 1234.5,
     "overshoot": 3.2e-4, "step_us_median": float("nan"), "note": "y"},
]
COLUMNS = ["scenario", "law", "backend", "switches", "tv_u", "overshoot", "step_us_median"]


def test_environment_names_machine_python_and_versions():
    env = report.environment()
    assert {"date", "machine", "python", "packages"} <= set(env)
    assert "cores" in env["machine"] and env["packages"]["numpy"]


def test_table_and_markdown_carry_the_header_and_every_row():
    header = {"date": "today", "law parameters": {"n": 10, "g": 0.5}}
    for fmt in ("table", "markdown"):
        text = report.render(ROWS, COLUMNS, fmt, header=header, title="bench")
        assert "date: today" in text and "law parameters: n=10, g=0.5" in text
        assert "3.200e-04" in text and "1234" in text and text.count("s1 ") == 2
    md = report.render(ROWS, COLUMNS, "markdown")
    assert md.splitlines()[0] == "| " + " | ".join(COLUMNS) + " |"
    assert "3.200e-04" in report.render(ROWS, COLUMNS, "table")


def test_csv_and_json_are_complete_and_machine_readable():
    rows = list(csv.DictReader(io.StringIO(report.render(ROWS, COLUMNS, "csv"))))
    assert len(rows) == 2 and rows[1]["backend"] == "qp:daqp" and rows[0]["note"] == "x"
    assert rows[1]["step_us_median"] == ""
    data = json.loads(report.render(ROWS, COLUMNS, "json"))["rows"]
    assert data[0]["switches"] == 4 and data[1]["step_us_median"] is None and data[1]["note"] == "y"


def test_unknown_format_is_refused():
    with pytest.raises(ValueError, match="unknown format 'xml'; choose one of table, markdown, csv, json"):
        report.render(ROWS, COLUMNS, "xml")


@pytest.mark.parametrize("value, text", [(None, "-"), (True, "yes"), (3, "3"), (0.0, "0"), (2.5e-5, "2.500e-05"),
                                         (123456.0, "1.235e+05"), (12.34567, "12.35"), (float("nan"), "-")])
def test_format_value(value, text):
    assert report.format_value(value) == text


# --- the one JSON writer -------------------------------------------------------------------------------------

import enum  # noqa: E402
import math  # noqa: E402

import numpy as np  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import safetyfilter as sf  # noqa: E402


class Colour(enum.Enum):
    RED = "red"
    TWO = 2


def _strict(text: str):
    def refuse(token):
        raise AssertionError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=refuse)


scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-10**12, 10**12), st.text(max_size=5),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(allow_nan=True, allow_infinity=True).map(np.float64),
    st.floats(width=32, allow_nan=True, allow_infinity=True).map(np.float32),
    st.integers(-2**31, 2**31).map(np.int64), st.booleans().map(np.bool_),
    st.sampled_from(list(Colour) + list(sf.Status)),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4).map(np.array),
)
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.lists(inner, max_size=3).map(tuple),
    st.dictionaries(st.text(max_size=4), inner, max_size=4)), max_leaves=25)


def expected(value):
    """What the writer must produce, by another route: numpy through Python numbers, then non-finite -> None."""
    if isinstance(value, dict):
        return {str(k): expected(v) for k, v in value.items()}
    if isinstance(value, enum.Enum):
        return expected(value.value)
    if isinstance(value, np.ndarray):
        return [expected(float(v)) for v in value]
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        value = float(value)
    if isinstance(value, (list, tuple)):
        return [expected(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


@given(values)
def test_to_json_writes_strict_json_with_non_finite_numbers_as_null(value):
    assert _strict(report.to_json(value)) == expected(value)
    assert _strict(report.to_json(value, indent=None)) == expected(value)


def test_to_json_refuses_what_json_cannot_hold_naming_its_type():
    with pytest.raises(TypeError, match="cannot write a object as JSON"):
        report.to_json({"a": [object()]})


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=6))
def test_every_format_writes_non_finite_numbers_as_missing(xs):
    rows = [{"scenario": "s", "x": x} for x in xs]
    data = _strict(report.render(rows, ["scenario", "x"], "json"))["rows"]
    assert [r["x"] for r in data] == [x if math.isfinite(x) else None for x in xs]
    cells = [r["x"] for r in csv.DictReader(io.StringIO(report.render(rows, ["scenario", "x"], "csv")))]
    assert [c == "" for c in cells] == [math.isnan(x) for x in xs]


# --- schema, legend, width ------------------------------------------------------------------------------------

SCHEMA = {"scenario": {"unit": "", "meaning": "which scenario"}, "tv_u": {"unit": "SI/s", "meaning": "variation"},
          "overshoot": {"unit": "mm", "meaning": "deepest penetration"}}


def test_human_formats_print_a_legend_and_json_carries_the_schema():
    for fmt in ("table", "markdown"):
        text = report.render(ROWS, COLUMNS, fmt, schema=SCHEMA)
        assert "tv_u [SI/s]: variation" in text and "overshoot [mm]: deepest penetration" in text
        assert "scenario: which scenario" in text and "note" not in text  # the columns shown, no others
    data = _strict(report.render(ROWS, COLUMNS, "json", schema=SCHEMA, header={"date": "today"}, title="t"))
    assert data["columns"] == SCHEMA and data["header"] == {"date": "today"} and data["title"] == "t"


def test_sections_are_tables_of_their_own_and_leave_out_rows_without_their_keys():
    rows = [{"scenario": "a", "tv_u": 1.5, "overshoot": 2.5}, {"scenario": "b", "tv_u": 3.5}]
    sections = {"command": ["scenario", "tv_u"], "position rows": ["scenario", "overshoot"]}
    for fmt in ("table", "markdown"):
        text = report.render(rows, sections, fmt, schema=SCHEMA)
        tail = text[text.index("position rows"):]
        assert "command" in text and "a " in tail and "b " not in tail
        assert text.count("scenario: which scenario") == 1  # each legend entry once


names = st.text("abcdefghij_", min_size=1, max_size=14).filter(lambda s: s.strip("_"))


@settings(deadline=None)  # the first call imports rich
@given(st.lists(names, min_size=1, max_size=12, unique=True), st.integers(1, 5), st.data())
def test_the_terminal_table_fits_its_width_and_shows_every_value(cols, n, data):
    num = st.floats(-1e6, 1e6, allow_nan=False) | st.integers(-10**6, 10**6)
    rows = [{"scenario": data.draw(st.sampled_from(["paper-sim", "overconstrained"])),
             **{c: data.draw(num) for c in cols}} for _ in range(n)]
    text = report.render(rows, ["scenario", *cols], "table", header={"machine": "x" * 300}, title="bench")
    assert max(len(line) for line in text.splitlines()) <= report.TABLE_WIDTH
    body = text[text.index("scenario"):]
    for r in rows:
        for c in cols:
            assert report.format_value(r[c]) in body  # never cropped nor folded
