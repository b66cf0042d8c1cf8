"""docs/own-constraint.md: its Python blocks run as written, in order, in one namespace (the page's checks of the
analytic gradient and curvature against finite differences are assertions), and the page is in the toctree."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "docs" / "own-constraint.md"


def test_the_page_runs_as_written(capsys):
    blocks = re.findall(r"```python\n(.*?)```", PAGE.read_text(), flags=re.S)
    assert len(blocks) == 4, "the constraint, the check, the filter, the finite-difference twin"
    namespace = {"__name__": "__own_constraint__"}
    for code in blocks:
        exec(compile(code, str(PAGE), "exec"), namespace)
    out = capsys.readouterr().out
    assert "agree with finite differences at 100 random states" in out and "cylinder.wall: h = " in out
    assert namespace["worst"] < 1e-6


def test_the_page_is_in_the_user_guide():
    assert re.search(r"^own-constraint$", (ROOT / "docs" / "index.md").read_text(), re.M)
