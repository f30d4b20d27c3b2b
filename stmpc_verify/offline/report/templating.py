"""The jinja2 environment of the report's templates (``report/templates``): the number format
``fmt``, the ``code`` filter (Markdown-ish backticks to ``<code>`` in HTML) and the falsifier's
texts (:mod:`stmpc_verify.core.evidence_text`)."""

from __future__ import annotations

import functools
import re

import jinja2
import markupsafe

from stmpc_verify.core.evidence_text import excess_text, exercised_text
from stmpc_verify.offline.report.hints import num


def code_html(text: str) -> markupsafe.Markup:
    """HTML of a Markdown-ish line: escaped, with `x` as <code>x</code>."""
    esc = str(markupsafe.escape(text))
    return markupsafe.Markup(re.sub(r"`([^`]+)`", r"<code>\1</code>", esc))


@functools.lru_cache(maxsize=1)
def environment() -> jinja2.Environment:
    """The templates' environment (HTML autoescaped, undefined names an error)."""
    loader = jinja2.PackageLoader("stmpc_verify.offline.report", "templates")
    env = jinja2.Environment(loader=loader,
                             autoescape=jinja2.select_autoescape(["html", "html.j2"],
                                                                default_for_string=False),
                             trim_blocks=True, lstrip_blocks=True,
                             undefined=jinja2.StrictUndefined)
    env.filters["fmt"] = num
    env.filters["code"] = code_html
    env.globals["exercised_text"] = exercised_text
    env.globals["excess_text"] = excess_text
    return env
