"""`make docs` builds the documentation site with no warning (Sphinx -W), and the pages made at
build time hold what they are for: every notebook executed with its figures, a page per FMU from its
variables.toml, the draw_m system with its connections' units, and the API from the docstrings.

The build executes every notebook of analysis/ from that folder (a failing cell fails the build with
the cell and its traceback), so this is also the notebooks' test: each asserts on its own results."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from helpers import ROOT

pytestmark = pytest.mark.slow

NOTEBOOKS = sorted(p for p in (ROOT / "analysis").glob("*.ipynb"))


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    pytest.importorskip("sphinx", reason="pip install '.[docs]' (Sphinx and myst-nb) for the documentation")
    pytest.importorskip("myst_nb", reason="pip install '.[docs]' (Sphinx and myst-nb) for the documentation")
    out = tmp_path_factory.mktemp("docs")
    # the Makefile's command, into a folder of the test's own
    cmd = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", "docs", str(out)]
    result = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=1800)
    assert result.returncode == 0, f"sphinx: exit {result.returncode}\n{result.stderr[-6000:]}"
    # -W makes Sphinx's own warnings errors; the notebooks' kernels log theirs (not the site's) beside them
    warnings = re.findall(r"^\S+: WARNING: .*$", result.stderr, re.M)
    assert not warnings, "\n".join(warnings)
    return out


def test_the_makefile_builds_the_site_with_warnings_as_errors():
    make = (ROOT / "Makefile").read_text()
    assert re.search(r"^docs: .*\n\t\$\(PYTHON\) -m sphinx -W --keep-going -q -b html docs ", make, re.M)


def test_the_notebooks_are_found():
    assert {"drive_design", "cosim_draw_m", "sweep_draw_m"} <= {p.stem for p in NOTEBOOKS}


@pytest.mark.parametrize("notebook", [p.stem for p in NOTEBOOKS])
def test_each_notebook_page_holds_its_figures(site, notebook):
    page = site / "_generated" / "notebooks" / f"{notebook}.html"
    html = page.read_text()
    images = re.findall(r'<img[^>]+src="([^"]+\.png)"', html)
    assert images, f"{page.name} has no figure"
    for src in images:
        assert (page.parent / src).resolve().stat().st_size > 10_000, src  # a real plot, not an empty canvas
    assert "Traceback" not in html


def test_every_fmu_has_a_page_of_its_variables_with_their_units(site):
    models = sorted(p.parent.name for p in (ROOT / "models_src").glob("*/variables.toml"))
    for model in models:
        assert (site / "_generated" / "fmus" / f"{model}.html").exists(), model
    arm = (site / "_generated" / "fmus" / "MRobotArm.html").read_text()
    row = re.search(r"<code[^>]*><span class=\"pre\">tau\[1\]</span></code></p></td>(.*?)</tr>", arm, re.S)
    assert row and ">N.m<" in row.group(1).replace("<p>", ">").replace("</p>", "<"), "MRobotArm's tau[1] in N.m"


def test_the_system_page_names_both_ends_of_each_connection_with_units(site):
    html = (site / "_generated" / "system.html").read_text()
    assert "sup.q_ref[1]" in html and "drive1.q_ref" in html and "rad/s" in html


def test_the_api_page_documents_run_system(site):
    html = (site / "api.html").read_text()
    assert 'id="cosim.api.run_system"' in html
