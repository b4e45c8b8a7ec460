"""The campaign report page, system-blind: one self-contained HTML file (inline CSS and JS, images
as data URIs; no server, no network) built from sections the systems fill (niryo/report_page.py,
visuomotor/report_page.py); `drake-grasp report RUN_DIR` writes it.

What is here: the page skeleton and its navigation, HTML tables (from rows or from the Markdown
tables `drake-grasp plot` writes, so the page shows those tables and nothing computed otherwise),
the trials table (sortable by any column, filtered by text and by column values, in plain JS),
the gallery of trial images grouped by kind, image embedding, and opening a results store.
Replays (Meshcat recordings, ~2 MB each) are not inlined: they are files in a folder beside the
page (`replay_folder`), linked by relative paths.
"""

from __future__ import annotations

import base64
import datetime
import html
import json
import os
import platform
import re
import subprocess
import sys
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

from drake_grasp.core.errors import DrakeGraspError
from drake_grasp.core.store import ResultsStore, StoreError

# the page's own colours: Okabe & Ito's colour-blind-safe palette
OK_COLOUR, FAIL_COLOUR, ACCENT = "#009E73", "#D55E00", "#0072B2"


class ReportError(DrakeGraspError):
    """A report that cannot be made as asked (the message names the folder or file)."""


# ---- the results store ---------------------------------------------------------------------------
def open_store(run_dir) -> ResultsStore:
    """The results store of a campaign folder, read-only; ReportError for a missing folder, a folder
    without results.sqlite, or a file that is not a results store."""
    run = Path(run_dir)
    if not run.exists():
        raise ReportError(f"{run}: no such folder (RUN_DIR is a campaign folder holding results.sqlite)")
    if not run.is_dir():
        raise ReportError(f"{run}: is a file, not a campaign folder (RUN_DIR holds results.sqlite)")
    db = run / "results.sqlite"
    if not db.is_file():
        raise ReportError(f"{run}: no results.sqlite there: not a campaign folder")
    try:
        return ResultsStore(db, readonly=True)
    except StoreError as e:
        raise ReportError(str(e)) from None


def store_system(store: ResultsStore) -> str | None:
    """'niryo' or 'visuomotor' by the campaigns the store holds (None: neither, or none)."""
    names = store.campaigns()
    if any(c.startswith("visuomotor/") for c in names):
        return "visuomotor"
    if "niryo" in names:
        return "niryo"
    return None


