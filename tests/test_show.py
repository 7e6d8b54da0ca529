"""posebench show: box projection and clipping (against a dense-sampling oracle), the drawn pixels,
the symmetric equivalent, a frame without GT, the command end to end on tiny generated data and its
one-line errors."""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from posebench.tools.show.draw import FP_COLOUR, GT_COLOUR, PRED_COLOUR, Box, draw_frame
from posebench.tools.show.geometry import (NEAR, box_corners, box_segments, clip_near,
                                           clip_rect, project_points, symmetric_equivalent)

K = np.array([[200.0, 0.0, 80.0], [0.0, 200.0, 60.0], [0.0, 0.0, 1.0]])
W, H = 160, 120


def _rot(axis, deg):
    from metrics.symmetry import axis_rotation

    return axis_rotation(axis, np.radians(deg))


def _oracle_pixels(R, t, size, near=NEAR, n=4000):
    """Dense samples along the 12 edges, kept where z >= near, projected, kept inside."""
    C = box_corners(R, t, size)
    pts = []
    for i in range(8):
        for j in range(i + 1, 8):
            if bin(i ^ j).count("1") != 1:
                continue
            s = np.linspace(0.0, 1.0, n)[:, None]
            P = C[i] * (1 - s) + C[j] * s
            P = P[P[:, 2] >= near]
            if len(P):
                uv = project_points(P, K)
                pts.append(uv)
    uv = np.concatenate(pts) if pts else np.zeros((0, 2))
    inside = (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
    return uv[inside]


def _drawn(R, t, size, colour=GT_COLOUR):
    img = draw_frame(np.zeros((H, W, 3), np.uint8), K,
                     [Box(R, t, size, colour, axes=False)], line_width=1)
    a = np.asarray(img)
    ys, xs = np.nonzero(np.all(a == np.array(colour, np.uint8), axis=2))
    other = np.any(a != 0, axis=2) & ~np.all(a == np.array(colour, np.uint8), axis=2)
    return np.stack([xs, ys], 1).astype(float), a, other


def _nearest(a, b):
    """For each point of a, the distance to the nearest point of b."""
    if len(a) == 0:
        return np.zeros(0)
    d = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1))
    return d.min(1)


def test_known_box_pixels_at_projected_corners_and_nowhere_else():
    R, t, size = _rot(1, 30) @ _rot(0, 20), np.array([0.02, -0.01, 0.6]), np.array([.2, .15, .1])
    px, a, other = _drawn(R, t, size)
    corners = project_points(box_corners(R, t, size), K)
    assert np.all((corners >= 0) & (corners <= [W - 1, H - 1]))
    for u, v in corners:   # a drawn pixel at (within one pixel of) every projected corner
        win = a[int(round(v)) - 1:int(round(v)) + 2, int(round(u)) - 1:int(round(u)) + 2]
        assert np.all(win == np.array(GT_COLOUR, np.uint8), axis=2).any(), (u, v)
    oracle = _oracle_pixels(R, t, size)
    assert _nearest(px, oracle).max() <= 2.0      # nothing drawn away from the edges
    assert _nearest(oracle[::20], px).max() <= 2.0   # every edge drawn
    assert not other.any()
    # a pixel far from every edge stays black
    far = np.array([[2.0, 2.0], [W - 3.0, H - 3.0]])
    assert _nearest(far, oracle).min() > 10
    assert np.all(a[2, 2] == 0) and np.all(a[H - 3, W - 3] == 0)


def test_box_half_behind_the_camera_is_clipped_at_the_near_plane():
    R, t, size = _rot(1, 25), np.array([0.0, 0.0, 0.0]), np.array([0.3, 0.2, 0.4])
    C = box_corners(R, t, size)
    assert (C[:, 2] < 0).any() and (C[:, 2] > 0).any()
    segs = box_segments(R, t, size, K, W, H)
    assert segs, "the visible half is drawn"
    for s in segs:
        assert all(np.isfinite(s[:4])) and 0 <= min(s[0], s[2]) and max(s[0], s[2]) <= W - 1
        assert 0 <= min(s[1], s[3]) and max(s[1], s[3]) <= H - 1
        assert s.depth >= NEAR
    depths = [s.depth for s in segs]
    assert depths == sorted(depths, reverse=True)   # far to near
    px, _, _ = _drawn(R, t, size)
    oracle = _oracle_pixels(R, t, size)
    assert len(px) and len(oracle)
    assert _nearest(px, oracle).max() <= 2.0
    # a box wholly behind draws nothing
    assert box_segments(R, np.array([0.0, 0.0, -1.0]), size, K, W, H) == []


