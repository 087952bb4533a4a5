"""The example notebook (docs/notebooks/quickstart.ipynb), executed in a kernel
as a reader would run it: every cell runs, the summary, the frame, the video
and the figures are shown, and the notebook's inline backend stays in force."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "docs" / "notebooks" / "quickstart.ipynb"


@pytest.mark.subprocess  # the kernel is a process of its own
def test_the_example_notebook_runs_and_shows_its_outputs():
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(ROOT)}}).execute()
    outputs = [cell.get("outputs", []) for cell in nb.cells if cell.cell_type == "code"]
    kinds = [{k for o in out for k in o.get("data", {})} for out in outputs]
    assert not any(o.get("output_type") == "error" for out in outputs for o in out)
    summary, text, frame, video, figure, pyplot = kinds[0], outputs[1], kinds[2], kinds[3], \
        kinds[4], kinds[5]
    assert "text/html" in video
    assert "text/html" in summary  # RunResult._repr_html_: the table and the last frame
    html = next(o["data"]["text/html"] for o in outputs[0] if "text/html" in o.get("data", {}))
    assert "<table>" in html and "data:image/png;base64," in html
    assert text[0]["text"].startswith("RunResult('stability', (e) proposed 1 + 2, 100 robots")
    assert "image/png" in frame  # RunResult.show
    vid = next(o["data"]["text/html"] for o in outputs[3] if "text/html" in o.get("data", {}))
    assert vid.startswith("<video") and "data:video/mp4;base64," in vid
    assert "image/png" in figure  # a colswarm Figure, shown inline
    assert "image/png" in pyplot  # and pyplot still draws inline after it
