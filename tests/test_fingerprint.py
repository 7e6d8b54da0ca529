"""The predictions fingerprint in score reports: order-free, value-sensitive."""
import numpy as np

from posebench.records import BoxTable
from posebench.scoring.fingerprint import predictions_fingerprint


def _table(n=5, seed=0):
    rng = np.random.default_rng(seed)
    from scipy.spatial.transform import Rotation

    R = Rotation.random(n, random_state=seed).as_matrix()
    return BoxTable.from_poses([f"scene_1/{i:04d}" for i in range(n)], ["mug"] * n, R,
                               rng.normal(size=(n, 3)), rng.uniform(0.1, 0.3, (n, 3)),
                               score=rng.uniform(size=n), source=[f"a.csv:{i}" for i in range(n)])


def test_order_and_provenance_do_not_matter():
    a = _table()
    perm = np.array([3, 1, 4, 0, 2])
    b = a.take(perm)
    b.source = np.array(["other.csv:1"] * 5, dtype=object)
    assert predictions_fingerprint(a) == predictions_fingerprint(b)


def test_any_value_change_matters():
    a = _table()
    ref = predictions_fingerprint(a)
    for field in ("score", "t", "size"):
        b = a.take(np.arange(len(a)))
        arr = getattr(b, field).copy()
        arr.flat[0] = np.nextafter(arr.flat[0], np.inf)  # one ulp
        setattr(b, field, arr)
        assert predictions_fingerprint(b) != ref, field
    b = a.take(np.arange(len(a)))
    b.category = np.array(["bowl"] + ["mug"] * 4, dtype=object)
    assert predictions_fingerprint(b) != ref


def test_empty_is_well_defined():
    fp = predictions_fingerprint(BoxTable.empty())
    assert fp.startswith("sha256:") and len(fp) == 7 + 64


def _fingerprint_reference(pred) -> str:
    """The definition, row by row: one line per row (image id, category, then score, R, t,
    size as python ``repr`` floats, tab/space separated), lines sorted, each hashed with its
    newline."""
    import hashlib

    lines = []
    for i in range(len(pred)):
        nums = [float(pred.score[i])] + [float(x) for x in pred.R[i].reshape(9)] + \
            [float(x) for x in pred.t[i]] + [float(x) for x in pred.size[i]]
        lines.append(f"{pred.image_id[i]}\t{pred.category[i]}\t" + " ".join(repr(x) for x in nums))
    h = hashlib.sha256()
    for line in sorted(lines):
        h.update(line.encode("utf-8"))
        h.update(b"\n")
    return "sha256:" + h.hexdigest()


def test_fast_fingerprint_equals_the_row_by_row_definition():
    for n, seed in ((0, 0), (1, 1), (7, 2), (300, 3)):
        a = _table(max(n, 1), seed).take(np.arange(n))
        if n > 2:  # equal ids and extreme floats
            a.image_id = np.array(["scene_1/0000"] * n, dtype=object)
            t = a.t.copy()
            t[0] = [-0.0, 5e-324, 1e308]
            t[1] = [np.nextafter(1.0, 2.0), 1 / 3, -2.5e-7]
            a.t = t
        assert predictions_fingerprint(a) == _fingerprint_reference(a), n