def created(ts: float | None) -> str:
    return "—" if ts is None else datetime.datetime.fromtimestamp(ts, datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")


def outcomes_to_compare(compare, run_dir, system: str, kind: str, outcomes):
    """outcomes(store) of the --compare folder, which must hold a `system` store ("niryo",
    "visuomotor"; `kind` names such a folder in the error): a report compares runs of one system."""
    store = open_store(compare)
    try:
        if store_system(store) != system:
            raise ReportError(f"--compare {compare}: not a {kind} (this report's {run_dir} is one); "
                              "compare runs of the same system")
        return outcomes(store)
    finally:
        store.close()


def campaign_created(store: ResultsStore) -> dict[str, float]:
    """When each campaign was registered (ResultsStore.created_at)."""
    return store.created_at()


def finished_range(rows) -> tuple[float | None, float | None]:
    """The first and last finished_at of a campaign's `ResultsStore.rows`."""
    times = [r[3] for r in rows]
    return (min(times), max(times)) if times else (None, None)


def generator_provenance() -> dict:
    """What generated this page (not necessarily what ran the campaign: the store's config says
    that): package versions, the git commit of the working tree, the date, the command line."""
    out = {}
    for pkg in ("drake_grasp", "drake", "torch", "numpy", "opencv-python-headless", "matplotlib"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    out["python"] = platform.python_version()
    try:
        root = Path(__file__).resolve().parents[2]
        sha = subprocess.run(["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                             text=True, timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
        if sha:
            out["git commit"] = sha + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    out["generated"] = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    out["command"] = " ".join(["drake-grasp", *sys.argv[1:]]) if Path(sys.argv[0]).name.startswith("drake-grasp") \
        else " ".join(sys.argv)
    return out


def replay_folder(out: Path) -> Path:
    """Where the replays of the page `out` go: a folder beside it (report.html -> report_replays/)."""
    out = Path(out)
    return out.with_name(out.stem + "_replays")


def check_writable(out) -> Path:
    """The page's path: ReportError where it cannot be written (checked before any work)."""
    p = Path(out)
    if p.is_dir():
        raise ReportError(f"--out {p}: is a folder; name the HTML file to write")
    if not p.parent.is_dir():
        raise ReportError(f"--out {p}: the folder {p.parent} does not exist")
    if not os.access(p.parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise ReportError(f"--out {p}: cannot be written (permission denied)")
    return p


# ---- HTML pieces ---------------------------------------------------------------------------------
def esc(v) -> str:
    return html.escape("" if v is None else str(v))


def data_uri(data: bytes, mime: str) -> str:
    return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"


def file_uri(path) -> str:
    p = Path(path)
    mime = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".svg": "image/svg+xml"}[p.suffix.lower()]
    return data_uri(p.read_bytes(), mime)


def image_uri(bgr, max_width: int = 360, quality: int = 82) -> str:
    """A BGR (or grey) image array as a JPEG data URI, scaled down to `max_width` (a gallery
    thumbnail: a few tens of kB, where the PNG would be hundreds)."""
    import cv2
    import numpy as np

    img = np.asarray(bgr)
    if img.shape[1] > max_width:
        h = round(img.shape[0] * max_width / img.shape[1])
        img = cv2.resize(img, (max_width, h), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ReportError("could not encode an image as JPEG")
    return data_uri(buf.tobytes(), "image/jpeg")


def table(headers, rows, cls: str = "", raw_columns=()) -> str:
    """An HTML table; cells are escaped except in the `raw_columns` (indices: HTML already)."""
    head = "".join(f"<th>{esc(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{c if i in raw_columns else esc(c)}</td>" for i, c in enumerate(r)) + "</tr>"
                   for r in rows)
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def flatten(d: dict, prefix: str = "") -> dict:
    """Nested dicts as one level of dotted keys."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict) and v:
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def kv_table(d: dict) -> str:
    """key | value, nested keys dotted; lists and None as JSON."""
    rows = [(k, v if isinstance(v, str) else json.dumps(v)) for k, v in flatten(d).items()]
    return table(["field", "value"], rows, "kv")


_INLINE = re.compile(r"\*\*(.+?)\*\*|`([^`]+)`")


def _inline(text: str) -> str:
    out, pos = [], 0
    for m in _INLINE.finditer(text):
        out.append(esc(text[pos:m.start()]))
        out.append(f"<strong>{esc(m[1])}</strong>" if m[1] is not None else f"<code>{esc(m[2])}</code>")
        pos = m.end()
    return "".join(out) + esc(text[pos:])


def markdown_html(md: str, top: int = 3) -> str:
    """The Markdown that `drake-grasp plot` writes (headings, pipe tables, paragraphs, **bold**,
    `code`) as HTML; a heading of level n becomes <h(top + n - 1)>."""
    out, lines, i = [], md.splitlines(), 0
    while i < len(lines):
        line = lines[i]
        m = re.match(r"^(#+)\s+(.*)$", line)
        if m:
            level = min(6, top + len(m[1]) - 1)
            out.append(f"<h{level}>{_inline(m[2])}</h{level}>")
            i += 1
        elif line.startswith("|"):
            block = []
            while i < len(lines) and lines[i].startswith("|"):
                block.append([c.strip() for c in lines[i].strip().strip("|").split("|")])
                i += 1
            rows = [r for r in block[1:] if not all(re.fullmatch(r":?-+:?", c) for c in r)]
            head = "".join(f"<th>{_inline(c)}</th>" for c in block[0])
            body = "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in rows)
            out.append(f'<table class="md"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>')
        elif line.strip():
            para = []
            while i < len(lines) and lines[i].strip() and not lines[i].startswith(("|", "#")):
                para.append(lines[i])
                i += 1
            out.append(f"<p>{_inline(' '.join(para))}</p>")
        else:
            i += 1
    return "\n".join(out)


def figure(path, caption: str = "", note: str = "") -> str:
    """An embedded figure (the PNG inline) with its caption and a note (e.g. where its SVG is)."""
    p = Path(path)
    extra = f' <span class="muted">{note}</span>' if note else ""
    return (f'<figure><img src="{file_uri(p)}" alt="{esc(caption or p.stem)}">'
            f"<figcaption>{esc(caption or p.stem)}{extra}</figcaption></figure>")


def headline(items) -> str:
    """The figures a reader looks for first: (label, value, note) cards."""
    cards = "".join(f'<div class="card"><div class="label">{esc(label)}</div><div class="value">{esc(value)}</div>'
                    f'<div class="note">{esc(note)}</div></div>' for label, value, note in items)
    return f'<div class="headline">{cards}</div>'


@dataclass
class Column:
    """A trials-table column: `key` in each row; `kind` "num" (sorted as numbers, `digits`
    decimals), "str", or "outcome" (ok / failed, coloured); `facet`: a drop-down filter of its
    values."""

    key: str
    label: str
    kind: str = "str"
    digits: int = 2
    facet: bool = False


def trials_table(columns: list[Column], rows: list[dict], table_id: str = "trials") -> str:
    """The sortable, filterable trials table: the rows as JSON in the page, drawn by the page's JS
    (the first PAGE rows that pass the filter, "show more" for the next); a click on a heading sorts
    by it (again: the other way); the text box keeps rows whose cells contain every word typed; the
    drop-downs keep rows with that value."""
    cols = [c.__dict__ for c in columns]
    data = [[r.get(c.key) for c in columns] for r in rows]
    payload = json.dumps({"columns": cols, "rows": data}, separators=(",", ":")).replace("</", "<\\/")
    facets = "".join(f'<label>{esc(c.label)} <select data-col="{i}" class="facet"><option value="">all</option>'
                     + "".join(f"<option>{esc(v)}</option>" for v in sorted({str(r.get(c.key)) for r in rows}))
                     + "</select></label>" for i, c in enumerate(columns) if c.facet)
    return (f'<div class="trials" id="{esc(table_id)}"><div class="controls">'
            f'<label>filter <input type="search" class="filter" placeholder="words in any column, e.g. cube failed" '
            f'size="36"></label>{facets}<span class="count"></span></div>'
            f'<script type="application/json" class="trials-data">{payload}</script>'
            '<table class="sortable"><thead></thead><tbody></tbody></table>'
            '<button type="button" class="more">show more</button></div>')


@dataclass
class Card:
    """A gallery card: the trial, its image (a data URI; None: no image, `note` says why), a
    caption, links (label, href) and the table filter that finds the trial."""

    key: str
    image: str | None
    caption: str
    links: list = field(default_factory=list)
    note: str = ""
    ok: bool = False


def gallery(groups: dict[str, list[Card]], more: dict[str, list[str]] | None = None) -> str:
    """Cards grouped by kind (a failure reason, "success (sample)"), each group headed by its count;
    `more`: per group, the keys of trials not drawn (listed, each a link to the table filter)."""
    out = []
    for kind, cards in groups.items():
        rest = (more or {}).get(kind, [])
        out.append(f'<section class="group"><h3>{esc(kind)} <span class="n">({len(cards) + len(rest)} trials'
                   f'{f", {len(cards)} drawn" if rest else ""})</span></h3><div class="cards">')
        for c in cards:
            img = (f'<img src="{c.image}" alt="{esc(c.key)}">' if c.image else
                   f'<div class="noimg">{esc(c.note or "no image")}</div>')
            links = " ".join(f'<a href="{esc(href)}">{esc(label)}</a>' for label, href in c.links)
            out.append(f'<div class="gcard {"ok" if c.ok else "fail"}">{img}<div class="cap">'
                       f'<a href="#" class="find" data-find="{esc(c.key)}">{esc(c.key)}</a><br>{esc(c.caption)}'
                       f'{"<br><em>" + esc(c.note) + "</em>" if c.note and c.image else ""}'
                       f'{"<br>" + links if links else ""}</div></div>')
        out.append("</div>")
        if rest:
            items = " ".join(f'<a href="#" class="find" data-find="{esc(k)}">{esc(k)}</a>' for k in rest)
            out.append(f"<details><summary>{len(rest)} more, not drawn (the --gallery limit)</summary>"
                       f'<p class="keys">{items}</p></details>')
        out.append("</section>")
    return "\n".join(out) if out else "<p>No trials to show.</p>"


# ---- the page ------------------------------------------------------------------------------------
CSS = """
:root { --ok: %s; --fail: %s; --accent: %s; --line: #d0d0d0; --bg2: #f5f5f5; }
* { box-sizing: border-box; }
body { font: 14px/1.45 system-ui, -apple-system, "Segoe UI", sans-serif; margin: 0; color: #111; }
header { padding: 14px 24px 8px; border-bottom: 1px solid var(--line); }
header h1 { margin: 0 0 4px; font-size: 22px; }
header .sub { color: #555; }
nav { position: sticky; top: 0; background: #fff; border-bottom: 1px solid var(--line); padding: 6px 24px; z-index: 5; }
nav a { margin-right: 14px; color: var(--accent); text-decoration: none; }
main { padding: 8px 24px 40px; max-width: 1500px; }
h2 { border-bottom: 2px solid var(--accent); padding-bottom: 2px; margin-top: 28px; }
table { border-collapse: collapse; margin: 8px 0 14px; }
th, td { border: 1px solid var(--line); padding: 3px 7px; text-align: left; vertical-align: top; }
thead th { background: var(--bg2); }
table.kv td:first-child { font-family: ui-monospace, monospace; color: #333; }
table.sortable thead th { cursor: pointer; user-select: none; white-space: nowrap; }
table.sortable thead th[aria-sort=ascending]::after { content: " \\25B2"; }
table.sortable thead th[aria-sort=descending]::after { content: " \\25BC"; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
td.ok { color: var(--ok); font-weight: 600; } td.fail { color: var(--fail); font-weight: 600; }
.trials, .wide { overflow-x: auto; }
.controls { display: flex; flex-wrap: wrap; gap: 12px; align-items: center; margin: 6px 0; }
.count { color: #555; }
.headline { display: flex; flex-wrap: wrap; gap: 12px; margin: 12px 0; }
.card { border: 1px solid var(--line); border-left: 4px solid var(--accent); padding: 8px 12px; min-width: 190px; }
.card .label { color: #555; font-size: 12px; } .card .value { font-size: 20px; font-weight: 600; }
.card .note { color: #555; font-size: 12px; }
figure { display: inline-block; margin: 6px 12px 12px 0; max-width: 100%%; }
figure img { max-width: 100%%; border: 1px solid var(--line); }
figcaption { color: #555; font-size: 12px; }
.cards { display: flex; flex-wrap: wrap; gap: 10px; }
.gcard { border: 1px solid var(--line); border-top: 4px solid var(--fail); flex: 0 0 auto; width: min-content; min-width: 260px; padding: 6px; font-size: 12px; }
.gcard.ok { border-top-color: var(--ok); }
.gcard img { display: block; }
.noimg { height: 120px; display: flex; align-items: center; justify-content: center; background: var(--bg2); color: #555; text-align: center; padding: 8px; }
.group h3 .n { color: #555; font-weight: normal; }
.keys a { margin-right: 6px; font-family: ui-monospace, monospace; font-size: 12px; }
.won { color: var(--ok); font-weight: 600; } .lost { color: var(--fail); font-weight: 600; }
code { background: var(--bg2); padding: 0 3px; }
.muted { color: #555; }
""" % (OK_COLOUR, FAIL_COLOUR, ACCENT)

JS = r"""
(function () {
  "use strict";
  var PAGE = 200;
  function text(v) { return v === null || v === undefined ? "" : String(v); }
  function cell(col, v) {
    var td = document.createElement("td");
    if (col.kind === "num") {
      td.className = "num";
      td.textContent = (v === null || v === undefined) ? "" : Number(v).toFixed(col.digits);
    } else if (col.kind === "outcome") {
      td.className = v ? "ok" : "fail";
      td.textContent = v ? "success" : "failed";
    } else {
      td.textContent = text(v);
    }
    return td;
  }
  function shown(col, v) {
    if (col.kind === "outcome") { return v ? "success" : "failed"; }
    if (col.kind === "num") { return (v === null || v === undefined) ? "" : Number(v).toFixed(col.digits); }
    return text(v);
  }
  function setup(root) {
    var data = JSON.parse(root.querySelector("script.trials-data").textContent);
    var cols = data.columns, rows = data.rows;
    var table = root.querySelector("table"), thead = table.tHead, tbody = table.tBodies[0];
    var filter = root.querySelector("input.filter"), facets = root.querySelectorAll("select.facet");
    var count = root.querySelector(".count"), more = root.querySelector("button.more");
    var sortCol = -1, sortDir = 1, limit = PAGE;
    var hay = rows.map(function (r) {
      return r.map(function (v, i) { return shown(cols[i], v); }).join(" ").toLowerCase();
    });
    var tr = document.createElement("tr");
    cols.forEach(function (c, i) {
      var th = document.createElement("th");
      th.textContent = c.label;
      th.setAttribute("data-col", i);
      th.addEventListener("click", function () {
        sortDir = (sortCol === i) ? -sortDir : 1;
        sortCol = i;
        Array.prototype.forEach.call(thead.rows[0].cells, function (h) { h.removeAttribute("aria-sort"); });
        th.setAttribute("aria-sort", sortDir > 0 ? "ascending" : "descending");
        draw();
      });
      tr.appendChild(th);
    });
    thead.appendChild(tr);
    function compare(a, b) {
      var x = rows[a][sortCol], y = rows[b][sortCol];
      if (x === null || x === undefined) { return 1; }
      if (y === null || y === undefined) { return -1; }
      if (cols[sortCol].kind === "num") { return sortDir * (x - y) || a - b; }
      x = shown(cols[sortCol], x); y = shown(cols[sortCol], y);
      return sortDir * (x < y ? -1 : x > y ? 1 : 0) || a - b;
    }
    function draw() {
      var words = filter.value.toLowerCase().split(/\s+/).filter(Boolean);
      var want = [];
      Array.prototype.forEach.call(facets, function (s) {
        if (s.value !== "") { want.push([Number(s.getAttribute("data-col")), s.value]); }
      });
      var keep = [];
      for (var k = 0; k < rows.length; k++) {
        var ok = words.every(function (w) { return hay[k].indexOf(w) >= 0; });
        ok = ok && want.every(function (f) { return text(rows[k][f[0]]) === f[1]; });
        if (ok) { keep.push(k); }
      }
      if (sortCol >= 0) { keep.sort(compare); }
      var frag = document.createDocumentFragment();
      keep.slice(0, limit).forEach(function (k) {
        var row = document.createElement("tr");
        rows[k].forEach(function (v, i) { row.appendChild(cell(cols[i], v)); });
        frag.appendChild(row);
      });
      tbody.textContent = "";
      tbody.appendChild(frag);
      count.textContent = keep.length + " of " + rows.length + " trials" +
        (keep.length > limit ? " (first " + limit + " shown)" : "");
      more.style.display = keep.length > limit ? "" : "none";
    }
    filter.addEventListener("input", function () { limit = PAGE; draw(); });
    Array.prototype.forEach.call(facets, function (s) {
      s.addEventListener("change", function () { limit = PAGE; draw(); });
    });
    more.addEventListener("click", function () { limit += PAGE; draw(); });
    root.findTrial = function (key) {
      filter.value = key;
      Array.prototype.forEach.call(facets, function (s) { s.value = ""; });
      limit = PAGE;
      draw();
      root.scrollIntoView();
    };
    draw();
  }
  document.addEventListener("DOMContentLoaded", function () {
    var tables = document.querySelectorAll("div.trials");
    Array.prototype.forEach.call(tables, setup);
    Array.prototype.forEach.call(document.querySelectorAll("a.find"), function (a) {
      a.addEventListener("click", function (e) {
        e.preventDefault();
        if (tables.length) { tables[0].findTrial(a.getAttribute("data-find")); }
      });
    });
  });
}());
"""


class Page:
    """Sections in order; `render()` is the whole page, `write(path)` writes it."""

    def __init__(self, title: str, subtitle: str = ""):
        self.title, self.subtitle = title, subtitle
        self.top = ""  # what comes before the first section (the headline cards)
        self.sections: list[tuple[str, str, str]] = []

    def add(self, anchor: str, title: str, body: str) -> None:
        self.sections.append((anchor, title, body))

    def render(self) -> str:
        nav = "".join(f'<a href="#{esc(a)}">{esc(t)}</a>' for a, t, _ in self.sections)
        body = "\n".join(f'<section id="{esc(a)}"><h2>{esc(t)}</h2>\n{b}\n</section>' for a, t, b in self.sections)
        return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                '<meta name="viewport" content="width=device-width, initial-scale=1">'
                '<link rel="icon" href="data:,">'
                f"<title>{esc(self.title)}</title><style>{CSS}</style></head><body>"
                f'<header><h1>{esc(self.title)}</h1><div class="sub">{self.subtitle}</div>{self.top}</header>'
                f"<nav>{nav}</nav><main>{body}</main><script>{JS}</script></body></html>\n")

    def write(self, path) -> int:
        text = self.render()
        try:
            Path(path).write_text(text, encoding="utf-8")
        except OSError as e:
            raise ReportError(f"--out {path}: cannot be written ({e.strerror})") from None
        return len(text.encode("utf-8"))


def compare_html(rows: list[dict], first: str, second: str) -> str:
    """Two runs scene by scene: per campaign they share, the trials both ran, each one's successes,
    and the scenes the second won and lost against the first (each list of keys under the row)."""
    if not rows:
        return f"<p>{esc(first)} and {esc(second)} share no campaign.</p>"
    body = []
    for r in rows:
        body.append([esc(r["campaign"]), r["trials"], r["first"], r["second"],
                     f'<span class="won">{r["won"]}</span>', f'<span class="lost">{r["lost"]}</span>',
                     " ".join(f'<a href="#" class="find" data-find="{esc(k)}">{esc(k)}</a>' for k in r["won_keys"][:40])
                     + (" …" if len(r["won_keys"]) > 40 else ""),
                     " ".join(f'<a href="#" class="find" data-find="{esc(k)}">{esc(k)}</a>' for k in r["lost_keys"][:40])
                     + (" …" if len(r["lost_keys"]) > 40 else "")])
    return (f"<p>First (this report): <code>{esc(first)}</code>; second: <code>{esc(second)}</code>. The same seed "
            "gives the same scenes, so a scene the second run got right and this one did not is <em>won</em>, and the "
            "other way <em>lost</em>; error trials are left out.</p>"
            + table(["campaign", "trials in both", "successes (first)", "successes (second)", "won", "lost",
                     "scenes won", "scenes lost"], body, "compare", raw_columns=(0, 4, 5, 6, 7)))


def compare_outcomes(a: dict[str, dict[str, bool]], b: dict[str, dict[str, bool]]) -> list[dict]:
    """Per campaign of both ({campaign: {trial key: success}}, in `a`'s order): the counts of
    `compare_html`."""
    out = []
    for c, x in a.items():
        if c not in b:
            continue
        y = b[c]
        both = sorted(set(x) & set(y))
        won = [k for k in both if y[k] and not x[k]]
        lost = [k for k in both if x[k] and not y[k]]
        out.append({"campaign": c, "trials": len(both), "first": sum(x[k] for k in both),
                    "second": sum(y[k] for k in both), "won": len(won), "lost": len(lost),
                    "won_keys": won, "lost_keys": lost})
    return out
