"""The generated site in a real browser: headless Chromium (Debian's ``chromium``) driven over
the DevTools protocol (posebench.tools.site.chromium, standard library only).

Checked through the real pages, opened from ``file://``: the table shows the board's numbers
exactly; clicking a column header (and pressing Enter on it) sorts numerically, both directions,
missing values last; the method page has its SVG curves; hostile method names run nothing; no
console errors; no request leaves ``file://``; the table page does not overflow a phone's width.
The method page of a site built with thumbnails and a breakdown: every thumbnail image and every
breakdown figure is loaded and drawn, as many as the site model says, and a thumbnail's link
opens its full-size picture. Control tests show that the console, network and image checks do
catch a problem.

Skipped, saying why, only when no Chromium can be found (``.ci/run`` installs it when missing).
"""
from __future__ import annotations

import json

import pytest

from posebench.leaderboard import load_board
from posebench.tools.site.build import build_site
from posebench.tools.site.chromium import Chromium, find_chromium
from site_boards import HOSTILE, SORT_IOU75, WITH_BREAKDOWN, make_boards  # tests/site_boards.py

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(find_chromium() is None,
                       reason="no Chromium on this machine: `apt-get install chromium` (or set "
                              "POSEBENCH_CHROMIUM) to run the browser tests of the site"),
]


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    root = tmp_path_factory.mktemp("browser")
    boards, _ = make_boards(root)
    out = root / "site"
    model = build_site(out, boards_dir=boards, published=[], log=lambda *a: None)
    return out, boards, model


