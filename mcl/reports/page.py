"""The page builder behind every ``report.html``: one self-contained HTML document.

    page = Page("A/B: the mirror stage on and off", subtitle="recording ...")
    page.section("Metrics", page.table(["", "with", "without"], rows), id="metrics")
    page.section("Map", figure(out / "mirrors_map.png", "the map ..."))
    page.write(out / "report.html")

Everything is inlined: figures as base64 PNG (:func:`figure`) or SVG markup, the style sheet
(:data:`CSS`, responsive: one column on a phone, tables scroll sideways inside their box), the
scripts (:data:`SORT_JS`: click a header of a ``table.sortable`` to sort by it) and data for
scripts (:func:`json_script`). Text is escaped; nothing refers to another file or host.
"""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path

CSS = """
:root{--fg:#1d232a;--muted:#5b6570;--bg:#fff;--card:#f5f7f9;--line:#d9dee3;--acc:#1f6fb2;
--bad:#c0392b;--good:#1e8449}
*{box-sizing:border-box}
html{-webkit-text-size-adjust:100%;text-size-adjust:100%}
body{margin:0;font:15px/1.5 system-ui,-apple-system,"Segoe UI",Roboto,"DejaVu Sans",sans-serif;
color:var(--fg);background:var(--bg)}
header,main,footer{max-width:1200px;margin:0 auto;padding:0 16px}
header{padding-top:16px;border-bottom:1px solid var(--line)}
h1{font-size:1.45rem;margin:.3em 0}
h2{font-size:1.2rem;margin:1.4em 0 .5em;border-bottom:1px solid var(--line);padding-bottom:.2em}
h3{font-size:1.05rem;margin:.2em 0 .4em}
p.sub,.muted{color:var(--muted)}
code{font-size:.88em;background:var(--card);padding:0 .25em;border-radius:3px;
word-break:break-all}
nav.toc{display:flex;flex-wrap:wrap;gap:.3em .9em;margin:.5em 0 .8em;font-size:.92em}
nav.toc a{color:var(--acc);text-decoration:none}
.grid{display:grid;grid-template-columns:repeat(auto-fit,minmax(min(100%,440px),1fr));gap:16px}
figure{margin:0 0 12px;background:var(--card);border:1px solid var(--line);border-radius:6px;
padding:8px}
figure img,figure svg{display:block;width:100%;height:auto}
figcaption{font-size:.88em;color:var(--muted);margin-top:4px}
.tablebox{overflow-x:auto;-webkit-overflow-scrolling:touch;border:1px solid var(--line);
border-radius:6px;margin:0 0 12px}
table{border-collapse:collapse;width:100%;font-size:.9em}
th,td{padding:4px 8px;border-bottom:1px solid var(--line);text-align:left;white-space:nowrap}
td.num,th.num{text-align:right;font-variant-numeric:tabular-nums}
thead th{background:var(--card);position:sticky;top:0}
table.sortable thead th{cursor:pointer;user-select:none}
table.sortable thead th::after{content:" \\2195";color:var(--muted);font-size:.8em}
table.sortable thead th[aria-sort=ascending]::after{content:" \\25B2";color:var(--fg)}
table.sortable thead th[aria-sort=descending]::after{content:" \\25BC";color:var(--fg)}
tr.failed td{color:var(--bad)}
.cards{display:grid;grid-template-columns:repeat(auto-fit,minmax(min(100%,360px),1fr));gap:12px}
.card{background:var(--card);border:1px solid var(--line);border-radius:6px;padding:10px 12px}
.card dl{display:grid;grid-template-columns:max-content 1fr;gap:2px 10px;margin:.4em 0;
font-size:.9em}
.card dt{color:var(--muted)}
.card dd{margin:0;overflow-wrap:anywhere}
.kpi{display:flex;flex-wrap:wrap;gap:8px;margin:8px 0}
.kpi div{background:var(--card);border:1px solid var(--line);border-radius:6px;padding:6px 10px}
.kpi b{display:block;font-size:1.15em}
.note{border-left:3px solid var(--acc);padding:2px 10px;background:var(--card);margin:8px 0}
.scrubber canvas{display:block;width:100%;height:auto;background:#fff;
border:1px solid var(--line);border-radius:4px;touch-action:pan-y}
.scrubber .controls{display:flex;flex-wrap:wrap;align-items:center;gap:8px;margin:8px 0}
.scrubber input[type=range]{flex:1 1 220px;min-width:0}
.scrubber button{font:inherit;padding:2px 10px}
.legend{display:flex;flex-wrap:wrap;gap:4px 14px;font-size:.85em;color:var(--muted)}
.legend i{display:inline-block;width:10px;height:10px;border-radius:50%;margin-right:4px;
vertical-align:middle}
footer{color:var(--muted);font-size:.85em;padding-bottom:24px;margin-top:24px;
border-top:1px solid var(--line)}
@media (max-width:600px){body{font-size:14px}header,main,footer{padding:0 10px}
h1{font-size:1.2rem}th,td{padding:3px 6px}}
"""

