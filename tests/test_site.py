"""``posebench site``: the pages hold the boards' numbers, published rows are marked, hostile
strings are escaped, and the output folder is never clobbered. (The real-browser checks are in
test_site_browser.py.)"""
from __future__ import annotations

import json
from html.parser import HTMLParser
from pathlib import Path

import pytest

from posebench.cli import main
from posebench.errors import PosebenchError
from posebench.leaderboard import load_board
from posebench.tools.site.build import MARKER, build_site, sort_entries
from posebench.tools.site.model import (Entry, Value, format_number, read_ci, read_time, safe_url,
                                  slug)
from site_boards import HOSTILE, SORT_IOU75, make_boards  # tests/site_boards.py


class Doc(HTMLParser):
    """Elements as (tag, attrs, text inside), for assertions on structure."""

    def __init__(self, text):
        super().__init__(convert_charrefs=True)
        self.elems, self.stack, self.text = [], [], []
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        e = {"tag": tag, "attrs": dict(attrs), "text": ""}
        self.elems.append(e)
        if tag not in ("meta", "link", "br", "img", "input", "line", "circle", "polyline"):
            self.stack.append(e)

    def handle_endtag(self, tag):
        while self.stack:
            if self.stack.pop()["tag"] == tag:
                break

    def handle_data(self, data):
        self.text.append(data)
        for e in self.stack:
            e["text"] += data

    def find(self, tag, **attrs):
        return [e for e in self.elems if e["tag"] == tag and
                all(e["attrs"].get(k) == v for k, v in attrs.items())]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("site")
    boards, files = make_boards(root)
    out = root / "out"
    site = build_site(out, boards_dir=boards, published=[], log=lambda *a: None)
    return out, boards, site


def _rows(doc):
    """Table rows of the board as {method: {key: (data-sort, text)}}."""
    heads = [th["attrs"]["data-key"] for th in doc.find("th", scope="col")]
    out = {}
    trs = doc.find("tr")
    for tr in trs:
        if "data-index" not in tr["attrs"]:
            continue
    # walk cells in document order, grouping by row
    cur, cells = None, []
    for e in doc.elems:
        if e["tag"] == "tr" and "data-index" in e["attrs"]:
            if cur is not None:
                out[cur] = dict(zip(heads, cells))
            cur, cells = None, []
        elif e["tag"] == "th" and e["attrs"].get("scope") == "row":
            cur = e["attrs"]["data-sort"]
            cells.append((e["attrs"]["data-sort"], e["text"]))
        elif e["tag"] == "td":
            cells.append((e["attrs"].get("data-sort"), e["text"].strip()))
    if cur is not None:
        out[cur] = dict(zip(heads, cells))
    return out


def test_table_page_holds_the_boards_numbers(built):
    out, boards, _ = built
    board = load_board(boards / "wild6d-exact.json")
    doc = Doc((out / "wild6d-exact.html").read_text(encoding="utf-8"))
    rows = _rows(doc)
    assert set(rows) == {e["method"] for e in board["entries"]}
    n = 0
    for e in board["entries"]:
        for key in board["tracked_metrics"]:
            v = e["scores"]["mean"].get(key)
            sort, text = rows[e["method"]][key]
            if v is None:
                assert (sort, text) == ("", "–")
            else:
                assert float(sort) == v  # the exact value, for sorting
                assert text.split("[")[0] == f"{v:.1f}"
                n += 1
    assert n >= 30
    # the interval of bravo's 5deg5cm and the time column
    assert rows["bravo"]["5deg5cm"][1] == "23.0[20.5, 25.8]"
    assert rows["bravo"]["time"] == ("0.0421", "0.0421")
    assert rows["charlie"]["time"][1] == "1.50"
    assert rows["alpha"]["time"] == ("", "–")
    # protocol and version on the page; default order: 5deg5cm descending, missing last
    text = "".join(doc.text)
    assert "Protocol exact v1" in text
    th = [t for t in doc.find("th", scope="col") if t["attrs"].get("aria-sort")]
    assert [(t["attrs"]["data-key"], t["attrs"]["aria-sort"]) for t in th] == \
        [("5deg5cm", "descending")]


