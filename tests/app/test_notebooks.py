"""Every notebook of the project (analysis/**/*.ipynb) runs headless from its own folder, top to
bottom, without an error; each asserts on its own results, so a wrong result fails here too."""

from __future__ import annotations

import pytest

from helpers import ROOT

pytestmark = pytest.mark.slow

NOTEBOOKS = sorted(p for p in (ROOT / "analysis").rglob("*.ipynb") if ".ipynb_checkpoints" not in p.parts)


def test_the_notebooks_are_found():
    assert {"drive_design", "cosim_draw_m", "sweep_draw_m"} <= {p.stem for p in NOTEBOOKS}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: str(p.relative_to(ROOT / "analysis")))
def test_notebook_executes_headless(path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(path, as_version=4)
    # a failing cell (a failed assert included) raises CellExecutionError with the cell and its traceback
    nbclient.NotebookClient(
        nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    ).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.output_type == "error"]
    assert not errors
