"""The static HTML report of a run folder (``report/index.html``) and of the nightly
trend folder (``index.html``), and ``python -m prigo_harness report RUN``.

A run's page shows the tables exactly as the Rust core wrote them (``tables/tables.md``,
by :func:`prigo_harness.run.tables.write_tables`: Table 1, the chains' Table 3, the
taxonomy ablation, primitive histograms, confusion, overhead), the plots, per cell the
paired outcomes (won / lost / tied pairs, each linked to its video when one was
rendered, :mod:`.paired`), the videos (``report/videos.json``, :mod:`.replay`), and the
manifest's config, runtime, protocol and versions. Everything is one file plus the
images and videos it names by relative path: no server, no external URL, no script.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, Dict, List, Optional

from ..cli import command_parser
from ..errors import PriGoError, RecordsError
from ..run.records import MANIFEST, RECORDS, read_records
from .markdown import to_html
from .paired import Cell, outcome, paired_cells
from .page import INDEX, escape, page
from .trend_page import write_trend_page
from .video_index import REPORT_DIR, read_index

PLOTS = (("success.png", "Success rate per suite, policy and arm, 95% Wilson intervals"),
         ("timeline.png", "Primitive timelines: executed hard labels against PANet's argmax"))

def _outcome_text(r: Dict[str, Any]) -> str:
    v = outcome(r)
    if v is None:
        return f'<span class="error">error: {escape(r["error"].get("type", "?"))}</span>'
    return f"{int(v)} subtasks" if "completed" in r else ("success" if v else "failure")


def _video_anchor(video: str) -> str:
    return "v-" + Path(video).stem.replace("+", "_")


def _cells_section(cells: List[Cell], videos: Dict[str, Dict[str, Any]]) -> List[str]:
    if not cells:
        return ["<p>No paired episodes (the run has no unguided arm beside a guided one).</p>"]
    out = ["<table>", "<thead><tr><th>cell</th><th>pairs</th><th>won</th><th>lost</th><th>tied</th>"
           "<th>with an error</th><th>videos</th></tr></thead>", "<tbody>"]
    for c in cells:
        n_videos = sum(1 for p in c.pairs if tuple(k.slug() for k in p.keys) in videos)
        out.append(f'<tr><td><a href="#c-{escape(c.label.replace(" ", "-"))}">{escape(c.label)}</a></td><td>{len(c.pairs)}</td>'
                   f'<td class="won">{c.won}</td><td class="lost">{c.lost}</td><td class="tied">{c.tied}</td>'
                   f"<td>{c.count('error')}</td><td>{n_videos}</td></tr>")
    out += ["</tbody>", "</table>",
            "<p class=\"meta\">won: the guided episode succeeded and its unguided twin (same init state, seed and noise) "
            "did not (chains: it completed more subtasks); lost: the other way round. These are the discordant pairs "
            "of the tables' McNemar test.</p>"]
    for c in cells:
        out += [f'<details id="c-{escape(c.label.replace(" ", "-"))}"><summary>{escape(c.label)}: '
                f'<span class="won">{c.won} won</span>, <span class="lost">{c.lost} lost</span>, '
                f'<span class="tied">{c.tied} tied</span></summary>',
                "<table>", "<thead><tr><th>task</th><th>init state</th><th>chain</th><th>seed</th><th>nopg</th>"
                f"<th>{escape(c.arm)}/{escape(c.taxonomy)}</th><th>pair</th><th>video</th><th>episode key (replay)</th></tr></thead>", "<tbody>"]
        for p in c.pairs:
            g = p.guided
            slugs = tuple(k.slug() for k in p.keys)
            v = videos.get(slugs)
            link = f'<a href="#{_video_anchor(v["video"])}">watch</a>' if v else ""
            chain = "" if g.get("chain") is None else g["chain"]
            out.append(f"<tr><td>{escape(g['task'])}</td><td>{escape(g['init_state'])}</td><td>{escape(chain)}</td><td>{escape(g['seed'])}</td>"
                       f"<td>{_outcome_text(p.nopg)}</td><td>{_outcome_text(g)}</td>"
                       f'<td class="{p.verdict}">{p.verdict}</td><td>{link}</td><td><code>{escape(slugs[1])}</code></td></tr>')
        out += ["</tbody>", "</table>", "</details>"]
    return out


def _videos_section(entries: List[Dict[str, Any]]) -> List[str]:
    if not entries:
        return ["<p>No videos: run with <code>--video N</code>, or "
                "<code>python -m prigo_harness replay RUN --episode KEY</code>.</p>"]
    out = []
    for e in entries:
        caption = " vs ".join(f"<code>{escape(k)}</code>" for k in e["keys"])
        if e.get("mismatch"):
            caption += (f' <span class="warn">the replay differs from the record in '
                        f'{escape(json.dumps(e["mismatch"]))}: this video is not the recorded episode</span>')
        out += [f'<figure id="{_video_anchor(e["video"])}">',
                f'<video controls muted preload="metadata" width="{e["size"][0]}" src="{escape(e["video"])}"></video>',
                f'<figcaption>{caption}; {e["frames"]} frames at 20 fps; left: unguided, right: guided; strips: '
                "executed primitive per step and the guidance target's argmax; border: green success, red failure "
                "(chains: amber for a partial chain)</figcaption>", "</figure>"]
    return out


def _manifest_section(man: Dict[str, Any]) -> List[str]:
    out = ["<h3>Versions</h3>", "<table><tbody>"]
    out += [f"<tr><th>{escape(k)}</th><td>{escape(v)}</td></tr>" for k, v in sorted(man.get("versions", {}).items())]
    out += ["</tbody></table>"]
    for key, title in (("config", "Config"), ("runtime", "Runtime"), ("machine", "Machine (the CPU the floats came from)"),
                       ("protocol", "Protocol"), ("checkpoints", "Checkpoints")):
        if key in man:
            out += [f"<h3>{title}</h3>", f"<pre>{escape(json.dumps(man[key], indent=2, sort_keys=True))}</pre>"]
    return out


def report_html(run: Path) -> str:
    """The page of the run in ``run`` (its tables must have been written)."""
    man_path = run / MANIFEST
    if not man_path.exists():
        raise RecordsError(f"{run} is not a run folder (no {MANIFEST})")
    man = json.loads(man_path.read_text())
    records = read_records(run / RECORDS)
    tables = run / "tables" / "tables.md"
    entries = [e for e in read_index(run) if (run / REPORT_DIR / e["video"]).exists()]
    videos = {tuple(e["keys"]): e for e in entries}
    errors = sum(1 for r in records if r.get("error"))
    body = [
        f"<h1>Run {escape(run.resolve().name)}</h1>",
        f'<p class="meta">profile <code>{escape(man.get("config", {}).get("profile"))}</code> · config hash '
        f'<code>{escape(man.get("config_hash"))}</code> · created {escape(man.get("created"))} · {len(records)} records, '
        f"{errors} errors · record schema v{escape(man.get('record_schema'))}</p>",
        '<nav><a href="#tables">Tables</a><a href="#plots">Plots</a><a href="#pairs">Paired outcomes</a>'
        '<a href="#videos">Videos</a><a href="#manifest">Manifest</a></nav>',
        '<h2 id="tables">Tables</h2>',
        to_html(tables.read_text()).replace("<h2>", "<h3>").replace("</h2>", "</h3>") if tables.exists()
        else "<p>No tables yet: <code>python -m prigo_harness report RUN</code> writes them.</p>",
        '<h2 id="plots">Plots</h2>',
    ]
    for name, caption in PLOTS:
        if (run / "tables" / name).exists():
            body += [f'<figure><img class="plot" src="../tables/{name}" alt="{escape(caption)}"><figcaption>{escape(caption)}</figcaption></figure>']
    body += ['<h2 id="pairs">Paired outcomes</h2>', *_cells_section(paired_cells(records), videos),
             '<h2 id="videos">Videos</h2>', *_videos_section(entries),
             '<h2 id="manifest">Manifest</h2>', *_manifest_section(man)]
    return page(f"prigo-harness run {run.resolve().name}", body)


def write_report(run: Path) -> Path:
    """Writes ``<run>/report/index.html``; returns its path."""
    path = run / REPORT_DIR / INDEX
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{INDEX}.tmp")
    tmp.write_text(report_html(run))
    tmp.replace(path)
    return path


def main(argv: Optional[List[str]] = None) -> int:
    """`python -m prigo_harness report RUN`: tables, plots and report/index.html from the records;
    `report --trend DIR`: the trend folder's index.html (after ``tables --trend DIR``)."""
    p = command_parser("report", "Rebuild a run folder's HTML report (report/index.html) from its records.")
    p.add_argument("run", nargs="?", help="run folder holding manifest.json and records.jsonl")
    p.add_argument("--trend", metavar="DIR", help="nightly trend folder: write DIR/index.html from trend.md and trend.png")
    a = p.parse_args(argv)
    if (a.run is None) == (a.trend is None):
        p.error("give either a run folder or --trend DIR")
    try:
        if a.trend is not None:
            path = write_trend_page(Path(a.trend))
        else:
            from ..run.tables import write_tables

            run = Path(a.run)
            if not (run / MANIFEST).exists():
                raise RecordsError(f"{run} is not a run folder (no {MANIFEST})")
            write_tables(run)
            path = write_report(run)
    except PriGoError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(path)
    return 0