def _picture(fmt, size, colour):
    import io

    from PIL import Image, ImageDraw

    im = Image.new("RGB", size, colour)
    ImageDraw.Draw(im).rectangle([size[0] // 4, size[1] // 4, size[0] // 2, size[1] // 2],
                                 outline=(0, 255, 255), width=2)
    buf = io.BytesIO()
    im.save(buf, format=fmt)
    return buf.getvalue()


@pytest.fixture(scope="module")
def pictured(tmp_path_factory):
    """A site whose breakdown entry also has thumbnails: three linked to a full-size JPEG, one
    without a full-size picture."""
    root = tmp_path_factory.mktemp("pictured")
    boards, _ = make_boards(root)
    pics = [(f"mug: {k} deg", _picture("PNG", (120, 160), (30 * k, 60, 90)),
             _picture("JPEG", (480, 640), (30 * k, 60, 90))) for k in range(3)]
    pics.append(("bowl: missed", _picture("PNG", (120, 160), (90, 90, 20))))
    out = root / "site"
    model = build_site(out, boards_dir=boards, published=[], log=lambda *a: None,
                       thumbnails={("wild6d", "exact", WITH_BREAKDOWN): pics})
    return out, model


@pytest.fixture(scope="module")
def browser():
    with Chromium(timeout=60) as b:
        yield b


@pytest.fixture
def tab(browser):
    t = browser.new_tab(1280, 900)
    yield t
    browser.call("Target.closeTarget", {"targetId": t.call("Target.getTargetInfo")
                 ["targetInfo"]["targetId"]})


ROWS_JS = """(function () {
  var t = document.querySelector('table.board');
  var keys = Array.prototype.map.call(t.tHead.rows[0].cells,
                                      function (c) { return c.getAttribute('data-key'); });
  return Array.prototype.map.call(t.tBodies[0].rows, function (r) {
    var o = {};
    Array.prototype.forEach.call(r.cells, function (c, i) {
      o[keys[i]] = [c.getAttribute('data-sort'),
                    c.querySelector('.v') ? c.querySelector('.v').innerText : c.innerText.trim()];
    });
    return o;
  });
}())"""


def _open(tab, path):
    tab.goto(path.resolve().as_uri())
    assert tab.eval("document.readyState") == "complete"


def _order(tab, key="method"):
    return [r["method"][0] for r in tab.eval(ROWS_JS)]


def _clean(tab):
    assert tab.console_problems() == []
    reqs = tab.requests()
    assert reqs and all(u.startswith("file://") for u in reqs), reqs


def test_table_shows_the_boards_numbers(site, tab):
    out, boards, _ = site
    _open(tab, out / "wild6d-exact.html")
    rows = {r["method"][0]: r for r in tab.eval(ROWS_JS)}
    board = load_board(boards / "wild6d-exact.json")
    assert set(rows) == {e["method"] for e in board["entries"]}
    n = 0
    for e in board["entries"]:
        for key in board["tracked_metrics"]:
            v = e["scores"]["mean"].get(key)
            sort, text = rows[e["method"]][key]
            if v is None:
                assert (sort, text) == ("", "–")
            else:
                assert float(sort) == v and text == f"{v:.1f}", (e["method"], key)
                n += 1
    assert n == 6 * 8 - 6 - 1  # 6 entries, 8 metrics; every mean 10deg10cm null, one iou75
    assert tab.eval("document.body.innerText").count("Protocol exact v1") == 1
    _clean(tab)


def _expected(key, descending):
    have = sorted(((v, i) for i, (m, v) in enumerate(SORT_IOU75.items()) if v is not None),
                  key=lambda x: (-x[0] if descending else x[0], x[1]))
    names = list(SORT_IOU75)
    return [names[i] for _, i in have] + [m for m, v in SORT_IOU75.items() if v is None]


def test_clicking_a_header_sorts_numerically_both_ways(site, tab):
    out, _, _ = site
    _open(tab, out / "wild6d-exact.html")
    sel = 'th[data-key="iou75"] button'
    tab.click(sel)
    order = [m for m in _order(tab) if m in SORT_IOU75]
    assert order == _expected("iou75", True) == ["charlie", "bravo", "alpha", "echo", "delta"]
    assert tab.eval('document.querySelector(\'th[data-key="iou75"]\').getAttribute("aria-sort")') \
        == "descending"
    assert tab.eval('document.querySelector(\'th[data-key="5deg5cm"]\')'
                    '.hasAttribute("aria-sort")') is False
    tab.click(sel)
    order = [m for m in _order(tab) if m in SORT_IOU75]
    assert order == _expected("iou75", False) == ["echo", "alpha", "bravo", "charlie", "delta"]
    assert tab.eval('document.querySelector(\'th[data-key="iou75"]\').getAttribute("aria-sort")') \
        == "ascending"
    # the hostile entry has iou75 from the fixture (11.6): check it sits between its neighbours
    full = tab.eval(ROWS_JS)
    vals = [float(r["iou75"][0]) for r in full if r["iou75"][0]]
    assert vals == sorted(vals)
    assert full[-1]["iou75"][0] == ""  # missing last in ascending order too
    # the time column sorts ascending first (lower is better), missing last
    tab.click('th[data-key="time"] button')
    assert [m for m in _order(tab)][:2] == ["bravo", "charlie"]
    assert "Sorted by Time" in tab.eval("document.getElementById('board-status').textContent")
    _clean(tab)


def test_keyboard_sorting(site, tab):
    out, _, _ = site
    _open(tab, out / "wild6d-exact.html")
    tab.eval('document.querySelector(\'th[data-key="iou75"] button\').focus()')
    tab.press("Enter")
    assert [m for m in _order(tab) if m in SORT_IOU75] == _expected("iou75", True)
    tab.press("Space")
    assert [m for m in _order(tab) if m in SORT_IOU75] == _expected("iou75", False)
    # text column: method names, case-insensitive
    tab.eval('document.querySelector(\'th[data-key="method"] button\').focus()')
    tab.press("Enter")
    names = [m for m in _order(tab) if m in SORT_IOU75]
    assert names == sorted(SORT_IOU75)
    assert tab.eval('document.querySelector(\'th[data-key="method"]\').getAttribute("aria-sort")') \
        == "ascending"
    tab.press("Enter")
    assert [m for m in _order(tab) if m in SORT_IOU75] == sorted(SORT_IOU75, reverse=True)
    _clean(tab)


def test_method_page_has_svg_curves(site, tab):
    out, _, model = site
    page = next(p for p in model.pages if p.protocol == "exact")
    e = next(x for x in page.entries if x.method == "bravo")
    _open(tab, out / e.href)
    info = tab.eval("""Array.prototype.map.call(document.querySelectorAll('svg.chart'),
      function (s) { var r = s.getBoundingClientRect();
        return [s.getAttribute('data-family'), s.querySelectorAll('polyline').length,
                Math.round(r.width), Math.round(r.height),
                s.querySelector('polyline.mean').getAttribute('points').split(' ').length]; })""")
    assert [i[0] for i in info] == ["iou", "degree", "cm"]
    for fam, n_lines, w, h, n_points in info:
        assert n_lines == 6 and w > 200 and h > 100 and n_points >= 7, (fam, info)
    text = tab.eval("document.body.innerText")
    assert "Test 2026" in text and "note of bravo" in text
    assert tab.eval("document.querySelector('a[href=\"https://example.org/bravo\"]') !== null")
    _clean(tab)


def test_hostile_names_run_nothing(site, tab, browser):
    out, _, model = site
    page = next(p for p in model.pages if p.protocol == "exact")
    e = next(x for x in page.entries if x.method == HOSTILE)
    for path in (out / "index.html", out / page.href, out / e.href):
        _open(tab, path)
        assert tab.eval("typeof window.__xss") == "undefined"
        assert tab.eval("document.scripts.length") == 1
        assert tab.eval("document.querySelectorAll('img').length") == 0
    assert HOSTILE in tab.eval("document.querySelector('h1').textContent")
    assert tab.eval("document.querySelector('a[href^=\"javascript\"]')") is None
    assert not tab.events("Page.javascriptDialogOpening")
    _clean(tab)


def test_every_page_loads_clean(site, tab):
    out, _, _ = site
    pages = sorted(out.rglob("*.html"))
    assert len(pages) > 15
    for p in pages:
        _open(tab, p)
    _clean(tab)
    assert len(set(tab.requests())) >= len(pages) + 2  # pages, css, js all requested


def test_phone_width(site, tab):
    out, _, _ = site
    tab.resize(375, 740, mobile=True)
    for name in ("index.html", "wild6d-exact.html"):
        _open(tab, out / name)
        width = tab.eval("document.documentElement.scrollWidth")
        assert width <= 375, (name, width)  # the wide table scrolls inside its own box
        assert tab.eval("getComputedStyle(document.body).fontSize") in ("15px", "16px")
    _clean(tab)


# Controls: the checks above can fail.


def test_control_console_and_network_problems_are_caught(tmp_path, tab):
    page = tmp_path / "bad.html"
    page.write_text('<!DOCTYPE html><title>x</title><img src="http://127.0.0.1:9/x.png">'
                    '<script>console.error("boom"); undefined_name();</script>')
    _open(tab, page)
    problems = tab.console_problems()
    assert any("boom" in p for p in problems) and any("undefined_name" in p for p in problems)
    assert any(u.startswith("http://127.0.0.1:9/") for u in tab.requests())
    with pytest.raises(AssertionError):
        _clean(tab)


def test_control_a_broken_sort_is_caught(site, tab):
    out, _, _ = site
    _open(tab, out / "wild6d-exact.html")
    # a lexicographic comparison would order "10.25" < "100.0" < "9.5"
    tab.eval("""(function () { var t = document.querySelector('table.board'), b = t.tBodies[0];
      var col = Array.prototype.findIndex.call(t.tHead.rows[0].cells,
        function (c) { return c.getAttribute('data-key') === 'iou75'; });
      var rows = Array.prototype.slice.call(b.rows);
      rows.sort(function (x, y) { return x.cells[col].getAttribute('data-sort')
        .localeCompare(y.cells[col].getAttribute('data-sort')); });
      rows.forEach(function (r) { b.appendChild(r); }); }())""")
    order = [m for m in _order(tab) if m in SORT_IOU75]
    assert order != _expected("iou75", False)
    assert json.dumps(order)  # the rows are still there


def test_js_sort_agrees_with_the_generators_rule_on_random_values(site, tab):
    """site.js against posebench.tools.site.build.sort_entries (the reference) on seeded random
    columns: ties, missing values, negative and tiny numbers written as repr()."""
    import random

    from posebench.tools.site.build import sort_entries
    from posebench.tools.site.model import Entry, Value

    out, _, _ = site
    _open(tab, out / "wild6d-exact.html")
    n = tab.eval("document.querySelector('table.board').tBodies[0].rows.length")
    rng = random.Random(0)
    for trial in range(12):
        vals = [rng.choice([None, rng.choice([0.0, 50.0, 100.0]), rng.uniform(-1, 100),
                            rng.uniform(0, 1e-5)]) for _ in range(n)]
        attrs = ["" if v is None else repr(v) for v in vals]
        # row i (page order index i) gets value i; reset to page order first
        tab.eval(f"""(function () {{ var t = document.querySelector('table.board'),
          b = t.tBodies[0], vals = {json.dumps(attrs)};
          var col = Array.prototype.findIndex.call(t.tHead.rows[0].cells,
            function (c) {{ return c.getAttribute('data-key') === 'iou25'; }});
          var rows = Array.prototype.slice.call(b.rows).sort(function (x, y) {{
            return x.getAttribute('data-index') - y.getAttribute('data-index'); }});
          rows.forEach(function (r) {{ b.appendChild(r);
            r.cells[col].setAttribute('data-sort', vals[Number(r.getAttribute('data-index'))]);
          }});
          t.tHead.rows[0].cells[col].removeAttribute('aria-sort'); }}())""")
        entries = [Entry(method=str(i), source="scored", source_text="", protocol="p",
                         protocol_version="1", protocol_basis="", categories=(),
                         values={"k": Value(v, "")}, href="", index=i)
                   for i, v in enumerate(vals)]
        for descending in (True, False):
            tab.click('th[data-key="iou25"] button')
            got = tab.eval("Array.prototype.map.call(document.querySelector('table.board')"
                           ".tBodies[0].rows, function (r) { return Number("
                           "r.getAttribute('data-index')); })")
            want = [e.index for e in sort_entries(entries, "k", descending=descending)]
            assert got == want, (trial, descending, vals)
    _clean(tab)


# The method page's pictures: thumbnails and breakdown figures.

IMAGES_JS = """Array.prototype.map.call(document.querySelectorAll('img'), function (i) {
  return [i.getAttribute('src'), i.complete && i.naturalWidth > 0, i.naturalWidth,
          Math.round(i.getBoundingClientRect().width)]; })"""
FIGURES_JS = """Array.prototype.map.call(document.querySelectorAll('figure.breakdown-figure'),
  function (f) { var s = f.querySelector('svg.bars'), r = s ? s.getBoundingClientRect() : null;
    return [f.getAttribute('data-variable'), s !== null, r ? Math.round(r.width) : 0,
            r ? Math.round(r.height) : 0, s ? s.querySelectorAll('rect').length : 0]; })"""


def _bad_images(tab):
    """The page's images that did not load (``[(src, ...)]``)."""
    return [i for i in tab.eval(IMAGES_JS) if not i[1] or i[3] == 0]


def test_thumbnails_and_breakdown_figures_load(pictured, tab):
    from posebench.tools.site.failures import n_figures

    out, model = pictured
    e = next(x for p in model.pages for x in p.entries if x.method == WITH_BREAKDOWN and
             x.protocol == "exact")
    assert e.thumbnails and e.breakdown
    _open(tab, out / e.href)
    imgs = tab.eval(IMAGES_JS)
    assert len(imgs) == len(e.thumbnails) == 4
    assert _bad_images(tab) == [], imgs
    assert [i[0] for i in imgs] == [rel[len("methods/"):] for rel, _, _ in e.thumbnails]
    assert all(i[2] == 120 for i in imgs)   # the PNG's own width, loaded
    figs = tab.eval(FIGURES_JS)
    assert len(figs) == n_figures(e.breakdown) == 2
    for var, has_svg, w, h, n_rects in figs:
        assert has_svg and w > 200 and h > 100 and n_rects > 5, figs
    rows = tab.eval("document.querySelectorAll('table#breakdown tbody tr').length")
    assert rows == len(e.breakdown["categories"])
    # the first thumbnail links to its full-size picture, which opens as an image
    href = tab.eval("document.querySelector('figure.thumb a.full').href")
    assert href.endswith(e.thumbnails[0][2][len("methods/"):])
    assert tab.eval("document.querySelectorAll('figure.thumb a.full').length") == 3
    _clean(tab)
    tab.goto(href)
    assert tab.eval("document.images.length === 1 && document.images[0].complete && "
                    "document.images[0].naturalWidth") == 480


def test_control_a_missing_thumbnail_is_caught(pictured, tab, tmp_path):
    import shutil

    out, model = pictured
    e = next(x for p in model.pages for x in p.entries if x.thumbnails)
    copy = tmp_path / "site"
    shutil.copytree(out, copy)
    (copy / e.thumbnails[1][0]).unlink()
    _open(tab, copy / e.href)
    bad = _bad_images(tab)
    assert [b[0] for b in bad] == [e.thumbnails[1][0][len("methods/"):]]
