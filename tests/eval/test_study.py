"""The distance study on a tiny grid: cells, the paper's rows beside them, and the page."""

import functools
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mmv.cli import main
from mmv.errors import InputError
from mmv.eval import study as study_module
from mmv.eval.study import (
    PAPER_TABLE3,
    StudyCell,
    distance_study,
    render_distance_study,
    run_cell,
)

STYLESHEET = Path(__file__).resolve().parents[2] / "eval" / "templates" / "style.css"

# Noise-free sessions (exact encoders, no motion error, exact corners): PnP converges to about
# 1e-12 mm (tests/calibration/test_board_pose.py), and the least squares keep that to 1e-9.
EXACT_MM = 1e-9

SVG_NAMESPACE = 'xmlns="http://www.w3.org/2000/svg"'


def test_noise_free_cell_is_exact():
    cell = run_cell(StudyCell(30.0, 600.0, 10.0), [1, 2], ("lm",), 0, corner_noise_px=0.0,
                    encoder_resolution_deg=0.0, motion_error_deg=0.0)
    assert cell.feasible and cell.sessions == 2
    assert np.all(cell.errors("lm").translation_mm < EXACT_MM)


def test_far_board_has_larger_error_than_near():
    near = run_cell(StudyCell(30.0, 600.0, 10.0), range(6), ("lm",), 0)
    far = run_cell(StudyCell(30.0, 1300.0, 10.0), range(6), ("lm",), 0)
    # The paper's Table 3 effect, with a wide margin: about 10x in these sessions.
    assert far.errors("lm").median() > 2 * near.errors("lm").median()


def test_board_that_cannot_stay_in_view_is_marked():
    cell = run_cell(StudyCell(55.0, 400.0, 20.0), [0], ("lm",), 0)
    assert not cell.feasible and "does not stay in view" in cell.reason


def test_tiny_study_on_two_processes_and_its_page():
    seen = []
    result = distance_study(squares_mm=(30.0,), distances_mm=(600.0, 700.0),
                            angles_deg=(10.0,), sessions=2, refine_sessions=1, workers=2,
                            progress=lambda done, total: seen.append((done, total)))
    assert seen[-1] == (2, 2) and result.n_sessions == 4
    assert set(result.methods) <= {"bm", "lm", "refine"} and "lm" in result.methods
    for c in result.cells:
        assert c.feasible and c.errors("lm").attempted == 2
        if "refine" in result.methods:
            assert c.errors("refine").attempted == 1
    page = render_distance_study(result)
    assert "Table 3, the paper's layout" in page
    for row in PAPER_TABLE3:
        assert f"{row[-1]:.4f}" in page
    # The SVG namespace is a name, not a fetch.
    assert not re.search(r"https?:|<link|<script|<img", page.replace(SVG_NAMESPACE, ""))
    figures = re.findall(r"<svg .*?</svg>", page, re.DOTALL)
    assert len(figures) == (3 if "bm" in result.methods else 2)
    for f in figures:
        ET.fromstring(f)
    assert "translation error dp_m (mm)" in figures[0] and "motions of 10 deg" in figures[0]
    # The report's stylesheet, and the grid's own rules after it.
    assert STYLESHEET.read_text().strip() in page and ".grid table" in page


def test_sessions_must_be_positive():
    with pytest.raises(InputError, match="--sessions must be at least 1"):
        distance_study(sessions=0)


def test_cli_study_distance(tmp_path, monkeypatch):
    small = functools.partial(study_module.distance_study, squares_mm=(25.0,),
                              distances_mm=(500.0,), angles_deg=(10.0,), methods=("bm", "lm"))
    monkeypatch.setattr(study_module, "distance_study", small)
    out = tmp_path / "study.html"
    r = CliRunner().invoke(main, ["study", "distance", "-o", str(out), "--sessions", "2",
                                  "--workers", "1"])
    assert r.exit_code == 0, r.output
    assert "<h1>Distance study" in out.read_text() and "2 sessions" in r.output