def test_clip_helpers():
    assert clip_near([0, 0, -1.0], [0, 0, -0.5]) is None
    a, b = clip_near([0, 0, -1.0], [0, 0, 1.0], near=0.5)
    assert a[2] == 0.5 and b[2] == 1.0
    assert clip_rect(-10, 5, 200, 5, 100, 50) == pytest.approx((0.0, 5.0, 99.0, 5.0))
    assert clip_rect(-10, -5, -1, -20, 100, 50) is None


@pytest.mark.parametrize("label", ["none", "y", "y+flip", "z:2", "box", "any", "x"])
def test_symmetric_equivalent_attains_the_rotation_error(label):
    from metrics import rotation_error_deg
    from metrics.rotation import rotmat_geodesic_distance
    from metrics.symmetry import parse
    from posebench.testing.workloads import random_rotation

    rng = np.random.default_rng(3)
    sym = parse(label)
    for _ in range(20):
        Rp, Rg = random_rotation(rng), random_rotation(rng)
        Q = symmetric_equivalent(Rp, Rg, label)
        err = float(rotation_error_deg(Rp, Rg, symmetry=label))
        got = float(np.degrees(rotmat_geodesic_distance(Q, Rg)))
        assert got == pytest.approx(err, abs=1e-6)
        assert sym.contains(Rp.T @ Q, tol=1e-6)   # the same object, turned by its symmetry
    if label == "none":
        assert np.array_equal(symmetric_equivalent(Rp, Rg, label), Rp)


def _evalset(gt_frames, pred_rows):
    from posebench.records import BoxTable, EvalSet

    def table(rows):
        rows = list(rows)
        return BoxTable.from_poses([r[0] for r in rows], [r[1] for r in rows],
                                   np.array([r[2] for r in rows]).reshape(-1, 3, 3),
                                   np.array([r[3] for r in rows]).reshape(-1, 3),
                                   np.array([r[4] for r in rows]).reshape(-1, 3),
                                   score=np.array([r[5] for r in rows], dtype=float))
    frames = sorted({r[0] for r in gt_frames} | {r[0] for r in pred_rows})
    return EvalSet(dataset="real275", categories=("bottle", "mug"), frames=frames,
                   gt=table(gt_frames), pred=table(pred_rows))


def test_frame_without_gt_draws_false_positive_and_says_so():
    from posebench.scoring.matched import matched_objects
    from posebench.tools.show.pipeline import frame_objects, render_frame

    I3, sz = np.eye(3), [0.1, 0.2, 0.1]
    es = _evalset([("scene_1/0000", "bottle", I3, [0, 0, 0.6], sz, 1.0)],
                  [("scene_1/0000", "bottle", _rot(0, 10), [0.005, 0, 0.6], sz, 0.9),
                   ("scene_1/0001", "mug", I3, [0.0, 0.0, 0.5], sz, 0.8)])
    m = matched_objects(es, "exact")
    fo = frame_objects(m)
    assert fo["scene_1/0001"].gt == [] and len(fo["scene_1/0001"].pred) == 1
    assert m.pred_gt.tolist().count(-1) == 1
    img, counts = render_frame(np.zeros((H, W, 3), np.uint8), K, m, fo["scene_1/0001"], "exact")
    assert counts == {"matched": 0, "missed": 0, "false_positive": 1, "outside": 0}
    a = np.asarray(img)
    assert np.all(a == np.array(FP_COLOUR, np.uint8), axis=2).sum() > 20
    assert not np.all(a == np.array(GT_COLOUR, np.uint8), axis=2).any()
    img, counts = render_frame(np.zeros((H, W, 3), np.uint8), K, m, fo["scene_1/0000"], "exact")
    assert counts == {"matched": 1, "missed": 0, "false_positive": 0, "outside": 0}
    a = np.asarray(img)
    assert np.all(a == np.array(PRED_COLOUR, np.uint8), axis=2).sum() > 20
    i = int(np.flatnonzero(m.pred_gt >= 0)[0])
    assert m.deg[i] == pytest.approx(10.0, abs=1e-9) and m.cm[i] == pytest.approx(0.5)


