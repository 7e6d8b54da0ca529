"""The demo runs end to end on a tiny generated split and writes what it says it writes."""
import json

import pytest

from posebench.cli._demo_impl import run_demo
from posebench.errors import PosebenchError

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "demo"
    methods = (("pca-box", "pca-box", {}), ("nocs-oracle", "nocs-oracle", {}))
    return run_demo(out, videos=1, frames=2, methods=methods, progress=False, log=lambda *a: None)


def test_outputs_exist_and_name_their_protocol(demo):
    for proto in ("exact", "nocs-fixed"):
        assert len(demo.scores[proto]) == 2
        for path in demo.scores[proto]:
            rep = json.loads(path.read_text())
            assert rep["protocol"] == proto and rep["dataset"] == "synth"
            assert rep["predictions_sha256"].startswith("sha256:")
        table = (demo.out / f"table-{proto}.md").read_text()
        assert f"Protocol: {proto} for every row" in table
        assert "pca-box" in table and "nocs-oracle" in table
    pngs = [p for p in demo.plots if p.suffix == ".png"]
    assert pngs and all(p.stat().st_size > 5000 for p in pngs)
    assert json.loads((demo.out / "demo.json").read_text())["methods"] == ["pca-box", "nocs-oracle"]


def test_oracle_is_perfect_under_exact(demo):
    oracle = [p for p in demo.scores["exact"] if p.name.startswith("nocs-oracle")][0]
    mean = json.loads(oracle.read_text())["metrics"]["mean"]
    assert min(mean.values()) > 99.0, mean


def test_refuses_to_replace_a_foreign_folder(tmp_path):
    (tmp_path / "precious.txt").write_text("keep me")
    with pytest.raises(PosebenchError, match="not a posebench demo folder"):
        run_demo(tmp_path, videos=1, frames=1, progress=False, log=lambda *a: None)
    assert (tmp_path / "precious.txt").read_text() == "keep me"


def test_shape_table(demo):
    # the first protocol's score files carry the shape metrics; methods without shapes show "–"
    rep = json.loads(demo.scores["exact"][0].read_text())
    assert rep["shape"]["available"] and rep["shape"]["protocol"] == "exact"
    assert "shape" not in json.loads(demo.scores["nocs-fixed"][0].read_text())
    text = (demo.out / "table-shape.md").read_text()
    assert text.strip() == demo.shape_table.strip()
    rows = [line for line in text.splitlines() if line.startswith("| pca-box")]
    assert len(rows) == 1 and rows[0].startswith("| pca-box | 0 | – |")


def test_scores_carry_the_breakdown_and_the_site_shows_it_with_thumbnails(demo, tmp_path):
    import re

    from posebench.tools.site.build import site_from_scores

    for proto in ("exact", "nocs-fixed"):
        for path in demo.scores[proto]:
            rep = json.loads(path.read_text())
            bd = rep["breakdown"]
            assert bd["protocol"] == proto
            n_gt = sum(v["gt"] for k, v in rep["breakdown"]["categories"].items() if k != "total")
            assert n_gt == bd["categories"]["total"]["gt"] > 0
    # per method and protocol, the worst frames of every category (2 each at most), PNG + JPEG
    cats = json.loads(demo.scores["exact"][0].read_text())["breakdown"]["category_names"]
    assert len(demo.thumbnails) == 4   # 2 methods x 2 protocols
    for (dataset, proto, method), pics in demo.thumbnails.items():
        assert dataset == "synth"
        per_cat = {c: sum(1 for cap, _, _ in pics if cap.startswith(c + ":")) for c in cats}
        assert all(1 <= n <= 2 for n in per_cat.values()), per_cat
        for _, png, jpg in pics:
            assert png[:8] == b"\x89PNG\r\n\x1a\n" and jpg[:3] == b"\xff\xd8\xff"
    site = site_from_scores([p for v in demo.scores.values() for p in v], tmp_path / "site",
                            boards_dir=tmp_path / "boards", log=lambda *a: None,
                            thumbnails=demo.thumbnails)
    assert site.counts["breakdowns"] == site.counts["entries"] == 4
    assert site.counts["thumbnails"] == sum(len(v) for v in demo.thumbnails.values())
    for p in site.pages:
        for e in p.entries:
            html = (tmp_path / "site" / e.href).read_text(encoding="utf-8")
            assert 'id="breakdown"' in html and "Worst frames" in html
            full = re.findall(r'<a class="full" href="([^"]+)"', html)
            assert len(full) == len(e.thumbnails)
            assert all((tmp_path / "site" / "methods" / f).is_file() for f in full)
