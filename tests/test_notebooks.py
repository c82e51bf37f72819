"""The notebooks run end to end (on short sequences), as a user would run them."""

from __future__ import annotations

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


@pytest.mark.parametrize("name, frames", [("tracking_walkthrough.ipynb", 30),
                                          ("energy_analysis.ipynb", 80)])
def test_notebook_executes(name, frames, tmp_path, monkeypatch):
    monkeypatch.setenv("MONOTRACK_NB_FRAMES", str(frames))
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = NotebookClient(nb, timeout=300, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code"
                   for o in c.get("outputs", []) if o.get("output_type") == "stream")
    if name == "energy_analysis.ipynb":
        assert "internal power" in text and "RMSE (deg)" in text
        assert "internal work (J): both legs truth | near leg truth | near leg tracked" in text
    else:
        assert "frames:" in text and "registered on" in text