# ----- the command on tiny generated data ------------------------------------------------------
@pytest.fixture(scope="module")
def synth_case(tmp_path_factory):
    """A generated synth test set and predictions: the GT turned 20 deg about x, one GT left
    out (missed), one false positive."""
    from posebench.datasets import get_dataset
    from posebench.formats.predictions import write_predictions
    from posebench.tools.synth.generate import generate

    base = tmp_path_factory.mktemp("show")
    generate(base / "gen", progress=False, preset="wild", videos=1, frames=2, seed=5,
             image_size=(120, 160))
    root = base / "gen" / "test_set"
    gt = get_dataset("synth").load_gt(root).gt
    n = len(gt)
    assert n >= 3
    keep = np.arange(1, n)
    R = gt.R[keep] @ _rot(0, 20)
    ids = list(gt.image_id[keep]) + [gt.image_id[0]]
    cats = list(gt.category[keep]) + [gt.category[0]]
    Rs = np.concatenate([R, np.eye(3)[None]])
    ts = np.concatenate([gt.t[keep], [[3.0, 0.0, 1.0]]])   # far right of the image
    sizes = np.concatenate([gt.size[keep], [[0.05, 0.05, 0.05]]])
    write_predictions(base / "preds", {"image_id": np.array(ids, object),
                                       "category": np.array(cats, object),
                                       "score": np.linspace(0.9, 0.5, len(ids)),
                                       "R": Rs, "t": ts, "size": sizes},
                      meta={"method": "turned", "dataset": "synth"})
    return root, base / "preds", gt


def _run(args, capsys):
    from posebench.cli import main

    code = main(args)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_show_worst_rotation_sheet_and_video(synth_case, tmp_path, capsys):
    from PIL import Image

    root, preds, gt = synth_case
    out = tmp_path / "w"
    code, text, err = _run(["show", str(preds), "--dataset", "synth", "--data-root", str(root),
                            "--out", str(out), "--worst", "2", "--by", "rotation", "--sheet"],
                           capsys)
    assert code == 0, err
    pngs = sorted(p.name for p in out.glob("0*.png"))
    assert len(pngs) == 2 and pngs[0].startswith("001_")
    assert "2 frame pictures" in text
    sheets = sorted(p.name for p in out.glob("sheet_*.png"))
    assert sheets
    im = np.asarray(Image.open(out / pngs[0]).convert("RGB"))
    assert im.shape[:2] == (160, 120)   # the frame itself: image_size is (width, height)
    assert np.all(im == np.array(PRED_COLOUR, np.uint8), axis=2).sum() > 10
    # missed GT and false positive
    out2 = tmp_path / "m"
    code, text, err = _run(["show", str(preds), "--dataset", "synth", "--data-root", str(root),
                            "--out", str(out2), "--frames", str(gt.image_id[0])], capsys)
    assert code == 0, err
    assert "1 missed GT" in text and "1 false positive drawn" in text
    assert "1 of the boxes wholly outside the image" in text   # the false positive, 3 m to the right
    # a video: every frame and a GIF
    from posebench.datasets import get_dataset

    video = get_dataset("synth").unit_of(str(gt.image_id[0]))[0]
    out3 = tmp_path / "v"
    code, text, err = _run(["show", str(preds), "--dataset", "synth", "--data-root", str(root),
                            "--out", str(out3), "--video", video], capsys)
    assert code == 0, err
    gifs = list(out3.glob("*.gif"))
    assert len(gifs) == 1
    g = Image.open(gifs[0])
    assert g.n_frames == len(list(out3.glob("*.png"))) >= 2


