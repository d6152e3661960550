"""The documentation site builds with no warning (``make -C docs html``: Sphinx, warnings as
errors), with an API page for every module of teleop_drake, the notes and the tutorial."""

import os
import pkgutil
import subprocess
import sys

import pytest

import teleop_drake

pytest.importorskip("sphinx")
pytest.importorskip("myst_nb")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_the_site_builds_without_a_warning_and_documents_every_module(tmp_path):
    out = tmp_path / "html"
    done = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                           os.path.join(ROOT, "docs"), str(out)], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-4000:]
    assert "WARNING" not in done.stderr and "ERROR" not in done.stderr, done.stderr[-4000:]
    for page in ("index", "tutorial", "theory", "errata", "hardware", "numerics"):
        assert (out / f"{page}.html").exists(), page
    modules = [m.name for m in pkgutil.walk_packages(teleop_drake.__path__, "teleop_drake.")
               if not m.name.rsplit(".", 1)[1].startswith("_")]        # private modules are not API
    missing = [m for m in modules if not (out / "api" / "_generated" / f"{m}.html").exists()]
    assert not missing, missing
    page = (out / "api" / "_generated" / "teleop_drake.plots.html").read_text(encoding="utf-8")
    assert "plot_positions" in page and "eqs. (27)" in page     # a docstring, rendered
