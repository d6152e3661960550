"""docs/tutorial.ipynb runs from top to bottom (nbclient), so it cannot rot."""

import os

import nbclient   # the test extras (pyproject.toml)
import nbformat
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def executed():
    notebook = nbformat.read(os.path.join(ROOT, "docs", "tutorial.ipynb"), as_version=4)
    saved = {k: os.environ.get(k) for k in ("PYTHONPATH", "MPLBACKEND")}
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (ROOT, saved["PYTHONPATH"]) if p)  # the kernel imports this tree
    os.environ["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"              # figures as cell outputs
    try:
        nbclient.NotebookClient(notebook, timeout=300, kernel_name="python3",
                                resources={"metadata": {"path": ROOT}}).execute()
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
    return notebook


def _text(notebook) -> str:
    return "\n".join(out.get("text", "") for cell in notebook.cells if cell.cell_type == "code"
                     for out in cell.get("outputs", []) if out.get("output_type") == "stream")


def test_tutorial_starts_the_remote_arm_at_the_configured_state(executed):
    assert "remote arm starts at q_r = [0.1 0.1]" in _text(executed)


def test_tutorial_plots_a_figure(executed):
    images = [out for cell in executed.cells if cell.cell_type == "code" for out in cell.get("outputs", [])
              if "image/png" in out.get("data", {})]
    assert len(images) == 1


def test_tutorial_certificate_verdict_is_certified(executed):
    assert "frozen certificate [jensen] (uncertain, h = 0.8/0.79, mu = 0.72/0.75): certified" in _text(executed)


def test_tutorial_writes_a_replay_page(executed):
    assert "wrote replay.html" in _text(executed)
