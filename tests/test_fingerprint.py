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
