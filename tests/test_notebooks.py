"""Every notebook in notebooks/ runs from top to bottom in a plain kernel (inline backend, no
MPLBACKEND) and every cell that draws shows its figure; the committed notebooks carry their
outputs (``python notebooks/refresh.py`` re-executes them)."""

import re
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow     # each notebook runs in a kernel

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
DRAWS = re.compile(r"plt\.subplots|plt\.figure|plotting\.\w+\(|_figure\(|_plot\(")
MAX_BYTES = 1_500_000          # per notebook: outputs kept small


def _drawing_cells(nb) -> list[int]:
    return [i for i, c in enumerate(nb.cells) if c.cell_type == "code" and DRAWS.search(c.source)]


def _shows_image(cell) -> bool:
    return any("image/png" in o.get("data", {}) for o in cell.get("outputs", []))


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs_and_shows_its_figures(path, tmp_path, monkeypatch):
    pytest.importorskip("nbclient")
    # the notebooks write into tempfile.mkdtemp() folders: here, pytest's own temporary folder
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    sys.path.insert(0, str(ROOT / "notebooks"))
    try:
        from refresh import execute
    finally:
        sys.path.pop(0)
    elsewhere = tmp_path / "elsewhere"        # run outside the checkout, as a user would
    elsewhere.mkdir()
    nb = execute(path, timeout=600, cwd=elsewhere)
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    warned = [o["text"] for o in outputs if o.get("name") == "stderr" and "Warning" in o["text"]]
    assert not warned, warned
    # the notebook's scratch folder is gone, and it wrote nothing where it ran
    assert not list(tmp_path.glob("fpkit-nb*")) and not list(elsewhere.iterdir())
    drawing = _drawing_cells(nb)
    assert drawing, "a notebook without a figure?"
    blank = [i for i in drawing if not _shows_image(nb.cells[i])]
    assert not blank, f"cells {blank} draw but show no image in an inline kernel"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebooks_use_the_public_names(path):
    """Notebooks import what the README teaches: ``fpkit`` and its top-level names (and the
    ``fpkit.plotting`` figures), not internal modules."""
    nbformat = pytest.importorskip("nbformat")
    import fpkit
    nb = nbformat.read(path, as_version=4)
    src = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    deep = re.findall(r"^\s*(?:from|import) (fpkit\.[\w.]+)", src, re.M)
    assert set(deep) <= {"fpkit.plotting"}, deep
    for block in re.findall(r"^from fpkit import \(?([^)\n]*(?:\n[^)\n]*)*?)\)?$", src, re.M):
        for name in (n.strip() for n in block.replace("\n", ",").split(",")):
            if name:
                assert hasattr(fpkit, name), name


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_committed_notebook_carries_its_outputs(path):
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(path, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.get("execution_count") for c in code), \
        f"{path.name} is not executed: run python notebooks/refresh.py --notebooks"
    blank = [i for i in _drawing_cells(nb) if not _shows_image(nb.cells[i])]
    assert not blank, f"{path.name}: drawing cells {blank} have no image"
    assert path.stat().st_size < MAX_BYTES


def test_drawing_cells_are_recognised():
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("x = 1"),
                                         nbformat.v4.new_code_cell("fig, ax = plt.subplots()")])
    assert _drawing_cells(nb) == [1]
    assert not _shows_image(nb.cells[1])
    nb.cells[1].outputs = [nbformat.v4.new_output("display_data", {"image/png": "iVBOR"})]
    assert _shows_image(nb.cells[1])