SORT_JS = """
(function(){
  function key(td){
    var v = td.getAttribute('data-v'); if (v === null) v = td.textContent.trim();
    if (v === '' || v === '-') return null;
    var n = Number(v); return isFinite(n) ? n : v.toLowerCase();
  }
  function sortBy(table, col, th){
    var asc = th.getAttribute('aria-sort') !== 'ascending';
    table.querySelectorAll('thead th').forEach(function(h){h.removeAttribute('aria-sort');});
    th.setAttribute('aria-sort', asc ? 'ascending' : 'descending');
    var body = table.tBodies[0], rows = Array.prototype.slice.call(body.rows);
    rows.sort(function(a, b){
      var x = key(a.cells[col]), y = key(b.cells[col]);
      if (x === null && y === null) return 0;
      if (x === null) return 1;          // empty cells last, either way
      if (y === null) return -1;
      var c = (typeof x === typeof y) ? (x < y ? -1 : x > y ? 1 : 0)
                                      : (typeof x === 'number' ? -1 : 1);
      return asc ? c : -c;
    });
    rows.forEach(function(r){body.appendChild(r);});
  }
  document.querySelectorAll('table.sortable').forEach(function(table){
    table.querySelectorAll('thead th').forEach(function(th, col){
      th.setAttribute('tabindex', '0');
      th.addEventListener('click', function(){sortBy(table, col, th);});
      th.addEventListener('keydown', function(e){
        if (e.key === 'Enter' || e.key === ' ') {e.preventDefault(); sortBy(table, col, th);}
      });
    });
  });
})();
"""


def esc(v) -> str:
    """Text for HTML (attribute-safe)."""
    return html.escape("" if v is None else str(v), quote=True)


