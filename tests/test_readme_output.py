"""What the README's examples print is labelled: every value with the row it belongs to and its unit."""

import re

from tests.test_readme import python_blocks


def run_block(index, capsys) -> str:
    exec(compile(python_blocks()[index], "README.md", "exec"), {"__name__": "__readme__"})
    return capsys.readouterr().out


def test_the_quickstart_names_each_row_and_its_unit(capsys):
    out = run_block(0, capsys)
    for label, unit in (("box.x_min", "m"), ("box.x_max", "m"), ("cone.angle", "rad"), ("cone.far", "rad")):
        assert re.search(rf"^{re.escape(label)} +h = [+-]\d\.\d{{4}} {unit}$", out, re.M), (label, out)


def test_the_laws_example_gives_the_overshoot_with_its_units(capsys):
    out = run_block(3, capsys)
    lines = [line for line in out.splitlines() if "overshoot" in line]
    assert len(lines) == 6
    for line in lines:
        assert re.search(r"overshoot: box \S+ mm, cone \S+ mrad$", line), line
