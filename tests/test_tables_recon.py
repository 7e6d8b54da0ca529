"""``posebench table --layout reponet-recon``: the paper's Table 8 from the published CSV, exactly
as printed, with scored rows from ``posebench score --shape`` files."""
from __future__ import annotations

import csv
import json
import re

import pytest

from posebench.cli import main
from posebench.errors import PosebenchError
from posebench.paths import published_dir
from posebench.published import load_published
from posebench.tables import build_table, load_scores, render

CATS = ("bottle", "bowl", "camera", "can", "laptop", "mug")


def published_cells():
    """The CSV's cells, read with the csv module (independent of posebench.published)."""
    with open(published_dir() / "reponet-shape-chamfer.csv", newline="", encoding="utf-8") as f:
        return {r["method"]: r for r in csv.DictReader(f)}


def md_rows(text):
    out = {}
    for line in text.splitlines():
        if line.startswith("| ") and not line.startswith("| Method") and "---" not in line:
            cells = [c.strip() for c in line.strip("|").split("|")]
            out[re.sub(r"\[\^\w+\]", "", cells[0]).strip()] = cells
    return out


def score_file(tmp_path, name, values, protocol="exact", with_shape=True):
    metrics = {c: {"iou50": 50.0} for c in CATS}
    metrics["mean"] = {"iou50": 50.0}
    data = {"posebench_version": "0.1.0", "protocol": protocol, "protocol_version": "1",
            "dataset": "real275", "metrics": metrics, "meta": {"method": name}}
    if with_shape:
        sm = {c: {"chamfer_nocs_x1e3": v, "fscore_1cm": 50.0} for c, v in zip(CATS, values)}
        sm["mean"] = {"chamfer_nocs_x1e3": None if None in values else sum(values) / 6}
        data["shape"] = {"available": True, "metrics": sm}
    p = tmp_path / f"{name}.json"
    p.write_text(json.dumps(data))
    return p


def test_published_table8_renders_exactly_as_printed():
    t = build_table([], [load_published("reponet-shape-chamfer")], layout="reponet-recon")
    text = render(t, "markdown")
    rows = md_rows(text)
    pub = published_cells()
    assert list(rows) == list(pub)  # the paper's row order
    for method, r in pub.items():
        want = [r[c] for c in CATS + ("mean",)]
        got = [x.strip("*") for x in rows[method][2:]]
        assert got == want, method
    # the paper's bold: CASS everywhere but laptop, RePoNet-sup on laptop
    bold = {(m, c) for m, cells in rows.items() for c, x in zip(CATS + ("mean",), cells[2:])
            if x.startswith("**")}
    assert bold == {("CASS", c) for c in CATS + ("mean",) if c != "laptop"} | \
        {("RePoNet-sup", "laptop")}
    assert "lower is better" in text and "Chamfer distance (x1e-3)" in text
    tex = render(t, "latex")
    assert r"\textbf{0.75}" in tex and "2.44" in tex and "1.01" in tex
    assert "3.44,1.21,8.89,1.56,2.91,1.02,3.17" in render(t, "csv")


def test_scored_rows_next_to_the_published(tmp_path):
    p = score_file(tmp_path, "mine", [0.5, 0.25, 1.0, 0.125, 2.0, 0.3])
    s = load_scores(p)
    with pytest.raises(PosebenchError, match="different protocols"):
        build_table([s], [load_published("reponet-shape-chamfer")], layout="reponet-recon")
    t = build_table([s], [load_published("reponet-shape-chamfer")], layout="reponet-recon",
                    allow_mixed_protocols=True, decimals=2)
    rows = md_rows(render(t, "markdown"))
    mine = [x.strip("*") for x in rows["mine"][2:]]
    assert mine[:6] == ["0.50", "0.25", "1.00", "0.12", "2.00", "0.30"]
    assert mine[6] == f"{(0.5 + 0.25 + 1 + 0.125 + 2 + 0.3) / 6:.2f}"
    pub = published_cells()
    for method, r in pub.items():  # published cells unchanged by the scored row
        assert [x.strip("*") for x in rows[method][2:9]] == [r[c] for c in CATS + ("mean",)]
    assert rows["mine"][2].startswith("**0.50")  # best bottle now (lower is better)
    # a scored-only table needs no flag
    t2 = build_table([s], [], layout="reponet-recon", decimals=3)
    assert "0.125" in render(t2, "markdown")


def test_null_and_missing_shape(tmp_path):
    p = score_file(tmp_path, "partial", [0.5, None, 1.0, 0.1, 2.0, 0.3])
    t = build_table([load_scores(p)], [], layout="reponet-recon", decimals=2)
    cells = md_rows(render(t, "markdown"))["partial"]
    assert cells[3] == "–" and cells[8] == "–"
    q = score_file(tmp_path, "noshape", [0] * 6, with_shape=False)
    with pytest.raises(PosebenchError, match=r"field 'shape'.*score --shape"):
        build_table([load_scores(q)], [], layout="reponet-recon")


def test_cli(tmp_path, capsys):
    p = score_file(tmp_path, "cli", [1.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    code = main(["table", str(p), "--published", "reponet-shape-chamfer", "--layout",
                 "reponet-recon", "--allow-mixed-protocols"])
    out = capsys.readouterr().out
    assert code == 0
    rows = md_rows(out)
    assert [x.strip("*") for x in rows["cli"][2:]][:2] == ["1.00", "1.00"]  # 2 decimals
    assert rows["Shape-Prior"][2] == "3.44"