@pytest.mark.parametrize("extra, msg", [
    ([], "exactly one of --frames"),
    (["--sample", "2", "--worst", "2"], "exactly one of --frames"),
    (["--frames", "nosuch/0001/1/0"], "not an evaluation frame"),
    (["--frames", "garbage"], "--frames"),
    (["--video", "nosuch/1/1"], "--video: no evaluation frame"),
    (["--worst", "0"], "--worst must be a positive number"),
    (["--sample", "0"], "--sample must be a positive number"),
    (["--worst", "2", "--protocol", "nosuch"], "nosuch"),
])
def test_bad_input_one_line(synth_case, tmp_path, capsys, extra, msg):
    root, preds, _ = synth_case
    code, text, err = _run(["show", str(preds), "--dataset", "synth", "--data-root", str(root),
                            "--out", str(tmp_path / "o"), *extra], capsys)
    assert code == 2
    assert err.startswith("posebench: error:") and err.count("\n") == 1 and msg in err, err
    assert "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_missing_images_and_dataset_without_images(synth_case, tmp_path, capsys, monkeypatch):
    root, preds, gt = synth_case
    shutil.copytree(root.parent, tmp_path / "gen")
    copy = tmp_path / "gen" / root.name
    for p in copy.rglob("images/*.jpg"):
        p.unlink()
    code, text, err = _run(["show", str(preds), "--dataset", "synth", "--data-root", str(copy),
                            "--out", str(tmp_path / "o"), "--sample", "1"], capsys)
    assert code == 2 and err.count("\n") == 1 and "no RGB image" in err, err
    # a dataset posebench reads no RGB images of (every built-in one has a reader today)
    from posebench.datasets import rgb as rgb_mod

    monkeypatch.setattr(rgb_mod, "rgb_reader", lambda dataset, data_root: None)
    code, text, err = _run(["show", str(preds), "--dataset", "synth", "--data-root",
                            str(root), "--out", str(tmp_path / "o2"), "--sample", "1"],
                           capsys)
    assert code == 2 and err.count("\n") == 1 and "no RGB images" in err, err


# ----- the RGB readers of the other layouts ----------------------------------------------------
def _write_png(path, w=6, h=4, value=(10, 20, 30)):
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    Image.new("RGB", (w, h), value).save(path)


def test_rgb_reader_shape_prior_layouts(tmp_path):
    from posebench.datasets import get_dataset
    from posebench.datasets.nocs_train import CAMERA_K, REAL_K
    from posebench.datasets.rgb import rgb_reader

    _write_png(tmp_path / "Real" / "test" / "scene_1" / "0003_color.png")
    _write_png(tmp_path / "CAMERA" / "val" / "00002" / "0001_color.png", value=(1, 2, 3))
    rgb, K = rgb_reader(get_dataset("real275"), tmp_path)("scene_1/0003")
    assert rgb.shape == (4, 6, 3) and tuple(rgb[0, 0]) == (10, 20, 30)
    assert np.array_equal(K, REAL_K)
    rgb, K = rgb_reader(get_dataset("camera25"), tmp_path)("00002/0001")
    assert tuple(rgb[1, 1]) == (1, 2, 3) and np.array_equal(K, CAMERA_K)
    from posebench.errors import PosebenchError

    with pytest.raises(PosebenchError, match="0004_color.png"):
        rgb_reader(get_dataset("real275"), tmp_path)("scene_1/0004")


def test_rgb_reader_omni6dpose_and_redwood75(tmp_path):
    import _omni6dpose_fixture as omni
    import _redwood75_fixture as red

    from posebench.datasets import get_dataset
    from posebench.datasets.rgb import rgb_reader

    root = omni.write_root(tmp_path / "omni")
    ds = get_dataset("omni6dpose")
    fid = ds.canonical_image_id("000001/0002")
    rgb, K = rgb_reader(ds, root)(fid)
    assert rgb.ndim == 3 and rgb.shape[2] == 3
    i = omni.INTRINSICS
    assert np.array_equal(K, [[i["fx"], 0, i["cx"]], [0, i["fy"], i["cy"]], [0, 0, 1]])

    smp = red.samples()
    data = red.write_layout(tmp_path / "red", smp)
    ds = get_dataset("redwood75")
    refs = {r.image_id: r for r in ds.frame_refs(data)[0]}
    ref = next(iter(refs.values()))
    _write_png(ref.path("rgb"), value=(7, 8, 9))
    rgb, K = rgb_reader(ds, data)(ref.image_id)
    assert np.abs(rgb[0, 0].astype(int) - [7, 8, 9]).max() <= 3   # a JPEG file
    assert K[0, 0] == 525.0


