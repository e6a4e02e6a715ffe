"""Every tutorial notebook: paired with its .ipynb, stored without outputs, and runs in quick mode."""

from pathlib import Path

import jupytext
import nbformat
import pytest

from bnrl.report import discover_notebooks, execute_notebook

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = discover_notebooks(ROOT / "notebooks")


def test_there_are_notebooks_and_each_is_in_the_readme_map():
    readme = (ROOT / "README.md").read_text()
    assert NOTEBOOKS
    for nb in NOTEBOOKS:
        assert nb.stem in readme, f"{nb.stem} missing from the README's notebook map"


@pytest.mark.parametrize("source", NOTEBOOKS, ids=lambda p: p.stem)
def test_pair_in_sync_and_without_outputs(source: Path):
    ipynb = source.with_suffix(".ipynb")
    assert ipynb.exists(), f"{ipynb.name} missing: run `make notebooks-sync`"
    stored = nbformat.read(ipynb, as_version=4)
    for cell in stored.cells:
        if cell.cell_type == "code":
            assert not cell.outputs, f"{ipynb.name} is stored with outputs; strip them (`make notebooks-sync`)"
            assert cell.execution_count is None
    from_py = jupytext.read(source)
    strip = [(c.cell_type, c.source.strip()) for c in from_py.cells]
    assert strip == [(c.cell_type, c.source.strip()) for c in stored.cells], (
        f"{ipynb.name} differs from {source.name}: run `make notebooks-sync`"
    )


@pytest.mark.parametrize("source", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_in_quick_mode_and_plots(source: Path):
    nb = execute_notebook(source, quick=True, timeout=600)
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    figures = sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert figures >= 3, f"{source.name} drew only {figures} figure(s)"
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert "quick mode: True" in text
