"""Render a :class:`~cubex_pin.report.model.Report` as one self-contained HTML page."""

from __future__ import annotations

import base64
import html
import io

from .model import Check, Report, Section

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;color:#1b1b1b;line-height:1.45}
h1{font-size:1.6em}h2{font-size:1.25em;margin-top:2em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;width:100%;margin:.8em 0;font-size:.9em}
th,td{border:1px solid #ddd;padding:.3em .5em;vertical-align:top;text-align:left}
th{background:#f3f3f3}td.num{text-align:right;font-family:ui-monospace,monospace;white-space:nowrap}
.pass{color:#116611;font-weight:600}.fail{color:#b00020;font-weight:700}
.banner{padding:.7em 1em;border-radius:6px;font-weight:600}
.banner.pass{background:#e6f4ea}.banner.fail{background:#fde7e9}
.warn{background:#fff6e0;border-left:4px solid #e0a800;padding:.4em .8em;margin:.3em 0}
figure{margin:1em 0}figcaption{font-size:.9em;color:#444}img{max-width:100%}
code{font-family:ui-monospace,monospace;font-size:.95em}.small{font-size:.85em;color:#555}
tr.changed td{background:#eef5ff}
"""


def _e(text: object) -> str:
    return html.escape(str(text))


def _num(x: float) -> str:
    return f"{x:.3g}"


def _check_rows(checks: list[Check]) -> str:
    rows = []
    for c in checks:
        status = '<span class="pass">pass</span>' if c.passed else '<span class="fail">FAIL</span>'
        rows.append(
            f"<tr><td><code>{_e(c.name)}</code></td><td>{_e(c.description)}</td>"
            f"<td class=num>{c.states}</td><td class=num>{_num(c.max_abs_error)}</td>"
            f"<td class=num>{_num(c.max_rel_error)}</td>"
            f"<td class=num title=\"{_e(c.tolerance_reason)}\">{_num(c.tolerance)}</td>"
            f"<td>{status}</td></tr>")
    return ("<table><tr><th>check</th><th>what</th><th>states</th><th>max abs error</th>"
            "<th>max rel error</th><th>tolerance</th><th></th></tr>" + "".join(rows) + "</table>")


def _anchor(title: str) -> str:
    return "".join(ch if ch.isalnum() else "-" for ch in title.lower()).strip("-")


def _section(section: Section) -> str:
    parts = [f"<h2 id=\"{_anchor(section.title)}\">{_e(section.title)}</h2>"]
    if section.intro:
        parts.append(f"<p>{_e(section.intro)}</p>")
    if section.checks:
        parts.append(_check_rows(section.checks))
    for table in section.tables:
        parts.append(f"<p><b>{_e(table.title)}</b></p><table><tr>"
                     + "".join(f"<th>{_e(h)}</th>" for h in table.header) + "</tr>"
                     + "".join("<tr>" + "".join(f"<td>{_e(c)}</td>" for c in row) + "</tr>"
                               for row in table.rows) + "</table>")
    for fig in section.figures:
        data = base64.b64encode(fig.png).decode("ascii")
        parts.append(f"<figure><img alt=\"{_e(fig.title)}\" src=\"data:image/png;base64,{data}\">"
                     f"<figcaption><b>{_e(fig.title)}.</b> {_e(fig.caption)}</figcaption></figure>")
    return "\n".join(parts)


def render_html(report: Report) -> str:
    """The whole report as an HTML string with inline CSS and base64 PNGs (works offline)."""
    checks = report.checks
    n_pass = sum(c.passed for c in checks)
    verdict = "pass" if report.passed else "fail"
    head = (f"<!DOCTYPE html><html lang=en><head><meta charset=utf-8>"
            f"<title>cubex verify: {n_pass}/{len(checks)} checks pass</title><style>{CSS}</style>"
            "</head><body>")
    parts = [head, "<h1>Cubex model verification</h1>",
             "<p>Cross-checks of the thesis <i>Modeling and Control of a Three-Dimensional "
             "Inverted Pendulum</i> (Palm &amp; Wall, Chalmers 2017) against Pinocchio, state by "
             "state. Each check shows its worst error over the sampled states and the tolerance "
             "(hover for the reason).</p>",
             f"<p class=\"banner {verdict}\">{n_pass} of {len(checks)} checks pass"
             f"{'' if report.passed else ' — see the failing rows'}; {len(report.errata)} errata "
             f"listed; {len(report.warnings)} warnings.</p>"]
    toc = [("Parameters", "parameters")] + [(s.title, _anchor(s.title)) for s in report.sections]
    toc.append(("Errata", "errata"))
    parts.append("<p class=small>Contents: " + " · ".join(
        f"<a href=\"#{a}\">{_e(t)}</a>" for t, a in toc) + "</p>")
    if report.warnings:
        parts.append("<h2>Warnings</h2>" + "".join(f"<div class=warn>{_e(w)}</div>"
                                                   for w in report.warnings))
    rows = []
    for row in report.param_table:
        cls = " class=changed" if row["changed"] else ""
        rows.append(f"<tr{cls}><td><code>{_e(row['name'])}</code></td><td class=num>"
                    f"{_e(row['value'])}</td><td>{_e(row['unit'])}</td><td>{_e(row['description'])}"
                    f"</td><td class=small>{_e(row['source'])}</td></tr>")
    parts.append("<h2 id=parameters>Parameters</h2><p class=small>Highlighted rows differ from the thesis "
                 "defaults.</p><table><tr><th>key</th><th>value</th><th>unit</th><th>meaning</th>"
                 "<th>source</th></tr>" + "".join(rows) + "</table>")
    parts.extend(_section(s) for s in report.sections)
    errata_rows = "".join(
        f"<tr><td>{_e(e.equation)}</td><td>{_e(e.printed)}</td><td>{_e(e.correct)}</td>"
        f"<td>{_e(e.evidence)}</td><td class=small>{_e(e.effect)}</td></tr>" for e in report.errata)
    parts.append("<h2 id=errata>Errata</h2><p>Printed equations that the cross-checks show to be wrong. The "
                 "package implements the correct form and keeps the printed one for comparison "
                 "(<code>form=\"printed\"</code>).</p><table><tr><th>equation</th><th>printed</th>"
                 "<th>correct</th><th>evidence</th><th>effect</th></tr>" + errata_rows + "</table>")
    parts.append("<h2>Versions</h2><p class=small>" + ", ".join(
        f"{_e(k)} {_e(v)}" for k, v in report.versions.items()) + "</p></body></html>")
    return "\n".join(parts)


def figure_png(fig) -> bytes:
    """A matplotlib figure as PNG bytes (closes the figure)."""
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buffer.getvalue()
