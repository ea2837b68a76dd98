"""The notebooks in notebooks/: stored clean, and each runs end to end with a short duration.

Each notebook has a cell tagged ``parameters``; the test inserts a cell after it that
overrides the durations (as papermill does), and executes the notebook in a fresh kernel
from the notebooks folder.
"""

from __future__ import annotations

import glob
import json
import os
import re

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")
pytest.importorskip("meshcat")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FOLDER = os.path.join(ROOT, "notebooks")
NOTEBOOKS = sorted(glob.glob(os.path.join(FOLDER, "*.ipynb")))
#: Short runs: the notebooks' outcomes are checked on the full runs elsewhere.
OVERRIDES = {
    "01_quickstart.ipynb": "DURATION = 0.3",
    "02_paper_reproduction.ipynb": "QUICK = True\nDURATION = 0.3",
    "03_panda_3d.ipynb": "DURATION = 0.3",
    "04_your_own_urdf.ipynb": "DURATION = 0.3",
    "05_rendered_camera.ipynb": "DURATION = 1.0",
}
#: Notebooks that render with MuJoCo offscreen: skipped, with the reason, without OpenGL.
RENDERING = {"05_rendered_camera.ipynb"}
ABSOLUTE_PATH = re.compile(r"""["'\s(](/(home|work|tmp|root|usr|Users)/|[A-Za-z]:\\\\)""")


def _ids(paths):
    return [os.path.basename(p) for p in paths]


def test_every_notebook_is_listed():
    assert set(_ids(NOTEBOOKS)) == set(OVERRIDES)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_notebook_is_stored_clean(path):
    book = nbformat.read(path, as_version=4)
    nbformat.validate(book)
    for cell in book.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None
    text = json.dumps([cell.source for cell in book.cells])
    assert not ABSOLUTE_PATH.search(text), ABSOLUTE_PATH.search(text)
    tagged = [c for c in book.cells if "parameters" in c.metadata.get("tags", [])]
    assert len(tagged) == 1


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_notebook_runs(path):
    if os.path.basename(path) in RENDERING:
        from pbvs_redundant.vision.gl import RenderingError, check_gl

        try:
            check_gl()
        except RenderingError as exc:
            pytest.skip(f"no offscreen OpenGL here: {exc}")
    book = nbformat.read(path, as_version=4)
    index = next(
        i for i, c in enumerate(book.cells) if "parameters" in c.metadata.get("tags", [])
    )
    injected = nbformat.v4.new_code_cell(OVERRIDES[os.path.basename(path)])
    injected.metadata["tags"] = ["injected-parameters"]
    book.cells.insert(index + 1, injected)
    client = nbclient.NotebookClient(
        book,
        timeout=300,
        kernel_name="python3",
        resources={"metadata": {"path": FOLDER}},
    )
    client.execute()
    errors = [
        out
        for cell in book.cells
        if cell.cell_type == "code"
        for out in cell.outputs
        if out.get("output_type") == "error"
    ]
    assert errors == []
