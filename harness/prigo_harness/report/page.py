"""The HTML page every report shares: its style, its frame and escaping (the run's
report, ``report/html.py``, and the nightly trend's, ``report/trend_page.py``)."""

from __future__ import annotations

import html
from typing import Any, List

#: The page a report folder opens with.
INDEX = "index.html"

_CSS = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 0 auto; max-width: 1180px; padding: 0 16px 48px; color: #1d1d1f; }
h1 { font-size: 22px; margin: 18px 0 4px; } h2 { font-size: 17px; margin-top: 28px; border-bottom: 1px solid #ddd; }
h3 { font-size: 15px; margin: 18px 0 6px; }
nav a { margin-right: 14px; } table { border-collapse: collapse; margin: 8px 0 14px; font-size: 13px; }
th, td { border: 1px solid #d4d4d8; padding: 3px 8px; text-align: left; } th { background: #f4f4f5; }
tr:nth-child(even) td { background: #fafafa; } code, pre { font: 12px ui-monospace, monospace; }
pre { background: #f4f4f5; padding: 8px; overflow: auto; max-height: 420px; }
.won { color: #15803d; font-weight: 600; } .lost { color: #b91c1c; font-weight: 600; } .tied { color: #52525b; }
.error, .warn { color: #b45309; font-weight: 600; } figure { margin: 10px 0 22px; } figcaption { font-size: 12px; color: #52525b; }
video, img.plot { max-width: 100%; border: 1px solid #d4d4d8; } .meta { color: #52525b; }
"""


def page(title: str, body: List[str]) -> str:
    return "\n".join([
        "<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{html.escape(title)}</title>", f"<style>{_CSS}</style>", "</head>", "<body>", *body, "</body>", "</html>", "",
    ])


def escape(x: Any) -> str:
    return html.escape(str(x))
