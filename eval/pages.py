"""The HTML pages of ``mmv.eval``, the report and the distance study: one jinja2 environment
over ``templates/`` with autoescaping, so every value a page shows is escaped unless a template
says otherwise. The pages extend ``page.html.j2``, which inlines the one stylesheet
(``style.css``), and draw their tables with the ``table`` macro of ``macros.html.j2``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import jinja2
import numpy as np


@dataclass(frozen=True)
class Cell:
    """A table cell with more than a value, for the ``table`` macro.

    Attributes
    ----------
    text : object
        Shown first, like a plain cell.
    flag : str
        A word in its own style after the text: "kept", "dropped" or "failed" (the stylesheet
        has a class of each name).
    note : str
        Shown last, in the note style (a failure's message).
    code : str
        Shown as code.
    colspan : int
        Columns the cell spans; a spanning cell is left-aligned.
    """

    text: object = ""
    flag: str = ""
    note: str = ""
    code: str = ""
    colspan: int = 1


def fmt(v: float | None, digits: int = 4) -> str:
    """``v`` with ``digits`` decimals, "-" for None, NaN or infinity (also a template filter)."""
    return "-" if v is None or not np.isfinite(v) else f"{v:.{digits}f}"


@cache
def environment() -> jinja2.Environment:
    """The templates' environment: every template is HTML, so autoescaping is always on."""
    env = jinja2.Environment(loader=jinja2.PackageLoader("mmv.eval", "templates"),
                             autoescape=True, undefined=jinja2.StrictUndefined,
                             trim_blocks=True, lstrip_blocks=True)
    env.filters["fmt"] = fmt
    env.tests["cell"] = lambda v: isinstance(v, Cell)
    return env


def render_page(template: str, **context: object) -> str:
    """``templates/<template>`` rendered with ``context``."""
    return environment().get_template(template).render(**context)
