"""notebooks/ab_walkthrough.ipynb runs from a clean checkout (it simulates its recording) and
meets its targets (its last cell asserts them). Executed with nbclient when nbclient, nbformat
and ipykernel are installed, else cell by cell with exec in one namespace."""

from __future__ import annotations

import json
import os
from pathlib import Path

NOTEBOOK = Path(__file__).resolve().parents[2] / "notebooks" / "ab_walkthrough.ipynb"


def _exec_cells(nb: dict, cwd: Path) -> dict:
    ns: dict = {"__name__": "__main__"}
    old = Path.cwd()
    os.chdir(cwd)
    try:
        for k, cell in enumerate(nb["cells"]):
            if cell["cell_type"] != "code":
                continue
            src = "".join(cell["source"])
            exec(compile(src, f"{NOTEBOOK.name} cell {k}", "exec"), ns)  # noqa: S102
    finally:
        os.chdir(old)
    return ns


def test_notebook_is_committed_without_outputs():
    nb = json.loads(NOTEBOOK.read_text())
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            assert cell["outputs"] == [] and cell["execution_count"] is None


def test_notebook_runs_and_meets_its_targets():
    nb = json.loads(NOTEBOOK.read_text())
    try:
        import ipykernel  # noqa: F401
        import nbformat
        from nbclient import NotebookClient
    except ImportError:
        ns = _exec_cells(nb, NOTEBOOK.parent)
        checks = ns["checks"]
    else:
        book = nbformat.reads(NOTEBOOK.read_text(), as_version=4)
        NotebookClient(book, timeout=600, kernel_name="python3",
                       resources={"metadata": {"path": str(NOTEBOOK.parent)}}).execute()
        text = "".join(o.get("text", "") for c in book.cells if c.cell_type == "code"
                       for o in c.get("outputs", []))
        assert "MISSED" not in text
        checks = {"executed": True}
    assert all(checks.values()), checks
