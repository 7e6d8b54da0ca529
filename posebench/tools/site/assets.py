"""The site's stylesheet and script (written to ``assets/``). No external fonts, images or
libraries: the pages work from ``file://`` with no network."""
from __future__ import annotations

CSS = """\
:root {
  --fg: #1b1f24; --muted: #59636e; --bg: #ffffff; --panel: #f6f8fa; --line: #d8dee4;
  --accent: #0b5cad; --accent-bg: #e7f0fb; --paper: #8a5a00; --paper-bg: #fdf3dc;
  --best: #0a3d0a; --stripe: #fafbfc; --focus: #ffbf47;
  color-scheme: light dark;
}
@media (prefers-color-scheme: dark) {
  :root {
    --fg: #e6edf3; --muted: #9aa6b2; --bg: #0f1419; --panel: #161c23; --line: #2d3640;
    --accent: #6cb6ff; --accent-bg: #12263d; --paper: #e3b341; --paper-bg: #2b2111;
    --best: #9be9a8; --stripe: #131920;
  }
}
* { box-sizing: border-box; }
html { -webkit-text-size-adjust: 100%; }
body {
  margin: 0; color: var(--fg); background: var(--bg);
  font: 16px/1.5 system-ui, -apple-system, "Segoe UI", Roboto, "Helvetica Neue", Arial, sans-serif;
}
a { color: var(--accent); }
a:focus-visible, button:focus-visible { outline: 3px solid var(--focus); outline-offset: 2px; }
.skip { position: absolute; left: -999px; top: 0; background: var(--bg); padding: .5rem; }
.skip:focus { left: .5rem; z-index: 10; }
header.top { background: var(--panel); border-bottom: 1px solid var(--line); }
header.top .wrap { display: flex; flex-wrap: wrap; align-items: baseline; gap: .25rem 1rem;
  padding-top: .8rem; padding-bottom: .8rem; }
header.top .brand { font-weight: 700; font-size: 1.1rem; color: var(--fg); text-decoration: none; }
header.top nav { color: var(--muted); font-size: .95rem; }
.wrap { max-width: 76rem; margin: 0 auto; padding: 0 1rem; }
main { padding: 1.2rem 0 2rem; }
h1 { font-size: 1.7rem; line-height: 1.25; margin: .2rem 0 .6rem; overflow-wrap: anywhere; }
h2 { font-size: 1.25rem; margin: 1.8rem 0 .6rem; }
p { margin: .4rem 0 .8rem; max-width: 62rem; }
.lead { color: var(--muted); font-size: 1.02rem; }
.protocol { display: flex; flex-wrap: wrap; gap: .5rem 1.5rem; align-items: baseline;
  background: var(--panel); border: 1px solid var(--line); border-radius: 8px;
  padding: .7rem 1rem; margin: .8rem 0 1rem; }
.protocol strong { font-size: 1.05rem; }
.protocol .desc { color: var(--muted); flex: 1 1 20rem; }
.table-wrap { overflow-x: auto; border: 1px solid var(--line); border-radius: 8px;
  -webkit-overflow-scrolling: touch; }
table { border-collapse: collapse; width: 100%; font-variant-numeric: tabular-nums; }
caption { text-align: left; padding: .6rem .8rem; color: var(--muted); caption-side: top;
  font-size: .92rem; }
th, td { padding: .45rem .55rem; border-bottom: 1px solid var(--line); vertical-align: top; }
thead th { background: var(--panel); font-weight: 600; white-space: nowrap; text-align: left;
  position: sticky;
  top: 0; z-index: 1; }
tbody tr:nth-child(even) { background: var(--stripe); }
tbody tr:hover { background: var(--accent-bg); }
tbody tr:last-child th, tbody tr:last-child td { border-bottom: 0; }
td.num, th.num { text-align: right; }
tbody th { text-align: left; font-weight: 600; min-width: 8rem; max-width: 22rem;
  overflow-wrap: break-word; }
th button { all: unset; cursor: pointer; display: inline-flex; align-items: center; gap: .15rem;
  border-radius: 4px; padding: 0 .1rem; }
th button:focus-visible { outline: 3px solid var(--focus); }
th button::after { content: "\\2195"; color: var(--muted); font-size: .8em; opacity: .55; }
th[aria-sort="ascending"] button::after { content: "\\25B2"; opacity: 1; color: var(--accent); }
th[aria-sort="descending"] button::after { content: "\\25BC"; opacity: 1; color: var(--accent); }
td strong { color: var(--best); }
.ci { display: block; color: var(--muted); font-size: .78rem; white-space: nowrap; }
.missing { color: var(--muted); }
.badge { display: inline-block; font-size: .75rem; font-weight: 600; border-radius: 999px;
  padding: .05rem .5rem; margin-right: .3rem; white-space: nowrap; }
.badge.scored { color: var(--accent); background: var(--accent-bg); }
.badge.paper { color: var(--paper); background: var(--paper-bg); }
.src { font-size: .85rem; color: var(--muted); white-space: nowrap; }
tbody th a.short { white-space: nowrap; }
.note { display: block; font-weight: 400; font-size: .8rem; color: var(--muted); }
.status { position: absolute; width: 1px; height: 1px; overflow: hidden; clip: rect(0 0 0 0); }
.legend-text { font-size: .9rem; color: var(--muted); }
.thumbs { display: grid; grid-template-columns: repeat(auto-fill, minmax(12rem, 1fr));
  gap: .8rem; }
figure.thumb { max-width: 320px; }
figure.thumb img { max-width: 100%; height: auto; display: block; }
figure.thumb a.full { display: block; line-height: 0; }
figure.thumb figcaption { font-weight: 400; margin: .3rem 0 0; }
dl.facts { display: grid; grid-template-columns: max-content 1fr; gap: .3rem 1rem;
  margin: .6rem 0 1rem; }
dl.facts dt { font-weight: 600; color: var(--muted); }
dl.facts dd { margin: 0; overflow-wrap: anywhere; }
.cards { display: grid; grid-template-columns: repeat(auto-fill, minmax(16rem, 1fr)); gap: 1rem; }
.charts { display: grid; grid-template-columns: repeat(auto-fill, minmax(20rem, 1fr));
  gap: 1rem; }
figure { margin: 0; background: var(--panel); border: 1px solid var(--line); border-radius: 8px;
  padding: .6rem; }
figcaption { font-size: .9rem; font-weight: 600; margin-bottom: .3rem; }
svg.chart { width: 100%; height: auto; display: block; color: var(--fg); }
svg.chart .grid { stroke: var(--line); stroke-width: 1; }
svg.chart .axis { stroke: var(--muted); stroke-width: 1; }
svg.chart .tick { fill: var(--muted); font-size: 11px; }
svg.chart .label { fill: var(--fg); font-size: 12px; }
svg.chart polyline.series { stroke-width: 1.6; stroke-linejoin: round; }
svg.chart polyline.mean { stroke-width: 3; }
svg.bars rect { stroke: var(--bg); stroke-width: .5; }
.breakdown-figures { margin-top: .8rem; }
table.breakdown tr[data-category="total"] th,
table.breakdown tr[data-category="total"] td { font-weight: 700; }
ul.legend { list-style: none; padding: 0; margin: .4rem 0 0; display: flex; flex-wrap: wrap;
  gap: .2rem .9rem; font-size: .85rem; }
ul.legend svg { width: 1.4rem; height: .6rem; vertical-align: middle; margin-right: .25rem;
  color: var(--fg); }
footer { border-top: 1px solid var(--line); color: var(--muted); font-size: .85rem;
  padding: 1rem 0 2rem; }
@media (max-width: 40rem) {
  body { font-size: 15px; }
  h1 { font-size: 1.35rem; }
  th, td { padding: .4rem .5rem; }
  tbody th { min-width: 7rem; position: sticky; left: 0; background: var(--bg); z-index: 0; }
  tbody tr:nth-child(even) th { background: var(--stripe); }
  dl.facts { grid-template-columns: 1fr; gap: 0 0; }
  dl.facts dd { margin-bottom: .4rem; }
  .charts { grid-template-columns: 1fr; }
}
@media print {
  header.top nav, .skip { display: none; }
  thead th { position: static; }
}
"""

