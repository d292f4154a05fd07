"""The notebooks run from a clean checkout (each simulates its own recording) and meet their
targets (their last cell asserts them): notebooks/ab_walkthrough.ipynb (the mirror stage, A/B)
and notebooks/diagnosis_walkthrough.ipynb (sim-vs-real diagnosis on concealed effects).
Executed with nbclient when nbclient, nbformat and ipykernel are installed, else cell by cell
with exec in one namespace."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
NAMES = ["ab_walkthrough.ipynb", "diagnosis_walkthrough.ipynb"]


def _exec_cells(nb: dict, cwd: Path, name: str) -> dict:
    ns: dict = {"__name__": "__main__"}
    old = Path.cwd()
    os.chdir(cwd)
    try:
        for k, cell in enumerate(nb["cells"]):
            if cell["cell_type"] != "code":
                continue
            src = "".join(cell["source"])
            exec(compile(src, f"{name} cell {k}", "exec"), ns)  # noqa: S102
    finally:
        os.chdir(old)
    return ns


@pytest.mark.parametrize("name", NAMES)
def test_notebook_is_committed_without_outputs(name):
    nb = json.loads((NOTEBOOKS / name).read_text())
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            assert cell["outputs"] == [] and cell["execution_count"] is None


@pytest.mark.parametrize("name", NAMES)
def test_notebook_runs_and_meets_its_targets(name):
    path = NOTEBOOKS / name
    nb = json.loads(path.read_text())
    try:
        import ipykernel  # noqa: F401
        import nbformat
        from nbclient import NotebookClient
    except ImportError:
        ns = _exec_cells(nb, NOTEBOOKS, name)
        checks = ns["checks"]
    else:
        book = nbformat.reads(path.read_text(), as_version=4)
        NotebookClient(book, timeout=600, kernel_name="python3",
                       resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
        text = "".join(o.get("text", "") for c in book.cells if c.cell_type == "code"
                       for o in c.get("outputs", []))
        assert "MISSED" not in text
        checks = {"executed": True}
    assert all(checks.values()), checks
