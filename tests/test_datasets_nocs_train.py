"""CAMERA25 / REAL275 training data (NOCS layout, Shape-Prior labels) and the Wild6D training list,
on small fixtures written here in those formats."""
from __future__ import annotations

import pickle

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from posebench.datasets.nocs_train import (NO_DEPTH_CODE, decode_depth, find_nocs_bases,  # noqa: E402
                                           list_nocs_instances, read_coord, read_label, read_meta,
                                           read_nocs_depth)
from posebench.datasets.wild6d_train import read_train_list, select_fraction  # noqa: E402
from posebench.errors import PosebenchError  # noqa: E402


# ------------------------------------------------------------------------------ NOCS decoding

def test_camera_depth_decoding_is_g_times_256_plus_r_and_32001_is_no_depth(tmp_path):
    mm = np.array([[0, 1], [255, 256], [1234, 65000 // 2]], dtype=np.uint32)
    img = np.zeros(mm.shape + (3,), np.uint8)          # cv2 order B, G, R
    img[..., 1] = mm // 256
    img[..., 2] = mm % 256
    img[0, 0, 1], img[0, 0, 2] = NO_DEPTH_CODE // 256, NO_DEPTH_CODE % 256
    img[..., 0] = 77                                   # the blue channel is not part of the code
    got = decode_depth(img)
    want = mm.copy()
    want[0, 0] = 0
    np.testing.assert_array_equal(got, want)
    p = tmp_path / "0000_depth.png"
    cv2.imwrite(str(p), img)
    np.testing.assert_allclose(read_nocs_depth(p), want / 1000.0)
    # REAL275 / composed depth: single-channel uint16 as is
    d16 = np.array([[0, 40000]], np.uint16)
    cv2.imwrite(str(p), d16)
    np.testing.assert_allclose(read_nocs_depth(p), [[0.0, 40.0]])


def test_coord_png_channel_order_and_flipped_z(tmp_path):
    x, y, z = 10, 200, 60                              # the NOCS values * 255 we mean
    img = np.zeros((2, 3, 3), np.uint8)
    img[..., 2] = x                                    # file R (cv2 channel 2) = x
    img[..., 1] = y                                    # file G = y
    img[..., 0] = 255 - z                              # file B = 1 - z
    p = tmp_path / "0000_coord.png"
    cv2.imwrite(str(p), img)
    c = read_coord(p)
    np.testing.assert_allclose(c[0, 0], [x / 255, y / 255, z / 255])


def test_meta_lines_of_both_datasets_and_bad_lines(tmp_path):
    p = tmp_path / "m.txt"
    p.write_text("1 6 03797390 abc123\n2 0 00000000 bg\n", encoding="utf-8")
    assert read_meta(p) == [(1, 6, "abc123"), (2, 0, "bg")]
    p.write_text("1 1 bottle_red_small\n\n3 6 mug_white\n", encoding="utf-8")
    assert read_meta(p) == [(1, 1, "bottle_red_small"), (3, 6, "mug_white")]
    p.write_text("1 6\n", encoding="utf-8")
    with pytest.raises(PosebenchError, match="row 1|1:"):
        read_meta(p)


def _label(n_cls=(6, 2)):
    n = len(n_cls)
    return {"class_ids": list(n_cls), "instance_ids": list(range(1, n + 1)),
            "model_list": [f"m{i}" for i in range(n)], "bboxes": np.zeros((n, 4), np.int32),
            "scales": np.full(n, 0.2, np.float32), "rotations": np.tile(np.eye(3, dtype=np.float32), (n, 1, 1)),
            "translations": np.zeros((n, 3), np.float32)}


def test_shape_prior_label_through_the_restricted_unpickler(tmp_path):
    p = tmp_path / "0000_label.pkl"
    p.write_bytes(pickle.dumps(_label(), protocol=2))
    L = read_label(p)
    assert L["class_ids"] == [6, 2] and L["rotations"].shape == (2, 3, 3)
    bad = dict(_label())
    del bad["translations"]
    p.write_bytes(pickle.dumps(bad))
    with pytest.raises(PosebenchError, match="translations"):
        read_label(p)

    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))

    p.write_bytes(pickle.dumps({"x": Evil()}))
    with pytest.raises(PosebenchError):
        read_label(p)


def _write_frame(base, rel, meta: str, label=None):
    stem = base / rel
    stem.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(f"{stem}_color.png", np.zeros((4, 4, 3), np.uint8))
    (base / f"{rel}_meta.txt").write_text(meta, encoding="utf-8")
    if label is not None:
        (base / f"{rel}_label.pkl").write_bytes(pickle.dumps(label))


def test_instances_from_meta_or_label_and_kind_detection(tmp_path):
    cam = tmp_path / "data" / "CAMERA"
    _write_frame(cam, "train/00000/0000", "1 6 03797390 mugA\n2 2 02880940 bowlA\n3 0 0 bg\n")
    _write_frame(cam, "train/00000/0001", "", _label((6, 6)))
    real = tmp_path / "data" / "Real"
    _write_frame(real, "train/scene_1/0000", "1 6 mug_white\n")
    bases = find_nocs_bases(tmp_path / "data")
    assert [(b.name, k) for b, k in bases] == [("CAMERA", "camera25"), ("Real", "real275")]
    inst, info = list_nocs_instances(tmp_path / "data", "mug")
    assert [(i.kind, i.rel, i.inst_id, i.model, i.label_index) for i in inst] == [
        ("camera25", "train/00000/0000", 1, "mugA", -1),
        ("camera25", "train/00000/0001", 1, "m0", 0),
        ("camera25", "train/00000/0001", 2, "m1", 1),
        ("real275", "train/scene_1/0000", 1, "mug_white", -1)]
    assert info["frames"] == 3
    # a list file restricts the frames (Shape-Prior's train_list.txt)
    (cam / "train_list.txt").write_text("train/00000/0001\n", encoding="utf-8")
    inst, _ = list_nocs_instances(cam, "mug")
    assert [i.rel for i in inst] == ["train/00000/0001"] * 2
    # a renamed base is detected by REAL275's scene_<n> folders
    other = tmp_path / "renamed"
    real.rename(other)
    assert find_nocs_bases(other)[0][1] == "real275"
    with pytest.raises(PosebenchError, match="no NOCS-layout frames"):
        find_nocs_bases(tmp_path / "empty_nothing")


# ------------------------------------------------------------------------------ Wild6D list

def test_wild6d_train_list_parts_and_any_image_folder(tmp_path):
    cat = tmp_path / "Wild6D" / "mug"
    cat.mkdir(parents=True)
    (cat / "train_list.txt").write_text(
        "0001/1/images/0.jpg\n0001/1/images/5.jpg\nxtra/0002/3/rgb/12.jpg\nbad/line.jpg\n\n0003/2/frames/0007.jpg\n",
        encoding="utf-8")
    frames, info = read_train_list(tmp_path / "Wild6D", "mug")
    assert info["lines"] == 4 and info["lines_ignored"] == 1
    got = [(f.obj, f.seq, f.folder, f.name, f.image_id) for f in frames]
    assert got == [("0001", "1", "images", "0.jpg", "mug/0001/1/0"),
                   ("0001", "1", "images", "5.jpg", "mug/0001/1/5"),
                   ("0002", "3", "rgb", "12.jpg", "mug/0002/3/12"),
                   ("0003", "2", "frames", "0007.jpg", "mug/0003/2/7")]
    f = frames[2]
    assert f.image_path == cat / "xtra/0002/3/rgb/12.jpg"              # the line joined onto <cat>/
    assert f.path("mask") == cat / "xtra/0002/3/rgb/12-mask.png"
    assert f.video == cat / "0002" / "3"                                 # metadata from parts [-4], [-3]


def test_fraction_first_part_or_seeded_uniform_sample():
    np.testing.assert_array_equal(select_fraction(10, 0.35, "first"), [0, 1, 2])
    u = select_fraction(1000, 0.1, "uniform", seed=3)
    assert len(u) == 100 and np.all(np.diff(u) > 0)
    np.testing.assert_array_equal(u, select_fraction(1000, 0.1, "uniform", seed=3))
    assert not np.array_equal(u, select_fraction(1000, 0.1, "uniform", seed=4))
    assert u.max() > 500                               # spread over the whole list, unlike "first"
    with pytest.raises(PosebenchError):
        select_fraction(10, 0.0)
    with pytest.raises(PosebenchError):
        select_fraction(10, 0.5, "random")
