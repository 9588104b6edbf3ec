"""The pages' templates: every value escaped, the table macro's cells, one stylesheet."""

from pathlib import Path

import jinja2
import numpy as np
import pytest

from mmv.eval.pages import Cell, environment, fmt, render_page

STYLESHEET = Path(__file__).resolve().parents[2] / "eval" / "templates" / "style.css"


def _table(*args, **kwargs) -> str:
    return str(environment().get_template("macros.html.j2").module.table(*args, **kwargs))


def test_plain_values_and_cells_are_escaped():
    html = _table(["<script>h</script>"], [["<script>a</script>"],
                                           [Cell("<b>t</b>", flag="failed", note="<i>n</i>")],
                                           [Cell(code="<c>")]])
    assert "<script>" not in html and "<b>" not in html and "<i>" not in html
    assert "&lt;script&gt;h&lt;/script&gt;" in html and "&lt;script&gt;a&lt;/script&gt;" in html
    assert ('<td class="l">&lt;b&gt;t&lt;/b&gt; <span class="failed">failed</span> '
            '<span class="note">&lt;i&gt;n&lt;/i&gt;</span></td>') in html
    assert '<td class="l"><code>&lt;c&gt;</code></td>' in html


def test_alignment_spans_and_classes():
    html = _table(["a", "b", "c"], [[1, 2.5, "x"], [Cell("wide", colspan=2), "y"]],
                  left_also=(2,), cell_class="mono", table_class="facts")
    assert html.startswith('<table class="facts"><thead><tr><th class="l">a</th><th>b</th>'
                           '<th class="l">c</th></tr></thead><tbody>')
    assert '<tr><td class="l">1</td><td class="mono">2.5</td><td class="l">x</td></tr>' in html
    assert '<tr><td class="l" colspan="2">wide</td>' in html
    assert "<thead>" not in _table(None, [[1]])


def test_a_page_escapes_what_it_is_given():
    env = environment()
    page = env.from_string('{% extends "page.html.j2" %}{% block title %}{{ t }}{% endblock %}'
                           '{% block body %}<p>{{ t }}</p>{% endblock %}').render(
        t="</title><script>x()</script>")
    assert "<script>" not in page and page.count("&lt;script&gt;") == 2


def test_the_one_stylesheet_is_inlined():
    page = environment().from_string('{% extends "page.html.j2" %}').render()
    assert STYLESHEET.read_text().strip() in page and "<link" not in page


def test_a_missing_value_is_an_error_not_a_blank():
    with pytest.raises(jinja2.UndefinedError, match="'d' is undefined"):
        render_page("report.html.j2", titles=("A",))


def test_fmt():
    assert fmt(1.23456) == "1.2346" and fmt(2.0, 1) == "2.0"
    assert fmt(None) == fmt(np.nan) == fmt(np.inf) == "-"