# ----- the site's method pages ---------------------------------------------------------------
def test_site_method_pages_show_the_thumbnails_they_are_given(tmp_path):
    import io
    import re

    from PIL import Image
    from site_boards import make_boards  # tests/site_boards.py

    from posebench.tools.site.build import build_site

    boards, _ = make_boards(tmp_path)
    buf = io.BytesIO()
    Image.new("RGB", (8, 6), (1, 2, 3)).save(buf, format="PNG")
    png = buf.getvalue()
    asked = []

    def pictures(dataset, protocol, method):
        asked.append((dataset, protocol, method))
        return [("mug: 12.0 deg <worst>", png)] if len(asked) == 1 else []

    site = build_site(tmp_path / "out", boards_dir=boards, published=[], log=lambda *a: None,
                      thumbnails=pictures)
    assert asked, "called for the scored entries"
    scored = [(p, e) for p in site.pages for e in p.entries if e.source == "scored"]
    assert len(asked) == len(scored)
    with_pics = [e for _, e in scored if e.thumbnails]
    assert len(with_pics) == 1
    e = with_pics[0]
    html = (tmp_path / "out" / e.href).read_text(encoding="utf-8")
    src = re.findall(r'<img src="(thumbs/[^"]+\.png)"', html)
    assert len(src) == 1 and "Worst frames" in html
    assert "mug: 12.0 deg &lt;worst&gt;" in html and "<worst>" not in html   # escaped
    assert (tmp_path / "out" / "methods" / src[0]).read_bytes() == png
    others = [x for _, x in scored if x is not e]
    assert others and all("Worst frames" not in (tmp_path / "out" / x.href).read_text("utf-8")
                          for x in others)


def test_site_thumbnails_needs_a_data_root(tmp_path, capsys):
    from site_boards import make_boards  # tests/site_boards.py

    boards, _ = make_boards(tmp_path)
    code, text, err = _run(["site", "--boards", str(boards), "--out", str(tmp_path / "s"),
                            "--thumbnails", str(tmp_path)], capsys)
    assert code == 2 and err.count("\n") == 1 and "--thumbnails needs --data-root" in err, err


def test_worst_thumbnails_one_per_category(synth_case):
    import io

    from PIL import Image

    from posebench.tools.show.pipeline import worst_thumbnails

    root, preds, gt = synth_case
    pics = worst_thumbnails(preds, "synth", root, "exact", width=60)
    cats = sorted({str(c) for c in gt.category})
    assert sorted(c.split(":")[0] for c, _ in pics) == cats   # one per category
    for caption, data in pics:
        im = Image.open(io.BytesIO(data))
        assert im.width == 60 and ("deg" in caption or "missed" in caption)
    assert any("20.0 deg" in c for c, _ in pics)   # every prediction is turned 20 deg


def test_worst_frame_pictures_full_size_and_a_few_per_category(synth_case):
    import io

    from PIL import Image

    from posebench.datasets import load_eval_set
    from posebench.errors import PosebenchError
    from posebench.tools.show.pipeline import worst_frame_pictures

    root, preds, gt = synth_case
    evalset = load_eval_set("synth", preds, data_root=root)
    one = worst_frame_pictures(evalset, "exact", root, width=60)
    two = worst_frame_pictures(evalset, "exact", root, per_category=2, width=60, full=True)
    assert all(len(p) == 2 for p in one) and all(len(p) == 3 for p in two)
    # the first of each category is the same frame, drawn the same
    firsts = {}
    for cap, png, *_ in two:
        firsts.setdefault(cap.split(":")[0], (cap, png))
    assert sorted(firsts.values()) == sorted(one)
    frames_per_cat = {}
    for cap, png, jpg in two:
        frames_per_cat.setdefault(cap.split(":")[0], []).append(cap.rsplit("(", 1)[1])
        assert Image.open(io.BytesIO(png)).format == "PNG"
        full = Image.open(io.BytesIO(jpg))
        assert full.format == "JPEG" and full.size == (120, 160)   # the frame's own size
    assert all(len(v) == len(set(v)) <= 2 for v in frames_per_cat.values())   # distinct frames
    assert max(len(v) for v in frames_per_cat.values()) == 2   # one video of two frames per category
    with pytest.raises(PosebenchError, match="positive"):
        worst_frame_pictures(evalset, "exact", root, per_category=0)
