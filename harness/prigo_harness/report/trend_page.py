"""The nightly trend's page: ``<root>/index.html`` from trend.md, trend.png and each
night's report (written by ``tables --trend`` after the trend itself, and by ``report --trend``)."""

from __future__ import annotations

from pathlib import Path

from ..errors import RecordsError
from ..run.records import MANIFEST
from .markdown import to_html
from .page import INDEX, escape, page
from .video_index import REPORT_DIR


def write_trend_page(root: Path) -> Path:
    """Writes ``<root>/index.html`` of a nightly trend folder: trend.md's tables, trend.png
    and a link to each night's report."""
    trend = root / "trend.md"
    if not trend.exists():
        raise RecordsError(f"{root} has no trend.md (python -m prigo_harness tables --trend {root})")
    body = [to_html(trend.read_text())]
    if (root / "trend.png").exists():
        body.append('<figure><img class="plot" src="trend.png" alt="Nightly trend, 95% intervals"></figure>')
    nights = sorted(d for d in root.iterdir() if (d / MANIFEST).exists())
    if nights:
        body += ["<h2>Nights</h2>", "<ul>"]
        for d in nights:
            night_page = d / REPORT_DIR / INDEX
            link = f'<a href="{escape(d.name)}/{REPORT_DIR}/{INDEX}">{escape(d.name)}</a>' if night_page.exists() else f"{escape(d.name)} (no report)"
            body.append(f"<li>{link}</li>")
        body.append("</ul>")
    path = root / INDEX
    path.write_text(page(f"prigo-harness nightly trend {root.resolve().name}", body))
    return path
