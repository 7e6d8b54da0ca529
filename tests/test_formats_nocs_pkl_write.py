"""posebench.formats.nocs_pkl_write: the one writer of NOCS-lineage results pickles.

What the old scripts need (keys, dtypes, shapes, non-zero 2D boxes, protocol 2 with numpy 1.x
module names, loaded here by an unpickler that knows only numpy 1.x's spelling), the round trip
through the reader (bit for bit with the defaults), and the building blocks against slow
references (brute-force corner projection, the metric-box rule of the reader).
"""
from __future__ import annotations

import io
import json
import pickle
import pickletools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from posebench.errors import PosebenchError
from posebench.formats.checks import metric_from_legacy
from posebench.formats.nocs_pkl import read_results
from posebench.formats.nocs_pkl_write import (
    INTRINSICS,
    FrameIntrinsics,
    dumps_legacy,
    legacy_matrices,
    project_boxes_2d,
    results_dict,
    write_results,
)
from posebench.formats.safe_pickle import safe_load
from posebench.records import NOCS_CATEGORIES, BoxTable

from test_formats_nocs_pkl import make_boxes

#: key: (dtype kind, itemsize, trailing shape) -- what NOCS detect_eval.py / SPD write and read
NOCS_SPEC = {
    "gt_class_ids": ("i", 4, ()), "gt_bboxes": ("i", 4, (4,)), "gt_RTs": ("f", 8, (4, 4)),
    "gt_scales": ("f", 8, (3,)), "gt_handle_visibility": ("i", 4, ()),
    "pred_class_ids": ("i", 4, ()), "pred_bboxes": ("i", 4, (4,)),
    "pred_scores": ("f", 4, ()), "pred_RTs": ("f", 8, (4, 4)), "pred_scales": ("f", 8, (3,)),
}


def pickle_globals(data: bytes) -> set:
    """The ``module.name`` globals a pickle imports; asserts it is protocol 2 (no frames, no
    STACK_GLOBAL, which Python 2 and old loaders cannot read)."""
    out = set()
    for op, arg, _ in pickletools.genops(io.BytesIO(data)):
        if op.name == "GLOBAL":
            out.add(arg.replace(" ", "."))
        assert op.name not in ("STACK_GLOBAL", "FRAME"), op.name
    return out


class Numpy1Unpickler(pickle.Unpickler):
    """Loads like numpy 1.x: there is no ``numpy._core`` module, only ``numpy.core``."""

    def find_class(self, module, name):
        if module == "numpy._core" or module.startswith("numpy._core."):
            raise ModuleNotFoundError(f"No module named '{module}' (numpy 1.x)")
        return super().find_class(module, name)


def load_like_numpy1(data: bytes):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # numpy 2's numpy.core shim
        return Numpy1Unpickler(io.BytesIO(data), encoding="latin1").load()


def frame_tables(seed=0, frames=("scene_1/0000", "scene_1/0001", "scene_2/0000")):
    """GT and predictions (float64 scores) on real275 frames; the last frame has no boxes."""
    rng = np.random.default_rng(seed)
    ids_g, ids_p = [], []
    for k, f in enumerate(frames[:-1]):
        ids_g += [f] * (k + 1)
        ids_p += [f] * (k + 2)
    R, t, s = make_boxes(rng, len(ids_g), seed)
    gt = BoxTable.from_poses(ids_g, rng.choice(NOCS_CATEGORIES, len(ids_g)), R, t, s,
                             handle_visible=rng.random(len(ids_g)) < 0.5)
    R, t, s = make_boxes(rng, len(ids_p), seed + 1)
    pred = BoxTable.from_poses(ids_p, rng.choice(NOCS_CATEGORIES, len(ids_p)), R, t, s,
                               score=rng.uniform(0, 1, len(ids_p)))
    return list(frames), gt, pred


@pytest.mark.parametrize("convention,score_dtype", [("stored", "float64"), ("srt", "float32"),
                                                    ("rt", "float32")])
