"""The Markdown the harness writes (the core's ``tables.md``, ``trend.md``) as HTML.

Only the subset those files use: ``#`` headings, pipe tables (a header row, a ``|---|``
rule, rows), paragraphs, and inline ``code`` and ``**bold**``. Everything is escaped;
nothing is fetched. The tables' numbers are the files' own text, so the report shows
exactly the statistics the Rust core computed.

Example:
    >>> print(to_html("## Success\\n\\n| policy | rate |\\n|---|---|\\n| fp | **50.0** `n=2` |\\n"))
    <h2>Success</h2>
    <table>
    <thead><tr><th>policy</th><th>rate</th></tr></thead>
    <tbody>
    <tr><td>fp</td><td><strong>50.0</strong> <code>n=2</code></td></tr>
    </tbody>
    </table>
"""

from __future__ import annotations

import html
import re
from typing import List

_INLINE = re.compile(r"`([^`]+)`|\*\*([^*]+)\*\*")


def inline(text: str) -> str:
    """Escaped text with ``code`` and **bold** spans."""
    out, pos = [], 0
    for m in _INLINE.finditer(text):
        out.append(html.escape(text[pos: m.start()]))
        out.append(f"<code>{html.escape(m[1])}</code>" if m[1] is not None else f"<strong>{html.escape(m[2])}</strong>")
        pos = m.end()
    out.append(html.escape(text[pos:]))
    return "".join(out)


def _cells(line: str) -> List[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _is_rule(line: str) -> bool:
    return bool(re.fullmatch(r"\|?(\s*:?-+:?\s*\|)+\s*:?-*:?\s*\|?", line.strip()))


def to_html(text: str) -> str:
    lines = text.splitlines()
    out: List[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        if not line.strip():
            i += 1
        elif line.startswith("#"):
            level = min(6, len(line) - len(line.lstrip("#")))
            out.append(f"<h{level}>{inline(line[level:].strip())}</h{level}>")
            i += 1
        elif line.lstrip().startswith("|") and i + 1 < len(lines) and _is_rule(lines[i + 1]):
            head = "".join(f"<th>{inline(c)}</th>" for c in _cells(line))
            out += ["<table>", f"<thead><tr>{head}</tr></thead>", "<tbody>"]
            i += 2
            while i < len(lines) and lines[i].lstrip().startswith("|"):
                out.append("<tr>" + "".join(f"<td>{inline(c)}</td>" for c in _cells(lines[i])) + "</tr>")
                i += 1
            out += ["</tbody>", "</table>"]
        else:
            para = []
            while i < len(lines) and lines[i].strip() and not lines[i].startswith("#") and not lines[i].lstrip().startswith("|"):
                para.append(lines[i].strip())
                i += 1
            out.append(f"<p>{inline(' '.join(para))}</p>")
    return "\n".join(out)
