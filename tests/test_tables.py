"""``posebench table``: golden output per format, best-value marking, protocol and dataset rules.

Golden files live in tests/data/tables/golden/; after a deliberate change of the output,
regenerate them with ``POSEBENCH_UPDATE_GOLDEN=1 .venv/bin/pytest tests/test_tables.py`` and
review the diff. The bold marking is also checked against maxima computed here from the inputs.
"""
from __future__ import annotations

import csv
import io
import json
import os
import re
from pathlib import Path

import pytest

from posebench.cli import main
from posebench.errors import PosebenchError
from posebench.published import load_published
from posebench.tables import build_table, load_scores, render

DATA = Path(__file__).resolve().parent / "data" / "tables"
SCORES = DATA / "scores"
GOLDEN = DATA / "golden"
EXACT_A = SCORES / "wild6d-exact-baseline-a.json"
EXACT_B = SCORES / "wild6d-exact-reponet.json"
FIXED_B = SCORES / "wild6d-nocs-fixed-reponet.json"
REAL_NOCS = SCORES / "real275-nocs-nocs.json"

CASES = {
    "wild6d-exact": [str(EXACT_A), str(EXACT_B)],
    "wild6d-published": [str(FIXED_B), "--published", "reponet-wild6d",
                         "--layout", "reponet-wild6d"],
    "real275-mixed": [str(REAL_NOCS), "--published", "reponet-real275",
                      "--layout", "reponet-real275", "--allow-mixed-protocols"],
}
EXT = {"markdown": "md", "latex": "tex", "csv": "csv"}


