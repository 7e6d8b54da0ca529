"""``posebench plot``: figures are written and show the data (checked on the pixels).

Oracle for the content: a method whose AP is 0 at every threshold and one whose AP is 100 are
drawn in their own colours, the first low in each panel and the second high; a colour that
belongs to no plotted method does not appear.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from posebench.cli import main
from posebench.errors import PosebenchError
from posebench.plots import COLORS, read_curves, plot_scores
from posebench.tables import load_scores

SCORES = Path(__file__).resolve().parent / "data" / "tables" / "scores"
A = SCORES / "wild6d-exact-baseline-a.json"
B = SCORES / "wild6d-exact-reponet.json"
FIXED = SCORES / "wild6d-nocs-fixed-reponet.json"


def _rgb(hexcolor):
    return np.array([int(hexcolor[i:i + 2], 16) for i in (1, 3, 5)], dtype=float)


def colour_mask(png: Path, hexcolor: str, tol: float = 40.0) -> np.ndarray:
    img = np.asarray(Image.open(png).convert("RGB"), dtype=float)
    return np.linalg.norm(img - _rgb(hexcolor), axis=-1) < tol


def constant_scores(tmp_path, name, value):
    """A copy of fixture A whose every AP curve is ``value``."""
    d = json.loads(A.read_text())
    d["meta"]["method"] = d["method"] = name
    for fam, body in d["curves"]["ap"].items():
        for cat in body:
            body[cat] = [value] * len(body[cat])
    p = tmp_path / f"{name}.json"
    p.write_text(json.dumps(d))
    return p


def test_cli_writes_png_and_pdf_for_every_family(tmp_path, capsys):
    out = tmp_path / "figs"
    assert main(["plot", str(A), str(B), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    names = sorted(p.name for p in out.iterdir())
    stems = ("ap-vs-iou", "ap-vs-rotation", "ap-vs-translation", "ap-overview-mean")
    assert names == sorted(f"{s}.{e}" for s in stems for e in ("png", "pdf"))
    assert "no confidence intervals" in printed
    for stem in stems:
        pdf = (out / f"{stem}.pdf").read_bytes()
        assert pdf.startswith(b"%PDF") and b"%%EOF" in pdf[-64:] and len(pdf) > 5000
        img = Image.open(out / f"{stem}.png")
        assert img.width > 600 and img.height > 300
        # both methods' lines are drawn (well beyond the legend's short samples)
        for colour in COLORS[:2]:
            assert colour_mask(out / f"{stem}.png", colour).sum() > 400, (stem, colour)
        assert colour_mask(out / f"{stem}.png", COLORS[2]).sum() < 20  # no third method


def test_curves_are_drawn_where_the_data_says(tmp_path):
    zero = load_scores(constant_scores(tmp_path, "Zero", 0.0))
    full = load_scores(constant_scores(tmp_path, "Full", 100.0))
    files = plot_scores([zero, full], tmp_path / "f", formats=("png",))
    png = next(p for p in files if p.name == "ap-overview-mean.png")
    h = np.asarray(Image.open(png)).shape[0]
    body = slice(0, int(0.85 * h))  # above the legend
    y0 = np.nonzero(colour_mask(png, COLORS[0])[body])[0]
    y1 = np.nonzero(colour_mask(png, COLORS[1])[body])[0]
    assert y0.size > 300 and y1.size > 300
    # image rows grow downwards: AP 0 is drawn far below AP 100
    assert np.median(y0) - np.median(y1) > 0.4 * h


def test_one_method_one_colour(tmp_path):
    files = plot_scores([load_scores(B)], tmp_path, formats=("png",))
    png = next(p for p in files if p.name == "ap-vs-iou.png")
    assert colour_mask(png, COLORS[0]).sum() > 400
    assert colour_mask(png, COLORS[1]).sum() < 20


def test_accuracy_curves(tmp_path):
    files = plot_scores([load_scores(A)], tmp_path, kind="acc", formats=("png",))
    assert sorted(p.name for p in files) == ["accuracy-overview-mean.png", "accuracy-vs-iou.png",
                                             "accuracy-vs-rotation.png",
                                             "accuracy-vs-translation.png"]


def test_read_curves_drops_the_unbounded_threshold():
    c = read_curves(load_scores(A))
    raw = json.loads(A.read_text())["curves"]
    assert c["degree"]["thresholds"] == raw["thresholds"]["degree"][:-1]  # 360 dropped
    assert c["cm"]["thresholds"][-1] == 10.0  # 100 cm dropped
    assert c["iou"]["thresholds"] == raw["thresholds"]["iou"]  # nothing dropped
    assert c["degree"]["mean"] == raw["ap"]["degree"]["mean"][:-1]
    assert set(c["iou"]) == {"thresholds", "bottle", "bowl", "camera", "laptop", "mug", "mean"}


def _broken(tmp_path, fn):
    d = json.loads(A.read_text())
    fn(d)
    p = tmp_path / "broken.json"
    p.write_text(json.dumps(d))
    return load_scores(p)


@pytest.mark.parametrize("fn,field", [
    (lambda d: d["curves"]["ap"]["iou"]["mug"].pop(), "curves.ap.iou.mug"),
    (lambda d: d["curves"]["thresholds"]["cm"].reverse(), "curves.thresholds.cm"),
    (lambda d: d["curves"]["ap"]["degree"].update(mean="x"), "curves.ap.degree.mean"),
    (lambda d: d["curves"]["ap"]["degree"]["bowl"].__setitem__(2, True),
     "curves.ap.degree.bowl"),
])
def test_malformed_curves(tmp_path, fn, field):
    with pytest.raises(PosebenchError) as err:
        read_curves(_broken(tmp_path, fn))
    assert err.value.field == field


def test_refusals(tmp_path, capsys):
    nocurves = _broken(tmp_path, lambda d: d.pop("curves"))
    with pytest.raises(PosebenchError, match="no ap curves"):
        plot_scores([nocurves], tmp_path / "x")
    code = main(["plot", str(A), str(FIXED), "--out", str(tmp_path / "y")])
    err = capsys.readouterr().err
    assert code == 2 and "different protocols" in err and err.count("\n") == 1
    assert not (tmp_path / "y").exists()
    other = _broken(tmp_path, lambda d: d.update(dataset="real275"))
    with pytest.raises(PosebenchError, match="different datasets"):
        plot_scores([load_scores(A), other], tmp_path / "z")
    with pytest.raises(PosebenchError, match="appears twice"):
        plot_scores([load_scores(A), load_scores(A)], tmp_path / "z")
    with pytest.raises(PosebenchError, match="image format"):
        plot_scores([load_scores(A)], tmp_path / "z", formats=("gif",))


def test_mixed_protocols_when_allowed(tmp_path):
    files = plot_scores([load_scores(A), load_scores(FIXED)], tmp_path, formats=("png",),
                        allow_mixed_protocols=True)
    png = next(p for p in files if p.name == "ap-overview-mean.png")
    assert colour_mask(png, COLORS[0]).sum() > 300 and colour_mask(png, COLORS[1]).sum() > 300


def test_pdf_embeds_truetype_fonts_never_type3(tmp_path):
    files = plot_scores([load_scores(A), load_scores(B)], tmp_path, formats=("pdf",))
    for f in files:
        pdf = f.read_bytes()
        assert b"/Type3" not in pdf, f.name
        assert b"/CIDFontType2" in pdf or b"/TrueType" in pdf, f.name   # Type 42 embedded


def test_identical_curves_stay_visible_by_dashes_and_markers(tmp_path):
    one = load_scores(constant_scores(tmp_path, "One", 100.0))
    two = load_scores(constant_scores(tmp_path, "Two", 100.0))
    files = plot_scores([one, two], tmp_path / "f", formats=("png",))
    png = next(p for p in files if p.name == "ap-vs-iou.png")
    h = np.asarray(Image.open(png)).shape[0]
    body = slice(0, int(0.85 * h))
    # the second method is drawn on top of the first, yet the first still shows (in the gaps
    # of the second's dashes and at its own markers)
    assert colour_mask(png, COLORS[0])[body].sum() > 200
    assert colour_mask(png, COLORS[1])[body].sum() > 200
    from posebench.plots import _style

    assert len({(_style(i)["linestyle"], _style(i)["marker"]) for i in range(4)}) == 4


def test_headline_thresholds_and_rotation_axis(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    import posebench.plots as plots

    seen = []
    monkeypatch.setattr(plots, "_save", lambda fig, stem, formats, dpi:
                        seen.append((stem.name, fig)) or [stem])
    plot_scores([load_scores(A)], tmp_path, formats=("png",))
    figs = dict(seen)
    assert set(figs) == {"ap-vs-iou", "ap-vs-rotation", "ap-vs-translation", "ap-overview-mean"}
    for stem, fam in (("ap-vs-iou", "iou"), ("ap-vs-rotation", "degree"),
                      ("ap-vs-translation", "cm")):
        ax = figs[stem].axes[0]
        vlines = sorted(ln.get_xdata()[0] for ln in ax.get_lines()
                        if ln.get_linestyle() == ":" and ln.get_color() == "0.55")
        assert vlines == list(plots.HEADLINE_LINES[fam]), stem
    assert figs["ap-vs-rotation"].axes[0].get_xlim() == (0.0, 20.0)
    seen.clear()
    plot_scores([load_scores(A)], tmp_path, formats=("png",), degree_max=None)
    assert dict(seen)["ap-vs-rotation"].axes[0].get_xlim()[1] >= 60
    assert isinstance(figs["ap-vs-iou"], Figure)


def test_cli_degree_max(tmp_path):
    assert main(["plot", str(A), "--out", str(tmp_path / "a"), "--formats", "png",
                 "--degree-max", "45"]) == 0
    assert (tmp_path / "a" / "ap-vs-rotation.png").is_file()
    assert main(["plot", str(A), "--out", str(tmp_path / "b"), "--degree-max", "-1"]) == 2
