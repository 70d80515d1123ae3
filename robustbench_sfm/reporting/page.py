"""The leaderboard page: one self-contained static `index.html` (inline CSS
and JS, figures as files beside it, nothing fetched at view time).

Every text that comes from a card is escaped (a plugin can name itself
anything). Columns sort on click, and `index.html#sort=<column>` (add
`-desc`) opens the page sorted, so a sorted view can be linked. Published
figures are shown apart, labelled as reported by the papers, never ranked
with measured rows.
"""
from __future__ import annotations

import html
import time

import numpy as np
import pandas as pd

STYLE = """
body{font-family:system-ui,sans-serif;margin:1.5em 2em;color:#1b1b1b;max-width:1500px}
h1{margin-bottom:0}.sub{color:#555;margin-top:.2em}
table{border-collapse:collapse;margin:.6em 0 1.4em;font-size:13px}
th,td{border:1px solid #ccc;padding:3px 7px;text-align:right}
th{background:#f0f0f4;cursor:pointer;user-select:none;position:sticky;top:0}
th.sorted-asc::after{content:" \\25B2"}th.sorted-desc::after{content:" \\25BC"}
td.name,th.name{text-align:left}tr:nth-child(even) td{background:#fafafa}
.flag{color:#b00;font-weight:bold;cursor:help}.na{color:#999}
.published td{background:#fff8e6 !important;font-style:italic}
.note{color:#555;font-size:13px}details{margin:.4em 0 1em}img{max-width:100%;border:1px solid #ddd;margin:.3em 0}
code{background:#f3f3f3;padding:0 3px}
"""

SCRIPT = """
function sortTable(table, col, desc) {
  const body = table.tBodies[0];
  const rows = Array.from(body.rows);
  const key = r => { const c = r.cells[col]; const v = c.getAttribute('data-v');
    return v === null || v === '' ? null : (isNaN(+v) ? v : +v); };
  rows.sort((a, b) => { const x = key(a), y = key(b);
    if (x === null) return 1; if (y === null) return -1;
    const o = (typeof x === 'number' && typeof y === 'number') ? x - y : String(x).localeCompare(String(y));
    return desc ? -o : o; });
  rows.forEach(r => body.appendChild(r));
  Array.from(table.tHead.rows[0].cells).forEach((th, i) => {
    th.classList.remove('sorted-asc', 'sorted-desc');
    if (i === col) th.classList.add(desc ? 'sorted-desc' : 'sorted-asc'); });
  table.setAttribute('data-sorted', table.tHead.rows[0].cells[col].getAttribute('data-col') + (desc ? '-desc' : ''));
}
document.querySelectorAll('table.sortable').forEach(table => {
  Array.from(table.tHead.rows[0].cells).forEach((th, i) => th.addEventListener('click', () =>
    sortTable(table, i, th.classList.contains('sorted-asc'))));
});
const m = location.hash.match(/sort=([^&]+)/);
if (m) { let col = decodeURIComponent(m[1]), desc = col.endsWith('-desc'); if (desc) col = col.slice(0, -5);
  document.querySelectorAll('table.sortable').forEach(t => {
    const i = Array.from(t.tHead.rows[0].cells).findIndex(th => th.getAttribute('data-col') === col);
    if (i >= 0) sortTable(t, i, desc); }); }
"""


def esc(s) -> str:
    return html.escape(str(s), quote=True)


def _slug(c) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in str(c)).strip("_").lower()


def _cell(v, flag: str = "") -> str:
    if v is None or (isinstance(v, (float, np.floating)) and not np.isfinite(v)):
        return "<td class='na' data-v=''>–</td>"
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return f"<td data-v='{int(v)}'>{int(v)}</td>"
    if isinstance(v, (float, np.floating)):
        mark = f" <span class='flag' title='{esc(flag)}'>&#9873;</span>" if flag else ""
        return f"<td data-v='{float(v):.6g}'>{float(v):.3f}{mark}</td>"
    return f"<td data-v='{esc(v)}'>{esc(v)}</td>"


def table_html(t: pd.DataFrame, flags: dict | None = None, css: str = "sortable") -> str:
    """A sortable table; flags[(row, column)] puts a flag with its tooltip beside the number."""
    flags = flags or {}
    cols = [(" ".join(map(str, c)) if isinstance(c, tuple) else (f"{c:g}" if isinstance(c, float) else str(c)))
            for c in t.columns]
    head = "<th class='name' data-col='model'>model</th>" + "".join(
        f"<th data-col='{esc(_slug(c))}'>{esc(c)}</th>" for c in cols)
    body = []
    for idx, row in t.iterrows():
        cells = "".join(_cell(v, flags.get((idx, c), "")) for c, v in zip(cols, row.values, strict=True))
        body.append(f"<tr><td class='name' data-v='{esc(idx)}'>{esc(idx)}</td>{cells}</tr>")
    return f"<table class='{css}'><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _flags(cards: pd.DataFrame) -> dict:
    """(row, leaderboard column) -> the failed checks of that card."""
    from .report import row_label

    out = {}
    part = cards[cards["flags"].fillna("") != ""].copy()
    if part.empty:
        return out
    part["row"] = row_label(part)
    for _, r in part.iterrows():
        col = f"{r['perturbation']}@{r['level']:g}" if pd.notna(r["level"]) else str(r["perturbation"])
        out[(r["row"], col)] = f"{col}: failed {r['flags']}"
    return out