JS = """\
/* posebench site: sortable tables. Click (or Enter/Space on) a column header's button to sort;
   numbers sort numerically from data-sort, missing values always last, ties in page order. */
(function () {
  "use strict";
  function num(cell) {
    var v = cell ? cell.getAttribute("data-sort") : null;
    if (v === null || v === "") { return null; }
    var x = Number(v);
    return isFinite(x) ? x : null;
  }
  function txt(cell) {
    if (!cell) { return ""; }
    var v = cell.getAttribute("data-sort");
    return (v === null ? cell.textContent : v).trim().toLowerCase();
  }
  function sortTable(table, col, dir) {
    var head = table.tHead.rows[0].cells;
    var type = head[col].getAttribute("data-type") || "number";
    var body = table.tBodies[0];
    var rows = Array.prototype.slice.call(body.rows);
    var sign = dir === "ascending" ? 1 : -1;
    rows.sort(function (a, b) {
      var ia = Number(a.getAttribute("data-index")), ib = Number(b.getAttribute("data-index"));
      if (type === "text") {
        var c = txt(a.cells[col]).localeCompare(txt(b.cells[col]));
        return c !== 0 ? sign * c : ia - ib;
      }
      var x = num(a.cells[col]), y = num(b.cells[col]);
      if (x === null && y === null) { return ia - ib; }
      if (x === null) { return 1; }
      if (y === null) { return -1; }
      if (x !== y) { return sign * (x - y); }
      return ia - ib;
    });
    for (var r = 0; r < rows.length; r++) { body.appendChild(rows[r]); }
    for (var i = 0; i < head.length; i++) {
      if (i === col) { head[i].setAttribute("aria-sort", dir); }
      else { head[i].removeAttribute("aria-sort"); }
    }
    var status = document.getElementById(table.id + "-status");
    if (status) {
      status.textContent = "Sorted by " + head[col].getAttribute("data-label") + ", " + dir + ".";
    }
  }
  function setup(table) {
    var head = table.tHead.rows[0].cells;
    Array.prototype.forEach.call(table.tBodies[0].rows, function (row, i) {
      if (!row.hasAttribute("data-index")) { row.setAttribute("data-index", String(i)); }
    });
    Array.prototype.forEach.call(head, function (th, col) {
      var button = th.querySelector("button");
      if (!button) { return; }
      button.addEventListener("click", function () {
        var cur = th.getAttribute("aria-sort");
        var first = th.getAttribute("data-first") || "descending";
        var dir = cur === "descending" ? "ascending" : cur === "ascending" ? "descending" : first;
        sortTable(table, col, dir);
      });
    });
  }
  Array.prototype.forEach.call(document.querySelectorAll("table.sortable"), setup);
}());
"""