def test_every_page_names_protocol_and_version(built):
    out, _, site = built
    for page in site.pages:
        text = "".join(Doc((out / page.href).read_text(encoding="utf-8")).text)
        assert f"Protocol {page.protocol}" in text
        for e in page.entries:
            mtext = "".join(Doc((out / e.href).read_text(encoding="utf-8")).text)
            want = f"Protocol {page.protocol} v1" if e.source == "scored" else \
                f"Protocol {page.protocol} ({e.protocol_basis})" if page.protocol != "unknown" \
                else "Protocol unknown"
            assert want in mtext, e.href


def test_method_page_has_curves_categories_and_meta(built):
    out, boards, site = built
    page = next(p for p in site.pages if p.protocol == "exact")
    e = next(x for x in page.entries if x.method == "bravo")
    html = (out / e.href).read_text(encoding="utf-8")
    doc = Doc(html)
    svgs = doc.find("svg", **{"class": "chart"})
    assert [s["attrs"]["data-family"] for s in svgs] == ["iou", "degree", "cm"]
    assert len([p for p in doc.find("polyline") if p["attrs"].get("data-series") == "mean"]) == 3
    text = "".join(doc.text)
    for piece in ("Test 2026", "note of bravo", "95 % confidence intervals", "1000 bootstrap",
                  "resampling 10 videos within each category", "median 0.0421 s per image",
                  "Matched pairs", "Median rot. (°)"):
        assert piece in text, piece
    sums = [t for t in doc.find("td") if t["attrs"].get("data-sort") == "3.25"]
    assert [t["text"] for t in sums] == ["3.25"]
    assert doc.find("a", href="https://example.org/bravo")
    rows = _rows(Doc(html.split('id="summaries"')[0]))  # the per-category AP table
    board = load_board(boards / "wild6d-exact.json")
    scores = next(x for x in board["entries"] if x["method"] == "bravo")["scores"]
    assert set(rows) == set(scores)
    assert float(rows["bottle"]["iou50"][0]) == scores["bottle"]["iou50"]
    assert rows["bottle"]["5deg5cm"][1].endswith("[28.0, 34.0]")


def test_hostile_strings_are_text_not_markup(built):
    out, _, site = built
    page = next(p for p in site.pages if p.protocol == "exact")
    e = next(x for x in page.entries if x.method == HOSTILE)
    for path in sorted(out.rglob("*.html")):
        doc = Doc(path.read_text(encoding="utf-8"))
        scripts = doc.find("script")
        assert [s["attrs"].get("src", "").rsplit("/", 1)[-1] for s in scripts] == ["site.js"], path
        assert all(s["text"] == "" for s in scripts)
        assert not doc.find("img"), path
        for el in doc.elems:
            for k, v in el["attrs"].items():
                assert not k.startswith("on"), (path, el)
                if k in ("href", "src"):
                    assert not (v or "").lower().startswith(("javascript:", "data:")), (path, el)
    # the name is shown as text, on the table and on its page
    for path in (out / page.href, out / e.href):
        text = "".join(Doc(path.read_text(encoding="utf-8")).text)
        assert HOSTILE in text
        assert "javascript:alert(1)" in (out / e.href).read_text(encoding="utf-8")
    mdoc = Doc((out / e.href).read_text(encoding="utf-8"))
    assert not [a for a in mdoc.find("a") if "alert" in a["attrs"].get("href", "")]
    assert "</dd><script>window.__xss=3</script>" in "".join(mdoc.text)
    # file names stay inside the site
    assert e.href.startswith("methods/") and "/" not in e.href[len("methods/"):]