def _provenance(cards: pd.DataFrame) -> str:
    from .report import row_label

    cards = cards.copy()
    cards["row"] = row_label(cards)
    items = []
    for row, g in cards.groupby("row"):
        created = sorted(g["created"].dropna().astype(str))
        facts = {
            "checkpoint sha256": ", ".join(sorted(set(g["checkpoint_sha256"].dropna().astype(str)))) or "none",
            "weights": ", ".join(sorted(set(g["weights"].dropna().astype(str)))),
            "suites": ", ".join(sorted({f"{s} v{v}" for s, v in zip(g["suite"], g["suite_version"], strict=True) if pd.notna(s)})),
            "protocols": ", ".join(sorted(set(g["protocol_version"].dropna().astype(str)))),
            "rbsfm": ", ".join(sorted(set(g["rbsfm_version"].dropna().astype(str)))),
            "device": ", ".join(sorted(set(g["device"].dropna().astype(str)))),
            "measured": f"{created[0]} – {created[-1]}" if created else "?",
            "cards": str(len(g)),
        }
        rows = "".join(f"<tr><th class='name'>{esc(k)}</th><td class='name'>{esc(v)}</td></tr>" for k, v in facts.items())
        items.append(f"<details><summary>{esc(row)}: provenance</summary><table>{rows}</table></details>")
    return "".join(items)


def published_html(published: dict) -> str:
    rows = pd.DataFrame(published["rows"]).set_index("model")
    cols = [c for c in ("clean", "mu_rmse_natural", "pgd@4", "pgd@16", "mu_rmse_flip_h", "mu_rmse_flip_v",
                        "t_err_09", "t_err_10", "fps_depth", "j_per_frame_depth", "mrr_18") if c in rows]
    t = rows[cols].astype(float)
    return (f"<h2>Reported by the papers, not reproduced here</h2><p class='note'>{esc(published['note'])}. "
            f"Sources: {esc('; '.join(sorted(set(rows['source']))))}.</p>" + table_html(t, css="sortable published"))


def render_page(sections: list[dict], unranked: pd.DataFrame, published: dict, *, results: str, errors: list) -> str:
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>robustbench-sfm leaderboard</title>"
             f"<style>{STYLE}</style></head><body>",
             "<h1>robustbench-sfm leaderboard</h1>",
             f"<p class='sub'>Rendered {esc(time.strftime('%Y-%m-%d %H:%M'))} from the result cards in "
             f"<code>{esc(results)}/</code>. Cells: RMSE (m) unless named; &#9873; marks a card whose attack effect "
             "checks failed (hover for which). Click a column to sort.</p>"]
    if errors:
        parts.append(f"<p class='note'>{len(errors)} unreadable card(s) skipped: "
                     + esc("; ".join(f"{p}: {r}" for p, r in errors[:5])) + "</p>")
    for sec in sections:
        t, cards = sec["tables"], sec["cards"]
        board = t["leaderboard"]
        parts.append(f"<h2 title='dataset key {esc(sec['dataset'])}'>{esc(sec['title'])}</h2>")
        parts.append(f"<p class='note'>Ranked by {esc(board.attrs.get('sort_key', ''))}; dataset key "
                     f"<code>{esc(sec['dataset'])}</code>.</p>")
        parts.append(table_html(board, _flags(cards)))
        missing = [name for name in ("corruptions", "pgd", "pgd_gt", "flip", "pose") if name not in t]
        if missing:
            parts.append(f"<p class='note'>Not measured here: {esc(', '.join(missing))} "
                         "(run the matching suites to fill them in).</p>")
        inc = board.attrs.get("incomplete", {})
        if inc:
            parts.append("<p class='note'>Incomplete aggregates: " + esc("; ".join(
                f"{r}: {', '.join(inc[r])}" for r in inc)) + "</p>")
        for name in ("corruptions", "pgd", "pgd_gt", "flip", "pose", "table9"):
            if name in t:
                parts.append(f"<h3>{esc(name)}</h3>" + table_html(t[name], _flags(cards) if name != "table9" else {}))
        for caption, paths in sec["figures"]:
            parts.append(f"<figure><img src='{esc(paths[0].name)}' alt='{esc(caption)}'>"
                         f"<figcaption class='note'>{esc(caption)} (<a href='{esc(paths[1].name)}'>SVG</a>)"
                         "</figcaption></figure>")
        parts.append(_provenance(cards))
    if len(unranked):
        names = sorted(set(unranked["model"].astype(str)))
        parts.append(f"<h2>Not ranked</h2><p>{len(unranked)} card(s) of {esc(', '.join(names))} ran with random "
                     "weights (<code>--random-weights</code>): listed, never ranked.</p>")
    parts.append(published_html(published))
    parts.append(f"<script>{SCRIPT}</script></body></html>")
    return "\n".join(parts)
