"""examples/estimate_vs_truth.ipynb runs top to bottom with a real kernel (nbclient)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOK = ROOT / "examples" / "estimate_vs_truth.ipynb"


def test_example_notebook_runs_and_its_replays_are_html(tmp_path):
    nbformat = pytest.importorskip("nbformat", reason="pip install -e '.[test]' (nbformat)")
    nbclient = pytest.importorskip("nbclient", reason="pip install -e '.[test]' (nbclient)")
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(notebook, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError with the cell and its traceback
    cells = [c for c in notebook.cells if c.cell_type == "code"]
    errors = [o for c in cells for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
    replays = [c for c in cells if c.source.startswith("ap.show(")]
    assert len(replays) == 4
    for cell in replays:
        html = next(o["data"]["text/html"] for o in cell.outputs if "data" in o
                    and "text/html" in o["data"])
        assert html.startswith("<iframe srcdoc=") and "replay_cursor" in html
    inertial = next(c for c in replays if "arns_inertial" in c.source)
    inertial_html = next(o["data"]["text/html"] for o in inertial.outputs if "data" in o)
    assert "translucent ghost" in inertial_html  # the legend of a drawn estimate
    table = next(c for c in cells if c.source.startswith("columns = "))
    shown = next(o["data"]["text/plain"] for o in table.outputs if "data" in o)
    for planner in ("rns_oracle", "arns_rls", "arns_vffrls", "arns_inertial"):
        assert planner in shown
