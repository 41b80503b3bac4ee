"""One self-contained HTML report: the tables and figures of an analysis (images embedded base64).

:func:`render` takes sections of (title, text, tables, figures) and returns
the HTML text; nothing outside the file is referenced, so it can be mailed or
archived as it is.
"""
from __future__ import annotations

import base64
import html
import math


def fmt(v, digits: int = 3) -> str:
    """A table cell: numbers to ``digits`` significant digits, NaN/None empty, booleans yes/no."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return ""
        if math.isinf(v):
            return "∞" if v > 0 else "−∞"
        return f"{v:.{digits}g}" if abs(v) < 1e5 else f"{v:.3e}"
    if isinstance(v, (list, tuple)):
        return ", ".join(fmt(x, digits) for x in v)
    return str(v)


def table(rows, columns=None, headers=None) -> str:
    rows = list(rows)
    if not rows:
        return "<p><em>(none)</em></p>"
    if columns is None:
        columns = list(rows[0])
    headers = headers or columns
    out = ["<table><thead><tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in headers) + "</tr></thead><tbody>"]
    for r in rows:
        out.append("<tr>" + "".join(f"<td>{html.escape(fmt(r.get(c)))}</td>" for c in columns) + "</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def image(png: bytes, alt: str) -> str:
    b64 = base64.b64encode(png).decode("ascii")
    return f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{b64}"><figcaption>{html.escape(alt)}</figcaption></figure>'


_CSS = """
body{font-family:system-ui,sans-serif;margin:2em;max-width:1400px;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em;font-size:0.82em}
th,td{border:1px solid #ccc;padding:2px 6px;text-align:right}
th{background:#f0f0f0}
td:first-child,th:first-child{text-align:left}
figure{margin:1em 0} img{max-width:100%} figcaption{font-size:0.85em;color:#555}
pre{background:#f6f6f6;padding:0.6em;font-size:0.8em;white-space:pre-wrap}
h2{border-bottom:1px solid #ddd;padding-bottom:0.2em;margin-top:1.6em}
"""


def render(title: str, sections) -> str:
    """``sections``: iterable of (heading, list of HTML fragments)."""
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
             f"<style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>"]
    for heading, fragments in sections:
        parts.append(f"<h2>{html.escape(heading)}</h2>")
        parts.extend(fragments)
    parts.append("</body></html>")
    return "\n".join(parts)


def para(text: str) -> str:
    return f"<p>{html.escape(text)}</p>"


def pre(text: str) -> str:
    return f"<pre>{html.escape(text)}</pre>"


__all__ = ["fmt", "table", "image", "render", "para", "pre"]