def test_nocs_files_have_the_legacy_keys_dtypes_and_load_under_numpy1(tmp_path, convention,
                                                                      score_dtype):
    frames, gt, pred = frame_tables(1)
    paths = write_results(tmp_path, "real275", frames, gt, pred, convention=convention,
                          score_dtype=score_dtype)
    assert [p.name for p in paths] == ["results_test_scene_1_0000.pkl",
                                       "results_test_scene_1_0001.pkl",
                                       "results_test_scene_2_0000.pkl"]
    fx, fy, cx, cy, w, h = INTRINSICS["real275"]
    for f, path in zip(frames, paths):
        raw = path.read_bytes()
        assert raw[:2] == b"\x80\x02"
        g = pickle_globals(raw)
        assert "numpy.core.multiarray._reconstruct" in g and not any("_core" in x for x in g), g
        d = load_like_numpy1(raw)
        assert set(d) == set(NOCS_SPEC)
        n, m = int(np.sum(gt.image_id == f)), int(np.sum(pred.image_id == f))
        for k, (kind, size, shape) in NOCS_SPEC.items():
            if k == "pred_scores":
                size = np.dtype(score_dtype).itemsize
            a = d[k]
            assert a.dtype.kind == kind and a.dtype.itemsize == size, (k, a.dtype)
            assert a.shape == ((n if k.startswith("gt") else m),) + shape, (k, a.shape)
        for k in ("gt_bboxes", "pred_bboxes"):  # what trim_zeros must not remove
            b = d[k]
            assert not np.any(np.all(b == 0, axis=1)), k
            assert np.all((0 <= b[:, 1]) & (b[:, 1] < b[:, 3]) & (b[:, 3] <= w - 1)), k
            assert np.all((0 <= b[:, 0]) & (b[:, 0] < b[:, 2]) & (b[:, 2] <= h - 1)), k
        # the same dict through the project's restricted unpickler
        s = safe_load(path)
        for k in NOCS_SPEC:
            np.testing.assert_array_equal(s[k], d[k])


@pytest.mark.parametrize("convention", ["stored", "srt", "rt"])
def test_round_trip_through_the_reader(tmp_path, convention):
    frames, gt, pred = frame_tables(2)
    write_results(tmp_path, "real275", frames, gt, pred, convention=convention)
    back = read_results(tmp_path, dataset="real275")
    assert back.frames == frames
    for k in ("RT", "scale", "R", "t", "size", "score", "handle_visible"):  # GT: always exact
        assert np.array_equal(getattr(back.gt, k), getattr(gt, k)), k
    assert list(back.pred.category) == list(pred.category)
    assert np.array_equal(back.pred.score, pred.score)  # float64 by default: exact
    if convention == "stored":
        for k in ("RT", "scale", "R", "t", "size"):
            assert np.array_equal(getattr(back.pred, k), getattr(pred, k)), k
    else:
        np.testing.assert_allclose(back.pred.R, pred.R, atol=1e-12)
        np.testing.assert_allclose(back.pred.t, pred.t, atol=1e-15)
        np.testing.assert_allclose(back.pred.size, pred.size, rtol=1e-12)


def test_float32_scores_are_the_rounded_scores(tmp_path):
    frames, gt, pred = frame_tables(3)
    write_results(tmp_path, "real275", frames, gt, pred, score_dtype="float32")
    back = read_results(tmp_path, dataset="real275")
    assert np.array_equal(back.pred.score, pred.score.astype(np.float32).astype(np.float64))
    assert not np.array_equal(back.pred.score, pred.score)  # the rounding is real


def test_wild6d_flavour_scalars_and_the_failure_placeholder(tmp_path):
    ids = ["mug/0001/1/0", "mug/0001/1/1"]
    R, t, s = make_boxes(np.random.default_rng(4), 2, 4)
    gt = BoxTable.from_poses(ids, ["mug", "mug"], R, t, s)
    pred = gt.take(np.array([0]))
    paths = write_results(tmp_path, "wild6d", ids, gt, pred, flavour="wild6d", convention="srt",
                          placeholder_score=-1.0)
    d0, d1 = (load_like_numpy1(p.read_bytes()) for p in paths)
    assert d0["gt_class_ids"] == d0["pred_class_ids"] == NOCS_CATEGORIES.index("mug") + 1
    assert type(d0["gt_class_ids"]) is int and type(d0["pred_scores"]) is float
    assert d0["gt_bboxes"].shape == (4,) and d0["pred_bboxes"].shape == (1, 4)
    assert d0["gt_RTs"].shape == d0["pred_RTs"].shape == (1, 4, 4)
    np.testing.assert_array_equal(d1["pred_RTs"], np.eye(4)[None])
    np.testing.assert_array_equal(d1["pred_scales"], np.ones((1, 3)))
    assert d1["pred_scores"] == -1.0 and d0["pred_scores"] == 1.0
    with pytest.raises(ValueError, match="placeholder_score"):
        write_results(tmp_path, "wild6d", ids, gt, pred, flavour="wild6d")
    two = BoxTable.concat([gt, gt.take(np.array([0]))])
    with pytest.raises(ValueError, match="one GT"):
        write_results(tmp_path, "wild6d", ids, two, pred, flavour="wild6d", placeholder_score=0)