def run_cli(capsys, *argv):
    code = main(["table", *argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("fmt", list(EXT))
@pytest.mark.parametrize("case", list(CASES))
def test_golden_output(capsys, case, fmt):
    code, out, err = run_cli(capsys, *CASES[case], "--format", fmt)
    assert code == 0, err
    golden = GOLDEN / f"{case}.{EXT[fmt]}"
    if os.environ.get("POSEBENCH_UPDATE_GOLDEN"):
        golden.parent.mkdir(parents=True, exist_ok=True)
        golden.write_text(out, encoding="utf-8")
    assert out == golden.read_text(encoding="utf-8")


def _md_rows(text):
    """Markdown table -> (header cells, list of row cells)."""
    lines = [ln for ln in text.splitlines() if ln.startswith("|")]
    split = [[c.strip() for c in ln.strip("|").split("|")] for ln in lines]
    return split[0], split[2:]


def test_bold_marks_exactly_the_column_best_as_shown(capsys):
    """Oracle: for each column, the maximum over the shown values (published as printed,
    scored rounded to one decimal), ties all bold, bounds never."""
    code, out, _ = run_cli(capsys, *CASES["wild6d-published"])
    assert code == 0
    head, rows = _md_rows(out)
    pub = load_published("reponet-wild6d")
    sc = json.loads(FIXED_B.read_text())["metrics"]["mean"]
    cols = ["iou50", "5deg2cm", "5deg5cm", "10deg5cm"]
    shown = [[r.values[c].value for c in cols] for r in pub.rows]
    shown.append([round(sc[c], 1) for c in cols])
    assert len(rows) == len(shown)
    for j in range(len(cols)):
        best = max(row[j] for row in shown)
        for i, row in enumerate(rows):
            cell = row[2 + j]
            assert cell.startswith("**") == (shown[i][j] == best), (i, cols[j], cell)
    # the scored 29.4512 shows as 29.5 and ties with the paper's 29.5: both bold
    assert rows[-1][3] == "**29.5**" and rows[4][3] == "**29.5**"


def test_published_rows_are_marked_and_come_first(capsys):
    code, out, _ = run_cli(capsys, *CASES["real275-mixed"])
    head, rows = _md_rows(out)
    assert head[:2] == ["Method", "Source"]
    assert [r[1] for r in rows] == ["paper, Table 5"] * 9 + ["scored"]
    assert "results/published/reponet-real275.csv" in out


def test_missing_cells_and_bounds_in_every_format(capsys):
    outs = {fmt: run_cli(capsys, *CASES["real275-mixed"], "--format", fmt)[1] for fmt in EXT}
    _, rows = _md_rows(outs["markdown"])
    cpp = next(r for r in rows if r[0].startswith("CPS++"))
    assert cpp[2:] == ["17.7", "–", "–", "≤22.3"]
    assert r"CPS++$^{b}$ & paper, Table 5 & 17.7 & -- & -- & $\leq$22.3 \\" in outs["latex"]
    rec = next(r for r in csv.DictReader(io.StringIO(outs["csv"])) if r["method"] == "CPS++")
    assert (rec["iou50"], rec["5deg2cm"], rec["5deg5cm"], rec["10deg5cm"]) == \
        ("17.7", "", "", "<=22.3")
    assert "0" not in (rec["5deg2cm"], rec["5deg5cm"])


def test_bound_is_never_bold_even_when_largest(tmp_path, capsys):
    src = (load_published("reponet-real275").path).read_text(encoding="utf-8")
    path = tmp_path / "bounded.csv"
    path.write_text(src.replace("<=22.3", "<=99.0"), encoding="utf-8")
    code, out, _ = run_cli(capsys, "--published", str(path), "--allow-mixed-protocols")
    assert code == 0
    _, rows = _md_rows(out)
    col = [r[5] for r in rows]
    assert "≤99.0" in col and "**70.7**" in col  # SGPA's 70.7 is the best plain value


def test_mixed_protocols_refused_then_footnoted(capsys):
    code, out, err = run_cli(capsys, str(EXACT_A), str(FIXED_B))
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "exact" in err and "nocs-fixed" in err
    assert "--allow-mixed-protocols" in err
    code, out, _ = run_cli(capsys, str(EXACT_A), str(FIXED_B), "--allow-mixed-protocols")
    assert code == 0
    _, rows = _md_rows(out)
    notes = dict(re.findall(r"^\[\^(\w+)\]: (.*)$", out, flags=re.M))
    for row, proto in zip(rows, ["exact v1", "nocs-fixed v1"]):
        markers = re.findall(r"\[\^(\w+)\]", row[0])
        assert len(markers) == 1 and f"protocol {proto}" in notes[markers[0]]


def test_published_protocol_must_match_too(capsys):
    # REAL275 scores under nocs beside the paper's Table 5, whose CPS++ row is 'unknown'
    for layout in ("custom", "paper"):
        code, _, err = run_cli(capsys, str(REAL_NOCS), "--published", "reponet-real275",
                               "--layout", layout)
        assert code == 2 and "CPS++: unknown" in err and "RePoNet-sup: nocs" in err


def test_protocol_versions_must_agree(tmp_path, capsys):
    d = json.loads(EXACT_B.read_text())
    d["protocol_version"] = "2"
    p = tmp_path / "v2.json"
    p.write_text(json.dumps(d))
    code, _, err = run_cli(capsys, str(EXACT_A), str(p))
    assert code == 2 and "exact v1" in err and "exact v2" in err


def test_datasets_never_mix(capsys):
    code, _, err = run_cli(capsys, str(EXACT_A), "--published", "reponet-real275",
                           "--allow-mixed-protocols")
    assert code == 2 and "different datasets" in err and "wild6d" in err and "real275" in err


def test_duplicate_method_needs_names(capsys):
    code, _, err = run_cli(capsys, str(EXACT_B), str(EXACT_B))
    assert code == 2 and "appears twice" in err and "--name" in err
    code, out, _ = run_cli(capsys, str(EXACT_B), str(EXACT_B), "--name", "run1", "--name", "run2")
    assert code == 0 and "| run1 |" in out and "| run2 |" in out


def test_category_selection(capsys):
    code, out, _ = run_cli(capsys, str(EXACT_A), str(EXACT_B), "--category", "camera",
                           "--columns", "iou50,10deg10cm")
    assert code == 0
    cam_a = json.loads(EXACT_A.read_text())["metrics"]["camera"]
    _, rows = _md_rows(out)
    assert rows[0][2] == f"{cam_a['iou50']:.1f}"
    assert rows[1][3] == "–"  # null in the score file: shown as missing, not 0
    assert "category camera" in out
    # a mean-over-categories published table cannot sit beside per-category numbers ...
    code, _, err = run_cli(capsys, str(FIXED_B), "--published", "reponet-wild6d",
                           "--category", "bottle", "--layout", "custom")
    assert code == 2 and "--category mean" in err
    # ... and a bottle-only one cannot sit beside means in a flat table
    code, _, err = run_cli(capsys, "--published", "reponet-ablation-co3d", "--layout", "custom")
    assert code == 2 and "bottle only" in err
    code, out, _ = run_cli(capsys, "--published", "reponet-ablation-co3d", "--category", "bottle",
                           "--layout", "custom")
    assert code == 0 and "RePoNet (CAMERA25 + Wild6D)" in out
    # the paper layout (the default for one published table) uses the table's own category
    code, out, _ = run_cli(capsys, "--published", "reponet-ablation-co3d")
    assert code == 0 and "| ✓ |  | 47.3 |" in out
    code, _, err = run_cli(capsys, "--published", "reponet-ablation-co3d", "--category", "mug")
    assert code == 2 and "reports bottle, not mug" in err


def test_lower_is_better_for_chamfer(capsys):
    code, out, _ = run_cli(capsys, "--published", "reponet-shape-chamfer", "--layout", "custom")
    assert code == 0 and "lower is better" in out
    head, rows = _md_rows(out)
    pub = load_published("reponet-shape-chamfer")
    for j, col in enumerate(pub.metrics):
        vals = [r.values[col].value for r in pub.rows]
        for i, row in enumerate(rows):
            assert row[2 + j].startswith("**") == (vals[i] == min(vals)), (col, i)
    code, _, err = run_cli(capsys, str(REAL_NOCS), "--published", "reponet-shape-chamfer",
                           "--layout", "custom", "--columns", "mean")
    assert code == 2 and "one table" in err


def test_five_category_published_rows_are_footnoted(capsys):
    code, out, _ = run_cli(capsys, str(REAL_NOCS), "--published",
                           "reponet-ablation-training-data", "--allow-mixed-protocols",
                           "--layout", "reponet-real275")
    assert code == 0
    assert "mean over 5 categories (bottle, bowl, camera, laptop, mug), not the 6" in out


def test_escaping(tmp_path, capsys):
    d = json.loads(EXACT_A.read_text())
    d["meta"]["method"] = "my_net & co | 100%"
    p = tmp_path / "odd.json"
    p.write_text(json.dumps(d))
    _, md, _ = run_cli(capsys, str(p))
    assert r"my\_net & co \| 100%" in md
    _, tex, _ = run_cli(capsys, str(p), "--format", "latex")
    assert r"my\_net \& co | 100\%" in tex
    _, out, _ = run_cli(capsys, str(p), "--format", "csv")
    assert next(csv.DictReader(io.StringIO(out)))["method"] == "my_net & co | 100%"


def test_layout_columns_and_custom_columns(capsys):
    code, out, _ = run_cli(capsys, str(EXACT_A), "--layout", "reponet-wild6d")
    assert _md_rows(out)[0] == ["Method", "Source", "IoU50", "5°2cm", "5°5cm", "10°5cm"]
    code, _, err = run_cli(capsys, str(EXACT_A), "--layout", "reponet-wild6d",
                           "--columns", "iou25")
    assert code == 2 and "custom" in err
    code, _, err = run_cli(capsys, str(EXACT_A), "--columns", "iou50,iou51")
    assert code == 2 and "iou51" in err
    code, out, _ = run_cli(capsys, str(EXACT_A), "--columns", "10deg10cm,iou25",
                           "--decimals", "3")
    exp = json.loads(EXACT_A.read_text())["metrics"]["mean"]
    assert _md_rows(out)[1][0][2:] == [f"{exp['10deg10cm']:.3f}", f"{exp['iou25']:.3f}"]


def test_out_file(tmp_path, capsys):
    target = tmp_path / "sub" / "t.tex"
    code, out, _ = run_cli(capsys, *CASES["wild6d-exact"], "--format", "latex", "--out",
                           str(target))
    assert code == 0 and "wrote" in out
    assert target.read_text(encoding="utf-8") == (GOLDEN / "wild6d-exact.tex").read_text()


@pytest.mark.parametrize("content,field,msg", [
    ("not json", None, "invalid JSON"),
    ("[1, 2]", None, "JSON object"),
    ('{"dataset": "wild6d", "metrics": {"mean": {}}}', "protocol", "missing"),
    ('{"protocol": "exact", "dataset": "wild6d", "metrics": {}}', "metrics", "mean"),
    ('{"protocol": "exact", "dataset": "wild6d", "metrics": {"mean": {"iou50": NaN}}}',
     "metrics.mean.iou50", "NaN"),
    ('{"protocol": "exact", "dataset": "wild6d", "metrics": {"mean": {"iou50": "12"}}}',
     "metrics.mean.iou50", "finite number"),
])
def test_bad_score_files(tmp_path, capsys, content, field, msg):
    p = tmp_path / "bad.json"
    p.write_text(content)
    with pytest.raises(PosebenchError, match=msg) as err:
        load_scores(p)
    assert err.value.file == str(p) and err.value.field == field
    code, out, errtext = run_cli(capsys, str(p))
    assert code == 2 and out == "" and errtext.count("\n") == 1
    assert errtext.startswith("posebench: error: ") and "Traceback" not in errtext


def test_method_name_sources(tmp_path):
    d = json.loads(EXACT_A.read_text())
    assert load_scores(EXACT_A).method == "Baseline-A"
    del d["meta"]
    p = tmp_path / "x.json"
    p.write_text(json.dumps(d))
    assert load_scores(p).method == "Baseline-A"  # top-level "method"
    del d["method"]
    p.write_text(json.dumps(d))
    assert load_scores(p).method == "x"  # the file stem
    assert load_scores(p, name="given").method == "given"


def test_library_api_matches_cli(capsys):
    t = build_table([load_scores(EXACT_A), load_scores(EXACT_B)])
    assert render(t, "markdown") == (GOLDEN / "wild6d-exact.md").read_text(encoding="utf-8")
    with pytest.raises(PosebenchError, match="unknown format"):
        render(t, "html")


def test_headline_keys_agree_with_the_protocols():
    from posebench.protocols.base import HEADLINE
    from posebench.published import POSE_METRICS

    assert POSE_METRICS == tuple(HEADLINE)


def test_reads_what_posebench_score_writes(tmp_path, capsys):
    """End to end on a real report of the harness: table, leaderboard and curves read it."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    from posebench.leaderboard import check, make_entry, new_board
    from posebench.plots import read_curves
    from posebench.records import BoxTable, EvalSet
    from posebench.scoring import dumps, score

    rng = np.random.default_rng(3)
    cats = ("bottle", "bowl", "camera", "laptop", "mug")
    ids = [f"{c}/0001/1/{i}" for i in range(6) for c in cats]
    cat = [i.split("/")[0] for i in ids]
    n = len(ids)
    R = Rotation.random(n, random_state=3).as_matrix()
    t = np.c_[rng.uniform(-0.2, 0.2, (n, 2)), rng.uniform(0.5, 1.0, n)]
    size = rng.uniform(0.05, 0.3, (n, 3))
    gt = BoxTable.from_poses(ids, cat, R, t, size)
    dR = Rotation.from_rotvec(rng.normal(scale=np.deg2rad(5), size=(n, 3))).as_matrix()
    pred = BoxTable.from_poses(ids, cat, dR @ R, t + rng.normal(scale=0.01, size=(n, 3)),
                               size * 1.05, score=rng.uniform(size=n))
    report = score(EvalSet("wild6d", cats, sorted(set(ids)), gt, pred), "nocs-fixed",
                   meta={"method": "tiny"})
    path = tmp_path / "tiny.json"
    path.write_text(dumps(report))

    s = load_scores(path)
    assert s.method == "tiny" and s.protocol == "nocs-fixed" and s.dataset == "wild6d"
    assert set(s.categories) == set(cats)
    code, out, err = run_cli(capsys, str(path), "--published", "reponet-wild6d", "--layout",
                             "reponet-wild6d", "--format", "csv")
    assert code == 0, err
    row = next(r for r in csv.DictReader(io.StringIO(out)) if r["method"] == "tiny")
    assert float(row["iou50"]) == pytest.approx(report["metrics"]["mean"]["iou50"], abs=0.051)
    curves = read_curves(s)
    assert set(curves) == {"iou", "degree", "cm"} and "mean" in curves["iou"]
    board = new_board("wild6d", "nocs-fixed")
    board["entries"].append(make_entry(s))
    assert not any(f.failed for f in check(board, [s], 0.1))


def test_footer_names_the_published_csv_where_the_install_has_it(monkeypatch):
    """In a checkout the CSV is results/published/NAME.csv; in an installed package (no
    results/ folder) the file inside the package; a CSV given by path as given."""
    import posebench.paths as paths
    from posebench.cli.demo import site_hint

    pub = load_published("reponet-wild6d")
    assert paths.in_checkout()
    assert "(results/published/reponet-wild6d.csv)" in render(build_table([], [pub]))
    assert "make site" in site_hint()
    monkeypatch.setattr(paths, "checkout_root", lambda start=None: None)
    assert not paths.in_checkout()
    text = render(build_table([], [pub]))
    assert "(reponet-wild6d.csv in the installed package's posebench/data/published/)" in text
    assert "results/published" not in text
    assert site_hint() == "a site of other boards: `posebench site --boards DIR --out SITE`"
    assert paths.published_ref("elsewhere/mine.csv") == "elsewhere/mine.csv"
