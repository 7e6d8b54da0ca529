"""The score file's GT and frames fingerprints do not depend on how the GT was read: block size
of the Wild6D reader, job count, order of the test lists; and they equal the definition applied
to the annotation files' own values."""
from __future__ import annotations

import numpy as np
import pytest

from posebench import parallel
from posebench.datasets import load_eval_set
from posebench.datasets import wild6d as wild6d_mod
from posebench.formats.predictions import write_predictions
from posebench.records import BoxTable
from posebench.scoring import score
from test_datasets_wild6d import standard_test_set
from test_fingerprint import _gt_fingerprint_reference


@pytest.fixture()
def test_set(tmp_path):
    root = tmp_path / "test_set"
    gt_by_id, expected = standard_test_set(root)
    _preds(tmp_path, root)
    return root, gt_by_id, expected, tmp_path / "preds"


def _preds(tmp_path, root):
    """GT as predictions (a CSV), so that every GT object is in the scored records."""
    from posebench.datasets.wild6d import load_wild6d

    g = load_wild6d(root).gt
    write_predictions(tmp_path / "preds", g)
    return tmp_path / "preds"


def _records(root, preds, protocol="exact"):
    es = load_eval_set("wild6d", preds, data_root=root)
    rec = score(es, protocol)["records"]
    return rec["fingerprint_version"], rec["gt_sha256"], rec["frames_sha256"]


def _reverse_lists(root):
    for f in root.glob("test_list_*.txt"):
        lines = f.read_text().splitlines()
        f.write_text("".join(ln + "\n" for ln in lines[::-1]))


def test_fingerprints_do_not_depend_on_the_reader(test_set, monkeypatch):
    root, gt_by_id, expected, preds = test_set
    ref = _records(root, preds)
    assert ref[0] == 2
    seen = [ref]
    monkeypatch.setattr(wild6d_mod, "PARALLEL_MIN_FILES", 0)
    try:
        for chunk in (1, 2, 16):
            monkeypatch.setattr(wild6d_mod, "READ_CHUNK", chunk)
            for jobs in (1, 2):
                parallel.set_jobs(jobs)
                seen.append(_records(root, preds))
        parallel.set_jobs(1)
        _reverse_lists(root)                       # frames listed (and files read) in another order
        seen.append(_records(root, preds))
        seen.append(_records(root, preds, "nocs"))  # the protocol does not enter the fingerprints
    finally:
        parallel.set_jobs(1)
    assert all(s == ref for s in seen), seen


def test_gt_fingerprint_is_the_definition_applied_to_the_annotation_files(test_set):
    """Oracle: the GT built by hand from the annotation dicts the fixture wrote, by the Wild6D
    rules (docs/format.md): evaluation frames only; handles always visible; legacy
    ``RT = [rotation | translation]`` and ``scale = size`` as stored; metric
    ``R = rotation / cbrt(det)``, ``size = size * cbrt(det)`` by the documented conversion
    ``metric_from_legacy`` (the fixture's float32 entries are not exactly proper rotations)."""
    from posebench.formats.checks import metric_from_legacy

    root, gt_by_id, expected, preds = test_set
    ids = [f for f in expected["frames"] if f not in expected["empty"]]
    e = [gt_by_id[f] for f in ids]
    cats = [f.split("/")[0] for f in ids]
    rot = np.array([np.asarray(x["rotation"], dtype=np.float64) for x in e])
    t = np.array([np.asarray(x["translation"], dtype=np.float64) for x in e])
    stored = np.array([np.asarray(x["size"], dtype=np.float64) for x in e])
    RT = np.tile(np.eye(4), (len(ids), 1, 1))
    RT[:, :3, :3], RT[:, :3, 3] = rot, t
    R, t_m, size = metric_from_legacy(RT, stored)[:3]
    hand = BoxTable.from_poses(ids, cats, R, t_m, size, RT=RT, scale=stored)
    version, gt_sha, frames_sha = _records(root, preds)
    assert gt_sha == _gt_fingerprint_reference(hand)
    import hashlib

    frames = sorted(expected["frames"])
    assert frames_sha == "sha256:" + hashlib.sha256(
        ("posebench-frames-fingerprint/2\n" + "".join(f + "\n" for f in frames)).encode()).hexdigest()


def test_a_changed_annotation_value_changes_the_fingerprint(test_set):
    import pickle

    root, gt_by_id, expected, preds = test_set
    ref = _records(root, preds)
    f = root / "pkl_annotations" / "laptop" / "laptop-0006-3.pkl"
    d = pickle.loads(f.read_bytes())
    d["annotations"][10]["size"] = np.nextafter(d["annotations"][10]["size"], 1.0)
    f.write_bytes(pickle.dumps(d, protocol=2))
    new = _records(root, preds)
    assert new[2] == ref[2] and new[1] != ref[1]
