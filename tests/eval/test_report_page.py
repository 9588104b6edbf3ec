"""The report's page from its records: what a dataset or a method says is shown, never run."""

import dataclasses
import re

import pytest

from mmv.eval.report import collect_report
from mmv.eval.report_data import Advice, MethodOutcome
from mmv.eval.report_page import SECTION_TITLES, render_report

HOSTILE = '<script>alert("x")</script>'


@pytest.fixture(scope="module")
def poses_data(poses_session):
    return collect_report(poses_session, methods=["lm", "park"])


def test_names_notes_and_advice_are_escaped(poses_data, tmp_path):
    d = poses_data
    failed = MethodOutcome(f"m{HOSTILE}", None, (), None, None, f"it broke: {HOSTILE}", 0.0)
    page = render_report(dataclasses.replace(
        d, dataset=dataclasses.replace(d.dataset, root=tmp_path / HOSTILE.replace("/", "")),
        outcomes=d.outcomes + (failed,), advice=d.advice + (Advice("warn", HOSTILE, HOSTILE),),
        verdict=("warn", HOSTILE)))
    assert "<script" not in page and "alert(&#34;x&#34;)" in page
    # The failed method's row: its name with the flag, its message across the other columns.
    assert re.search(r'<td class="l">m&lt;script&gt;.*?<span class="failed">failed</span></td>'
                     r'<td class="l" colspan="\d+"><span class="note">it broke: &lt;script&gt;',
                     page)
    assert "<title>mmv report: &lt;script&gt;alert(&#34;x&#34;)&lt;script&gt;</title>" in page


def test_sections_and_the_nav_follow_the_titles(poses_data):
    page = render_report(poses_data)
    assert re.findall(r'<section id="([a-z]+)"><h2>\d\. ', page) == \
        [t.lower() for t in SECTION_TITLES]
    assert re.findall(r'<a href="#([a-z]+)">', page) == [t.lower() for t in SECTION_TITLES]
    # A session of board poses only: no triples to measure, nothing to escape in the prose.
    assert "The dataset has no measure triples" in page and "<code>--measure 1</code>" in page


def test_no_result_no_residuals(poses_data):
    failed = MethodOutcome("lm", None, (), None, None, "no group kept", 0.0)
    page = render_report(dataclasses.replace(poses_data, outcomes=(failed,), chosen=failed,
                                             residuals=()))
    assert "No residuals: the chosen method gave no result." in page
    assert "Hand-eye X = " not in page


def test_groups_used_says_how_many_of_how_many():
    # A lone group once showed as "0", its index, and read as "no groups".
    from mmv.eval.report_page import used_groups

    assert used_groups((0,), 1) == "1 of 1"
    assert used_groups((0, 1, 2), 3) == "3 of 3"
    assert used_groups((0, 2), 3) == "2 of 3: g0, g2"
    assert used_groups((), 4) == "0 of 4"
