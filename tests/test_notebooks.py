"""The notebooks in ``notebooks/`` run top to bottom, headless, and are committed with their outputs.

Each notebook is executed by nbclient in a temporary copy (the committed file is never rewritten by the tests),
with a per-cell timeout against a hung kernel, retried once on a fresh kernel (no wall-time assertion: a cold
run on a busy machine may take minutes); any cell error fails the test. The execution tests are marked
``slow``. The kernel is ipykernel's own ``python3`` (``sys.executable``, whatever kernelspecs the machine has
registered) and imports the same ``safetyfilter`` as the tests.

Adding a notebook is one line in :data:`NOTEBOOKS`. To execute the notebooks in place and save their outputs
(after editing one): ``python -m tests.test_notebooks --write [NAME ...]``.
"""

from __future__ import annotations

import os
import shutil
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOK_DIR = ROOT / "notebooks"

NOTEBOOKS = [
    "01_invariance_function.ipynb",
    "02_constraint_configurations.ipynb",
    "03_chattering.ipynb",
    "04_backends.ipynb",
    "05_manipulator.ipynb",
]
"""Executed by the tests and listed in ``notebooks/README.md``, in order."""

CELL_TIMEOUT_S = 120
"""A cell that runs this long is hung (nbclient's timeout), not slow: the slowest cell takes about 12 s on a busy
machine; the tests make no wall-time assertion."""


def _kernel_env() -> dict[str, str]:
    """The kernel's environment: ours, with the ``safetyfilter`` the tests import first on its path."""
    import safetyfilter

    env = dict(os.environ)
    src = str(Path(safetyfilter.__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join([src, *[p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]])
    env.pop("MPLBACKEND", None)  # the notebooks ask for the inline backend themselves; let ipykernel default to it
    return env


def execute(path: Path, workdir: Path, timeout: int = CELL_TIMEOUT_S):
    """Execute the notebook at ``path`` with ``workdir`` as the kernel's working directory.

    Returns ``(notebook, seconds)``; raises ``nbclient.exceptions.CellExecutionError`` on a cell error.
    """
    import nbformat
    from jupyter_client.kernelspec import KernelSpecManager
    from jupyter_client.manager import AsyncKernelManager
    from nbclient import NotebookClient

    nb = nbformat.read(path, as_version=4)
    # no kernelspec directories: jupyter_client falls back to ipykernel's native python3 (sys.executable)
    km = AsyncKernelManager(kernel_name="python3", kernel_spec_manager=KernelSpecManager(kernel_dirs=[]))
    client = NotebookClient(nb, km=km, timeout=timeout, allow_errors=False, record_timing=False,
                            store_widget_state=True, resources={"metadata": {"path": str(workdir)}})
    t0 = time.perf_counter()
    client.execute(env=_kernel_env())
    return nb, time.perf_counter() - t0


def _needs_jupyter():
    for mod in ("nbclient", "nbformat", "ipykernel", "jupyter_client"):
        pytest.importorskip(mod, reason="the notebook tests need the 'notebooks' extra: pip install '.[test]'")


@pytest.mark.slow
@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_runs_headless(name, tmp_path):
    _needs_jupyter()
    src = NOTEBOOK_DIR / name
    copy = tmp_path / name
    shutil.copy(src, copy)
    before = src.read_bytes()
    from nbclient.exceptions import CellTimeoutError

    try:
        execute(copy, tmp_path)
    except CellTimeoutError:
        # now and then a freshly started kernel never receives the first request (client and kernel both sit
        # idle, seen with ipykernel 7 on a busy machine): a lost message, not a slow cell. Once more, on a fresh
        # kernel; a cell that really hangs times out again and fails.
        shutil.copy(src, copy)
        execute(copy, tmp_path)
    assert src.read_bytes() == before, "executing a copy must leave the committed notebook unchanged"


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_committed_with_outputs(name):
    """Every code cell of the committed file was executed, in order, without error, and figures are embedded."""
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(NOTEBOOK_DIR / name, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, f"{name} has no code cells"
    counts = [c.get("execution_count") for c in code]
    assert counts == list(range(1, len(code) + 1)), f"{name}: not executed top to bottom ({counts})"
    outputs = [o for c in code for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"], f"{name} was saved with an error output"
    assert any("image/png" in o.get("data", {}) for o in outputs), f"{name} has no embedded figure"
    assert (NOTEBOOK_DIR / name).stat().st_size < 2_000_000, f"{name} is too large for the repository"


def test_readmes_list_the_notebooks():
    listed = (NOTEBOOK_DIR / "README.md").read_text()
    section = (ROOT / "README.md").read_text()
    on_disk = sorted(p.name for p in NOTEBOOK_DIR.glob("*.ipynb"))
    assert on_disk == sorted(NOTEBOOKS), f"notebooks on disk {on_disk} differ from the tested ones {NOTEBOOKS}"
    for name in NOTEBOOKS:
        assert name in listed, f"notebooks/README.md does not list {name}"
        assert f"notebooks/{name}" in section, f"README.md does not link {name}"


def _write(names: list[str]) -> None:
    """Execute notebooks in place (kernel in ``notebooks/``) and save them with their outputs."""
    import nbformat

    for name in names or NOTEBOOKS:
        path = NOTEBOOK_DIR / name
        nb, seconds = execute(path, NOTEBOOK_DIR)
        nb.metadata.pop("widgets", None)
        nbformat.write(nb, path)
        print(f"{name}: {seconds:.1f} s, {path.stat().st_size / 1e3:.0f} kB")


if __name__ == "__main__":
    args = sys.argv[1:]
    if not args or args[0] != "--write":
        raise SystemExit("usage: python -m tests.test_notebooks --write [NAME ...]")
    _write(args[1:])