def test_published_rows_are_marked_and_kept_apart(tmp_path):
    boards, _ = make_boards(tmp_path)
    site = build_site(tmp_path / "out", boards_dir=boards, published=[], log=lambda *a: None)
    by = {(p.dataset, p.protocol): p for p in site.pages}
    assert ("real275", "nocs") in by and ("real275", "unknown") in by  # by protocol, never mixed
    fixed = by[("wild6d", "nocs-fixed")]
    paper = [e for e in fixed.entries if e.source == "paper"]
    assert {e.method for e in paper} >= {"CASS", "Shape-Prior", "DualPoseNet", "RePoNet-syn"}
    assert all(e.protocol == "nocs-fixed" and e.protocol_basis == "inferred" for e in paper)
    doc = Doc((tmp_path / "out" / fixed.href).read_text(encoding="utf-8"))
    rows = _rows(doc)
    assert rows["CASS"]["iou50"] == ("1.04", "1.04")  # as printed
    assert rows["CASS"]["5deg2cm"] == ("0.0", "0")
    assert rows["CASS"]["source"][1] == "paperTable 6, protocol inferred"
    assert rows["RePoNet-repro"]["source"][1].startswith("scored")
    assert "Fu & Wang 2022" in "".join(doc.text)
    for p in site.pages:
        assert len({e.protocol for e in p.entries}) == 1


def test_bounds_are_shown_with_their_qualifier(tmp_path):
    site = build_site(tmp_path / "out", published=["reponet-real275"], log=lambda *a: None)
    page = next(p for p in site.pages if p.protocol == "unknown")
    cps = next(e for e in page.entries if e.method.startswith("CPS"))
    v = cps.values["10deg5cm"]
    assert v.qualifier == "<=" and not v.best
    doc = Doc((tmp_path / "out" / page.href).read_text(encoding="utf-8"))
    assert _rows(doc)[cps.method]["10deg5cm"][1] == "≤" + v.text


def _e(i, v):
    return Entry(method=str(i), source="scored", source_text="", protocol="p",
                 protocol_version="1", protocol_basis="computed", categories=(),
                 values={"k": Value(v, "")}, href="", index=i)


def test_sort_rule_numeric_missing_last_stable():
    es = [_e(0, 9.5), _e(1, None), _e(2, 10.25), _e(3, 100.0), _e(4, 10.25), _e(5, None)]
    assert [e.index for e in sort_entries(es, "k")] == [3, 2, 4, 0, 1, 5]
    assert [e.index for e in sort_entries(es, "k", descending=False)] == [0, 2, 4, 3, 1, 5]