def test_bad_arguments(tmp_path):
    frames, gt, pred = frame_tables(5)
    for kw, needle in [({"flavour": "spd"}, "flavour"), ({"convention": "sRT"}, "convention"),
                       ({"score_dtype": "float16"}, "score dtype")]:
        with pytest.raises(ValueError, match=needle):
            write_results(tmp_path, "real275", frames, gt, pred, **kw)
    assert not list(tmp_path.iterdir())  # checked before anything is written
    odd = BoxTable.from_poses(["scene_1/0000"], ["teapot"], np.eye(3)[None], [[0, 0, 1]],
                              [[0.1, 0.1, 0.1]])
    with pytest.raises(PosebenchError, match="teapot"):
        write_results(tmp_path, "real275", ["scene_1/0000"], odd, BoxTable.empty())


def test_frame_intrinsics_fixed_or_from_the_video_metadata(tmp_path):
    K, w, h = FrameIntrinsics("camera25")("00000/0000")
    assert (K[0, 0], K[1, 1], K[0, 2], K[1, 2], w, h) == INTRINSICS["camera25"]
    Kv = np.array([[600.0, 0, 240], [0, 610.0, 320], [0, 0, 1]])
    v = tmp_path / "mug" / "0001" / "1"
    v.mkdir(parents=True)
    (v / "metadata").write_text(json.dumps({"K": Kv.T.ravel().tolist(), "w": 480, "h": 640}))
    cams = FrameIntrinsics("wild6d", tmp_path)
    K, w, h = cams("mug/0001/1/7")
    assert np.array_equal(K, Kv) and (w, h) == (480, 640) and cams.fallback == 0
    assert cams("mug/0001/2/0") == (None, None, None) and cams.fallback == 1  # no metadata
    assert FrameIntrinsics("wild6d")("mug/0001/1/7") == (None, None, None)  # no data_root


def test_adapter_uses_this_writer():
    import posebench.formats.nocs_pkl_convert as adapter

    for name in ("results_dict", "dumps_legacy", "legacy_matrices", "project_boxes_2d",
                 "INTRINSICS"):
        assert getattr(adapter, name) is globals()[name], name


def test_dumps_legacy_round_trips_numpy_values():
    obj = {"a": np.arange(6, dtype=np.int32).reshape(2, 3), "b": np.float32(0.25),
           "c": np.linspace(0, 1, 5), "d": [1, 2.5, "x"], "e": np.zeros((0, 4, 4))}
    raw = dumps_legacy(obj)
    for back in (pickle.loads(raw), load_like_numpy1(raw)):
        for k in obj:
            if isinstance(obj[k], np.ndarray):
                assert back[k].dtype == obj[k].dtype and np.array_equal(back[k], obj[k])
            else:
                assert back[k] == obj[k]
        assert type(back["b"]) is np.float32


def test_results_dict_defaults_are_the_legacy_writers():
    _, gt, pred = frame_tables(6)
    d = results_dict(gt, pred)
    assert d["pred_scores"].dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(d["pred_scales"], axis=1), 1.0, rtol=1e-12)  # srt


# ----------------------------------------------------------------------------------------------
# building blocks


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 5))
def test_both_conventions_describe_the_same_box(seed, n):
    rng = np.random.default_rng(seed)
    R, t, size = make_boxes(rng, n, seed)
    for conv in ("srt", "rt"):
        RT, sc = legacy_matrices(R, t, size, conv)
        R2, t2, s2, probs = metric_from_legacy(RT, sc)
        assert not probs
        np.testing.assert_allclose(R2, R, atol=1e-12)
        np.testing.assert_allclose(t2, t, atol=1e-15)
        np.testing.assert_allclose(s2, size, rtol=1e-12)
    RT, sc = legacy_matrices(R, t, size, "srt")
    np.testing.assert_allclose(np.linalg.norm(sc, axis=1), 1.0, rtol=1e-12)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_2d_boxes_bound_the_projected_corners(seed):
    rng = np.random.default_rng(seed)
    R, t, size = make_boxes(rng, 3, seed)
    fx, fy, cx, cy, w, h = INTRINSICS["real275"]
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    boxes = project_boxes_2d(R, t, size, K, w, h)
    for i in range(3):
        y1, x1, y2, x2 = boxes[i]
        assert 0 <= x1 < x2 <= w - 1 and 0 <= y1 < y2 <= h - 1
        for sx in (-1, 1):  # brute-force corner projection
            for sy in (-1, 1):
                for sz in (-1, 1):
                    p = R[i] @ (np.array([sx, sy, sz]) * size[i] / 2) + t[i]
                    u, v = fx * p[0] / p[2] + cx, fy * p[1] / p[2] + cy
                    if 0 <= u <= w - 1 and 0 <= v <= h - 1:
                        assert x1 <= u <= x2 and y1 <= v <= y2
    # behind the camera or without intrinsics: the whole image, never all zeros
    assert project_boxes_2d(R, -t, size, K, w, h).tolist() == [[0, 0, h - 1, w - 1]] * 3
    assert project_boxes_2d(R, t, size, None, w, h).tolist() == [[0, 0, h - 1, w - 1]] * 3
