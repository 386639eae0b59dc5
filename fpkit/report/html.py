"""A self-contained HTML page: inline CSS, figures as embedded PNGs, tables sortable by a
click on a column header (a few lines of inline JavaScript; the page works without it)."""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#222;
background:#fafafa;line-height:1.45}
main{max-width:1150px;margin:0 auto;padding:1.5em 2em 4em;background:#fff}
h1{font-size:1.7em;margin:.2em 0 .1em} h2{font-size:1.3em;border-bottom:2px solid #ddd;
padding-bottom:.2em;margin-top:2em} h3{font-size:1.05em;margin:1.4em 0 .4em}
.meta{color:#666;font-size:.9em}
nav{font-size:.9em;margin:1em 0;padding:.6em .8em;background:#f2f4f7;border-radius:6px}
nav a{margin-right:1em;color:#1f5fa8;text-decoration:none;white-space:nowrap}
.cards{display:flex;flex-wrap:wrap;gap:.8em;margin:1em 0}
.card{flex:1 1 150px;background:#f2f4f7;border-radius:8px;padding:.7em .9em}
.card .v{font-size:1.45em;font-weight:600} .card .k{color:#555;font-size:.85em}
figure{margin:1.2em 0;text-align:center} figure img{max-width:100%;height:auto;
border:1px solid #eee} figcaption{color:#555;font-size:.9em;margin-top:.3em}
table{border-collapse:collapse;font-size:.88em;margin:.6em 0 1.2em;
font-variant-numeric:tabular-nums}
th,td{border:1px solid #ddd;padding:.3em .6em;text-align:right;white-space:nowrap}
th{background:#eef1f5;position:sticky;top:0} td:first-child,th:first-child{text-align:left}
table.sortable th{cursor:pointer} table.sortable th:after{content:" \\2195";color:#aaa}
tr:nth-child(even) td{background:#fafbfc}
.scroll{max-height:28em;overflow:auto;display:inline-block;max-width:100%}
p.note{color:#555;font-size:.9em}
p.file{font-size:.82em;margin:-.9em 0 1.2em} p.file a{color:#1f5fa8}
"""

SORT_JS = """
document.querySelectorAll('table.sortable').forEach(function(t){
  t.querySelectorAll('thead th').forEach(function(th,i){
    th.addEventListener('click',function(){
      var body=t.tBodies[0],rows=Array.prototype.slice.call(body.rows);
      var asc=th.getAttribute('data-dir')!=='asc';th.setAttribute('data-dir',asc?'asc':'desc');
      function key(r){var s=r.cells[i].textContent.replace(/[,%]/g,'').trim();
        var n=parseFloat(s);return isNaN(n)?s.toLowerCase():n;}
      rows.sort(function(a,b){var x=key(a),y=key(b);
        if(typeof x!==typeof y){x=String(x);y=String(y);}
        return (x<y?-1:x>y?1:0)*(asc?1:-1);});
      rows.forEach(function(r){body.appendChild(r);});
    });
  });
});
"""


def esc(text) -> str:
    return html.escape(str(text), quote=True)


def table_html(df: pd.DataFrame, *, sortable: bool = False, index: bool = True,
               float_format: str = "{:,.2f}", scroll: bool = False) -> str:
    """A DataFrame as an HTML table (numbers right-aligned, floats formatted)."""
    def fmt(v):
        if isinstance(v, bool):
            return "yes" if v else "no"
        if isinstance(v, float):
            return "-" if pd.isna(v) else float_format.format(v)
        if isinstance(v, int):
            return f"{v:,}"
        return "" if v is None else str(v)

    d = df if index else df.reset_index(drop=True)
    cols = ([str(d.index.name or "")] if index else []) + [
        " ".join(map(str, c)) if isinstance(c, tuple) else str(c) for c in d.columns]
    head = "".join(f"<th>{esc(c)}</th>" for c in cols)
    rows = []
    for idx, r in zip(d.index, d.itertuples(index=False)):
        cells = ([f"<td>{esc(idx)}</td>"] if index else []) + [
            f"<td>{esc(fmt(v.item() if hasattr(v, 'item') else v))}</td>" for v in r]
        rows.append("<tr>" + "".join(cells) + "</tr>")
    cls = ' class="sortable"' if sortable else ""
    out = f"<table{cls}><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"
    return f'<div class="scroll">{out}</div>' if scroll else out


@dataclass
class Page:
    """An HTML report assembled section by section."""

    title: str
    meta: str = ""
    parts: list = field(default_factory=list)
    toc: list = field(default_factory=list)

    def section(self, title: str, anchor: str) -> None:
        self.toc.append((anchor, title))
        self.parts.append(f'<h2 id="{esc(anchor)}">{esc(title)}</h2>')

    def heading(self, text: str) -> None:
        self.parts.append(f"<h3>{esc(text)}</h3>")

    def text(self, text: str, cls: str = "") -> None:
        c = f' class="{cls}"' if cls else ""
        self.parts.append(f"<p{c}>{esc(text)}</p>")

    def cards(self, items: list[tuple[str, str]]) -> None:
        self.parts.append('<div class="cards">' + "".join(
            f'<div class="card"><div class="v">{esc(v)}</div><div class="k">{esc(k)}</div>'
            "</div>" for k, v in items) + "</div>")

    def table(self, df: pd.DataFrame, **kw) -> None:
        self.parts.append(table_html(df, **kw))

    def raw(self, html: str) -> None:
        """An HTML fragment built elsewhere (its own escaping done)."""
        self.parts.append(html)

    def file_link(self, href: str, label: str) -> None:
        """A link to a file beside the page (a table's CSV)."""
        self.parts.append(f'<p class="file"><a href="{esc(href)}">{esc(label)}</a></p>')

    def figure(self, png: Path, caption: str, alt: str) -> None:
        data = base64.b64encode(Path(png).read_bytes()).decode("ascii")
        self.parts.append(f'<figure><img src="data:image/png;base64,{data}" alt="{esc(alt)}" '
                          f'data-file="{esc(Path(png).name)}"><figcaption>{esc(caption)}'
                          "</figcaption></figure>")

    def render(self) -> str:
        nav = " ".join(f'<a href="#{esc(a)}">{esc(t)}</a>' for a, t in self.toc)
        return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
                f"<title>{esc(self.title)}</title><style>{CSS}</style></head><body><main>"
                f"<h1>{esc(self.title)}</h1><div class=\"meta\">{esc(self.meta)}</div>"
                f"<nav>{nav}</nav>" + "\n".join(self.parts)
                + f"</main><script>{SORT_JS}</script></body></html>\n")