def fmt(v, spec: str = ".4g") -> str:
    """A number for a table cell: ``-`` for None / NaN, else ``format(v, spec)``."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        if isinstance(v, float) and not math.isfinite(v):
            return "-"
        try:
            return format(v, spec)
        except (TypeError, ValueError):
            return str(v)
    return str(v)


def png_data_uri(data: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def figure(path, caption: str = "", alt: str | None = None, fig_id: str | None = None) -> str:
    """A PNG file inlined as a base64 <img> in a <figure>; '' when the file is missing."""
    p = Path(path)
    if not p.is_file():
        return ""
    ident = f' id="{esc(fig_id)}"' if fig_id else ""
    cap = f"<figcaption>{esc(caption)}</figcaption>" if caption else ""
    return (f'<figure{ident}><img alt="{esc(alt or caption or p.stem)}" loading="lazy" '
            f'src="{png_data_uri(p.read_bytes())}">{cap}</figure>')


def svg_figure(svg: str, caption: str = "", fig_id: str | None = None) -> str:
    """Inline SVG markup (made by this package, trusted) in a <figure>."""
    ident = f' id="{esc(fig_id)}"' if fig_id else ""
    cap = f"<figcaption>{esc(caption)}</figcaption>" if caption else ""
    return f"<figure{ident}>{svg}{cap}</figure>"


def json_script(obj, script_id: str) -> str:
    """Data for a script: ``<script type="application/json" id=...>`` (``</`` escaped), read
    with ``JSON.parse(document.getElementById(id).textContent)``. NaN / inf become null."""
    text = json.dumps(_finite(obj), separators=(",", ":"), allow_nan=False)
    text = text.replace("</", "<\\/").replace("<!--", "<\\!--")
    return f'<script type="application/json" id="{esc(script_id)}">{text}</script>'


def _finite(v):
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): _finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x) for x in v]
    if hasattr(v, "tolist"):  # numpy scalars and arrays
        return _finite(v.tolist())
    return v


def table(headers: list[str], rows: list[list], sortable: bool = False,
          table_id: str | None = None, numeric: set[int] | None = None,
          row_classes: list[str] | None = None) -> str:
    """An HTML table in a sideways-scrolling box. A cell is a value (escaped; numbers are
    right-aligned) or a ``(text, sort_value)`` pair; ``sortable``: the headers sort the rows
    (:data:`SORT_JS`), by the sort value where one is given, numbers numerically, empty cells
    last."""
    numeric = set(numeric or ())
    cls = ' class="sortable"' if sortable else ""
    ident = f' id="{esc(table_id)}"' if table_id else ""
    head = "".join(f'<th scope="col"{" class=num" if k in numeric else ""}>{esc(h)}</th>'
                   for k, h in enumerate(headers))
    body = []
    for i, row in enumerate(rows):
        rc = row_classes[i] if row_classes and row_classes[i] else ""
        cells = []
        for k, c in enumerate(row):
            text, sv = c if isinstance(c, tuple) else (c, None)
            is_num = k in numeric or (isinstance(text, (int, float))
                                      and not isinstance(text, bool))
            shown = fmt(text) if isinstance(text, (int, float)) else esc(text)
            attrs = ' class="num"' if is_num else ""
            if sv is not None:
                attrs += f' data-v="{esc(sv)}"'
            elif sortable and isinstance(text, (int, float)) and not isinstance(text, bool):
                attrs += f' data-v="{esc(repr(float(text)) if math.isfinite(text) else "")}"'
            cells.append(f"<td{attrs}>{shown}</td>")
        cls_attr = f' class="{esc(rc)}"' if rc else ""
        body.append(f"<tr{cls_attr}>" + "".join(cells) + "</tr>")
    return (f'<div class="tablebox"><table{cls}{ident}><thead><tr>{head}</tr></thead>'
            f'<tbody>{"".join(body)}</tbody></table></div>')


def kpis(items: list[tuple[str, str]]) -> str:
    """A row of headline figures: (label, value text)."""
    return '<div class="kpi">' + "".join(f"<div><span class=muted>{esc(k)}</span>"
                                         f"<b>{esc(v)}</b></div>" for k, v in items) + "</div>"


def note(text: str) -> str:
    return f'<p class="note">{esc(text)}</p>'


class Page:
    """An HTML page of sections, written as one self-contained file. ``subtitle`` and the
    section parts are HTML (build them with the helpers here, or escape values with
    :func:`esc`); titles and headings are text."""

    def __init__(self, title: str, subtitle: str = "", kind: str = "report"):
        self.title = title
        self.subtitle = subtitle
        self.kind = kind
        self.sections: list[tuple[str, str, str]] = []  # (id, heading, html)
        self.scripts: list[str] = []
        self.data: list[str] = []
        self.footer = ""

    # the helpers, reachable from a page too
    table = staticmethod(table)
    figure = staticmethod(figure)
    kpis = staticmethod(kpis)
    note = staticmethod(note)

    def section(self, heading: str, *parts: str, id: str | None = None) -> None:
        ident = id or "s" + str(len(self.sections) + 1)
        self.sections.append((ident, heading, "".join(p for p in parts if p)))

    def script(self, js: str) -> None:
        """Inline JavaScript run after the page's content (no ``</script>`` inside)."""
        if "</script" in js.lower():
            raise ValueError("an inline script may not contain '</script'")
        self.scripts.append(js)

    def embed(self, obj, script_id: str) -> None:
        self.data.append(json_script(obj, script_id))

    def html(self) -> str:
        toc = "".join(f'<a href="#{esc(i)}">{esc(h)}</a>' for i, h, _ in self.sections)
        body = "".join(f'<section id="{esc(i)}"><h2>{esc(h)}</h2>{b}</section>'
                       for i, h, b in self.sections)
        scripts = [SORT_JS] + self.scripts
        sub = f'<p class="sub">{self.subtitle}</p>' if self.subtitle else ""
        return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                "<meta name=\"viewport\" content=\"width=device-width,initial-scale=1\">"
                "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; "
                "img-src data:; style-src 'unsafe-inline'; script-src 'unsafe-inline'\">"
                f"<title>{esc(self.title)}</title><style>{CSS}</style></head>"
                f"<body data-report=\"{esc(self.kind)}\"><header><h1>{esc(self.title)}</h1>"
                f"{sub}<nav class=\"toc\">{toc}</nav></header><main>{body}</main>"
                f"<footer>{self.footer or 'Written by mcl; a self-contained page (no network).'}"
                f"</footer>{''.join(self.data)}"
                + "".join(f"<script>{js}</script>" for js in scripts)
                + "</body></html>\n")

    def write(self, path) -> Path:
        p = Path(path)
        p.write_text(self.html(), encoding="utf-8")
        return p
