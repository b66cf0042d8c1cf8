"""A resumed sweep's first line counts the runs it will actually run (it said "60 runs on local Dask cluster"
when 27 ran), and how many the store already holds."""

from hypothesis import given
from hypothesis import strategies as st

from safetyfilter.harness.cli import main
from safetyfilter.harness.sweep_command import start_line
from tests.test_sweep import FAST


def test_a_resumed_sweep_says_how_many_runs_it_will_run(tmp_path, capsys):
    store = str(tmp_path / "s.sqlite")
    assert main(["sweep", *FAST, "--param", "n=2,4", "--store", store]) == 0
    assert "safetyfilter sweep: 2 runs on " in capsys.readouterr().err
    assert main(["sweep", *FAST, "--param", "n=2,4,6", "--store", store, "--resume"]) == 0
    err = capsys.readouterr().err
    assert "safetyfilter sweep: 1 of 3 runs on " in err and ", 2 already in the store, store " in err
    assert main(["sweep", *FAST, "--param", "n=2,4,6", "--store", store, "--resume"]) == 0
    assert "safetyfilter sweep: 0 of 3 runs to run (all 3 already in the store)" in capsys.readouterr().err


@given(st.integers(1, 10_000), st.data())
def test_the_line_leads_with_the_work_ahead(total, data):
    todo = data.draw(st.integers(0, total))
    line = start_line(total, todo, "this process")
    assert line.startswith(f"{todo} ")
    if todo < total:
        assert f"{total - todo} already in the store" in line