def test_output_folder_rules(tmp_path, capsys):
    boards, _ = make_boards(tmp_path)
    out = tmp_path / "site"
    out.mkdir()
    (out / "precious.txt").write_text("keep")
    args = ["site", "--boards", str(boards), "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("posebench: error: ") and "--force" in err and err.count("\n") == 1
    assert main(args + ["--force"]) == 2  # not a site: never deleted
    assert "refusing" in capsys.readouterr().err
    assert (out / "precious.txt").read_text() == "keep"
    fresh = tmp_path / "fresh"
    assert main(["site", "--boards", str(boards), "--out", str(fresh)]) == 0
    assert (fresh / MARKER).is_file() and (fresh / "index.html").is_file()
    (fresh / "stale.html").write_text("old")
    assert main(["site", "--boards", str(boards), "--out", str(fresh)]) == 2
    assert main(["site", "--boards", str(boards), "--out", str(fresh), "--force"]) == 0
    assert not (fresh / "stale.html").exists() and (fresh / "index.html").is_file()
    a_file = tmp_path / "file.html"
    a_file.write_text("x")
    assert main(["site", "--boards", str(boards), "--out", str(a_file)]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_bad_inputs_are_one_line_errors(tmp_path, capsys):
    assert main(["site", "--boards", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "no such folder" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["site", "--boards", str(empty), "--out", str(tmp_path / "o")]) == 2
    assert "nothing to show" in capsys.readouterr().err
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "x.json").write_text(json.dumps({"schema": "posebench-leaderboard/1", "dataset": "d",
                                            "protocol": "p", "tracked_metrics": ["iou25"],
                                            "entries": [{"method": "m", "scores": {
                                                "mean": {"iou25": "high"}}}]}))
    assert main(["site", "--boards", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "x.json" in err and "scores.mean.iou25" in err
    assert main(["site", "--boards", str(empty), "--published", "reponet-shape-chamfer",
                 "--out", str(tmp_path / "o")]) == 2
    assert "chamfer" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    # published only: a note, and a site
    assert main(["site", "--boards", str(empty), "--published", "--out", str(tmp_path / "o")]) \
        == 0
    assert "published numbers only" in capsys.readouterr().out


def test_stale_score_file_is_not_used(tmp_path, capsys):
    boards, files = make_boards(tmp_path)
    d = json.loads(files["alpha"].read_text())
    d["metrics"]["mean"]["iou25"] = 1.0  # the numbers changed since the board was recorded
    files["alpha"].write_text(json.dumps(d))
    site = build_site(tmp_path / "out", boards_dir=boards, log=print)
    e = next(x for p in site.pages for x in p.entries if x.method == "alpha")
    assert e.score_file is None and not e.curves
    assert ("1 score file of this method (" in (out := capsys.readouterr().out)
            and ") does not match the board entry" in out)
    ok = next(x for p in site.pages for x in p.entries if x.method == "bravo")
    assert ok.curves and ok.score_file.endswith("bravo.json")


def test_build_is_deterministic(tmp_path):
    boards, _ = make_boards(tmp_path)
    a, b = tmp_path / "a", tmp_path / "b"
    build_site(a, boards_dir=boards, published=[], log=lambda *x: None)
    build_site(b, boards_dir=boards, published=[], log=lambda *x: None)
    fa = {p.relative_to(a): p.read_bytes() for p in a.rglob("*") if p.is_file()}
    fb = {p.relative_to(b): p.read_bytes() for p in b.rglob("*") if p.is_file()}
    assert fa == fb and len(fa) > 10


def test_read_ci_shapes():
    want = {"mean": {"iou50": (1.0, 2.0)}}
    for raw in ({"ci": {"mean": {"iou50": [1, 2]}}},
                {"ci95": {"metrics": {"mean": {"iou50": {"lo": 1, "hi": 2}}}}},
                {"metrics_ci": {"mean": {"iou50": {"ci95": [1.0, 2.0]}}}}):
        assert read_ci(raw)[0] == want
    assert read_ci({"ci": {"mean": {"iou50": [2, 1]}}}) == ({}, "")  # not an interval
    assert read_ci({}) == ({}, "")
    assert read_time({"time": {"median": 0.5, "total": 3}}) == {"median": 0.5, "total": 3.0}
    assert read_time({"time": 3.0}) == {}


def test_safe_url_and_slug_and_numbers():
    assert safe_url("https://github.com/a/b") == "https://github.com/a/b"
    for bad in ("javascript:alert(1)", "JAVASCRIPT:x", "data:text/html,x", "//evil", "http://a b",
                'https://a"onmouseover="x', "ftp://x"):
        assert safe_url(bad) is None, bad
    assert slug("a b") != slug("a-b") and slug("A") != slug("a")
    assert all(c.isalnum() or c == "-" for c in slug("../../etc/passwd", HOSTILE))
    assert format_number(-0.04) == "0.0" and format_number(2.25) == "2.2"


def test_site_command_help_is_registered(capsys):
    with pytest.raises(SystemExit):
        main(["site", "--help"])
    assert "--boards" in capsys.readouterr().out


def test_sorting_fixture_values_are_on_the_board(tmp_path):
    boards, _ = make_boards(tmp_path)
    board = load_board(boards / "wild6d-exact.json")
    got = {e["method"]: e["scores"]["mean"]["iou75"] for e in board["entries"]
           if e["method"] in SORT_IOU75}
    assert got == SORT_IOU75
    with pytest.raises(PosebenchError):
        build_site(Path(tmp_path / "x"), boards_dir=tmp_path / "missing")


def test_site_from_scores_makes_boards_then_the_site(tmp_path):
    from posebench.tools.site.build import site_from_scores
    from site_boards import make_scores

    files = make_scores(tmp_path / "scores")
    paths = [files[n] for n in SORT_IOU75] + [files["fixed"]]
    site = site_from_scores(paths, tmp_path / "site", boards_dir=tmp_path / "lb",
                            log=lambda *a: None)
    assert sorted(p.name for p in (tmp_path / "lb").iterdir()) == \
        ["wild6d-exact.json", "wild6d-nocs-fixed.json"]
    assert [len(p.entries) for p in site.pages] == [5, 1]
    assert (tmp_path / "site" / "wild6d-exact.html").is_file()
    with pytest.raises(PosebenchError, match="already there"):
        site_from_scores(paths, tmp_path / "site2", boards_dir=tmp_path / "lb")


@pytest.mark.slow
def test_ci_computed_from_records_with_the_ci_flag(tmp_path, capsys):
    """--ci: intervals from the score file's records (posebench.statistics.bootstrap_ci), the
    same as `posebench score --ci` writes; without the flag none are shown."""
    from posebench.datasets import load_eval_set
    from posebench.formats.predictions import write_predictions
    from posebench.tools.synth.generate import generate

    generate(tmp_path / "data", "wild", "test", videos=2, frames=2, seed=0,
             categories=["mug", "bottle"], image_size=(64, 48), progress=False)
    root = tmp_path / "data" / "test_set"
    (tmp_path / "empty").mkdir()
    es = load_eval_set("synth", tmp_path / "empty", data_root=root)
    write_predictions(tmp_path / "preds", es.gt, meta={"method": "gt", "dataset": "synth"})
    boards = tmp_path / "boards"
    boards.mkdir()
    for name, extra in (("plain.json", []), ("withci.json", ["--ci"])):
        assert main(["score", str(tmp_path / "preds"), "--dataset", "synth", "--data-root",
                     str(root), "--protocol", "exact", "--quiet", "--out",
                     str(tmp_path / name), *extra]) == 0
    assert main(["leaderboard", "add", str(tmp_path / "plain.json"), "--boards-dir",
                 str(boards)]) == 0
    capsys.readouterr()
    site = build_site(tmp_path / "s1", boards_dir=boards, score_dirs=[tmp_path],
                      log=lambda *a: None)
    e = site.pages[0].entries[0]
    assert e.score_file.endswith("plain.json") and e.ci == {}
    site = build_site(tmp_path / "s2", boards_dir=boards, score_dirs=[tmp_path],
                      ci_resamples=1000, ci_seed=0, log=lambda *a: None)
    e = site.pages[0].entries[0]
    want = json.loads((tmp_path / "withci.json").read_text())["ci"]["metrics"]
    assert e.ci["mean"]["iou50"] == tuple(want["mean"]["iou50"])
    assert e.values["iou50"].ci == tuple(want["mean"]["iou50"])
    assert "computed by posebench site" in e.ci_info
    html = (tmp_path / "s2" / site.pages[0].href).read_text(encoding="utf-8")
    assert html.count('class="ci"') >= 8


def test_a_fifo_among_the_boards_is_an_error_not_a_hang(tmp_path, capsys):
    import os

    boards, _ = make_boards(tmp_path)
    os.mkfifo(boards / "trap.json")
    assert main(["site", "--boards", str(boards), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "trap.json" in err and "FIFO" in err


def _site_outside_checkout(tmp_path, *args, env_boards=None):
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "POSEBENCH_BOARDS_DIR"}
    if env_boards is not None:
        env["POSEBENCH_BOARDS_DIR"] = env_boards
    return subprocess.run([sys.executable, "-m", "posebench", "site", *args], cwd=tmp_path,
                          env=env, capture_output=True, text=True)


def test_outside_a_checkout_one_message_right_the_first_time(tmp_path):
    """No boards anywhere and no --published: one error line with the way out, no note
    promising a site first; with --published: the note, then the site."""
    res = _site_outside_checkout(tmp_path, "--out", "s")
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr == ("posebench: error: nothing to show: no results/leaderboards folder "
                          "here, no --boards and no $POSEBENCH_BOARDS_DIR; pass --boards DIR, or "
                          "--published for a site of the published numbers only\n")
    assert not (tmp_path / "s").exists()
    res = _site_outside_checkout(tmp_path, "--out", "s", "--scores", ".")
    assert res.returncode == 2
    assert "score files (--scores) are shown through the board entries that `posebench " \
           "leaderboard add` records; pass --boards DIR" in res.stderr
    res = _site_outside_checkout(tmp_path, "--out", "s", env_boards=str(tmp_path / "gone"))
    assert res.returncode == 2
    assert res.stderr.startswith(f"posebench: error: nothing to show: no {tmp_path / 'gone'} "
                                 "folder (from $POSEBENCH_BOARDS_DIR); pass --boards DIR")
    res = _site_outside_checkout(tmp_path, "--out", "s", "--published")
    assert res.returncode == 0, res.stderr
    assert res.stdout.splitlines()[0] == ("note: no results/leaderboards folder; the site shows "
                                          "published numbers only")
    assert (tmp_path / "s" / "index.html").is_file()


# ----- the failure breakdown and the thumbnails on the method pages --------------------------
def _entry(site, method, protocol="exact"):
    page = next(p for p in site.pages if p.protocol == protocol)
    return next(x for x in page.entries if x.method == method)


def _breakdown_rows(html):
    """``{category: {column key: int}}`` of the page's breakdown table."""
    doc = Doc(html.split('id="breakdown"', 1)[1].split("</table>", 1)[0])
    keys = [th["attrs"]["data-key"] for th in doc.find("th", scope="col")][1:]
    out, cur = {}, None
    for e in doc.elems:
        if e["tag"] == "tr" and "data-category" in e["attrs"]:
            cur = out.setdefault(e["attrs"]["data-category"], {})
        elif e["tag"] == "td" and cur is not None:
            k = keys[len(cur)]
            assert e["text"] == e["attrs"]["data-sort"]   # shown = sorted by
            cur[k] = int(e["text"])
    return out


def test_method_page_shows_the_score_files_breakdown(built):
    from site_boards import WITH_BREAKDOWN

    from posebench.scoring.breakdown import CLASSES, GT_CLASSES, PRED_CLASSES

    out, boards, site = built
    e = _entry(site, WITH_BREAKDOWN)
    block = json.loads(Path(e.score_file).read_text(encoding="utf-8"))["breakdown"]
    html = (out / e.href).read_text(encoding="utf-8")
    rows = _breakdown_rows(html)
    assert list(rows) == ["bottle", "mug", "laptop", "total"]   # categories, then the total
    for cat, counts in block["categories"].items():
        assert rows[cat] == {k: counts[k] for k in ("gt", "pred", *CLASSES)}, cat
        assert rows[cat]["gt"] == sum(rows[cat][k] for k in GT_CLASSES)
        assert rows[cat]["pred"] == sum(rows[cat][k] for k in PRED_CLASSES)
    assert rows["total"]["missed"] > 0 and rows["total"]["flip"] > 0
    # one stacked-bar figure per available variable; each bar's total is the file's bin count
    doc = Doc(html)
    figs = [f["attrs"]["data-variable"] for f in doc.find("figure")
            if "data-variable" in f["attrs"]]
    assert figs == ["distance", "in_plane"]
    bars = [g for g in doc.find("g") if g["attrs"].get("class") == "bar"]
    by = block["by"]
    want = []
    for var in figs:
        b = by[var]
        want += [(lab, sum(b["counts"][c][j] for c in CLASSES)) for j, lab in enumerate(b["bins"])]
        if any(b["unknown"].values()):
            want.append(("unknown", sum(b["unknown"].values())))
    assert [(g["attrs"]["data-label"], int(g["attrs"]["data-total"])) for g in bars] == want
    # each bar's segments: the bin's count of each class, in class order, none left out
    segs, cur = [], None
    for el in doc.elems:
        if el["tag"] == "g" and el["attrs"].get("class") == "bar":
            cur = []
            segs.append(cur)
        elif el["tag"] == "rect" and "data-class" in el["attrs"]:
            cur.append((el["attrs"]["data-class"], int(el["attrs"]["data-n"])))
    got = []
    for var in figs:
        b = by[var]
        got += [[(c, b["counts"][c][j]) for c in CLASSES if b["counts"][c][j]]
                for j in range(len(b["bins"]))]
        if any(b["unknown"].values()):
            got.append([(c, b["unknown"][c]) for c in CLASSES if b["unknown"][c]])
    assert segs == got
    assert ("unknown", 3) in want   # the fixture's three rows without a distance
    text = "".join(doc.text)
    assert "Against visible fraction: not available (no visible fractions" in text
    assert "No failure breakdown" not in text


def test_pages_without_a_breakdown_say_how_to_get_one(built, capsys):
    from site_boards import BROKEN_BREAKDOWN, WITH_BREAKDOWN

    out, _, site = built
    scored = [e for p in site.pages for e in p.entries if e.source == "scored"]
    assert site.counts["breakdowns"] == 1 == sum(1 for e in scored if e.breakdown)
    for e in scored:
        doc = Doc((out / e.href).read_text(encoding="utf-8"))
        hint = [p for p in doc.find("p") if "breakdown-hint" in p["attrs"].get("class", "")]
        if e.method == WITH_BREAKDOWN and e.protocol == "exact":
            assert not hint
            continue
        assert len(hint) == 1 and not doc.find("table", id="breakdown"), e.method
        line = hint[0]["text"]
        assert "\n" not in line and "posebench score --breakdown" in line
        if e.method == BROKEN_BREAKDOWN:
            assert "does not read" in line
            assert any("breakdown block does not read" in m and "categories.mug.gt" in m
                       for m in e.messages), e.messages
        else:
            assert ("its score file has none" if e.score_file else "was not found") in line


def _image(fmt, size=(40, 30)):
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.new("RGB", size, (200, 10, 30)).save(buf, format=fmt)
    return buf.getvalue()


def test_thumbnails_are_png_files_linking_to_their_full_size_frames(tmp_path):
    import re

    boards, _ = make_boards(tmp_path)
    thumb, full = _image("PNG"), _image("JPEG", (400, 300))
    pics = {("wild6d", "exact", "bravo"): [("mug: 12 deg", thumb, full), ("bowl: 3 deg", thumb)]}
    site = build_site(tmp_path / "out", boards_dir=boards, published=[], log=lambda *a: None,
                      thumbnails=pics)
    e = _entry(site, "bravo")
    assert [(cap, bool(f)) for _, cap, f in e.thumbnails] == [("mug: 12 deg", True),
                                                              ("bowl: 3 deg", False)]
    html = (tmp_path / "out" / e.href).read_text(encoding="utf-8")
    srcs = re.findall(r'<img src="([^"]+)"', html)
    assert len(srcs) == 2
    for src in srcs:
        data = (tmp_path / "out" / "methods" / src).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and data == thumb
    links = re.findall(r'<a class="full" href="([^"]+)"[^>]*><img src="([^"]+)"', html)
    assert len(links) == 1 and links[0][1] == srcs[0]
    target = tmp_path / "out" / "methods" / links[0][0]
    assert target.suffix == ".jpg" and target.read_bytes() == full
    assert site.counts["thumbnails"] == 2 and site.counts["thumbnail_pages"] == 1
    with pytest.raises(PosebenchError, match="neither PNG nor JPEG"):
        build_site(tmp_path / "out2", boards_dir=boards, published=[], log=lambda *a: None,
                   thumbnails={("wild6d", "exact", "bravo"): [("x", thumb, b"GIF89a")]})
