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


# ----- the canonical GT and frames fingerprints (records.gt_sha256, records.frames_sha256) -----

def _gt_table(n=6, seed=0):
    a = _table(n, seed)
    rng = np.random.default_rng(seed + 100)
    a.handle_visible = rng.uniform(size=n) < 0.5
    RT = np.tile(np.eye(4), (n, 1, 1))
    RT[:, :3, :3] = a.R * 1.7                  # NOCS-style: the scale folded into RT
    RT[:, :3, 3] = a.t
    a.RT = RT
    a.scale = a.size / 1.7
    return a


def _gt_fingerprint_reference(gt) -> str:
    """The definition in docs/format.md ("Fingerprints"), row by row with ``struct``: the header
    line, then per object ``frame <TAB> category <TAB> 1|0 <TAB>`` and the 34 numbers R, t,
    size, RT, scale as 16 hex digits of their big-endian IEEE-754 binary64 bits; lines sorted,
    each with its newline."""
    import hashlib
    import struct

    lines = []
    for i in range(len(gt)):
        nums = (list(np.asarray(gt.R[i]).reshape(9)) + list(gt.t[i]) + list(gt.size[i])
                + list(np.asarray(gt.RT[i]).reshape(16)) + list(gt.scale[i]))
        assert len(nums) == 34
        hexes = "".join(struct.pack(">d", float(x)).hex() for x in nums)
        lines.append(f"{gt.image_id[i]}\t{gt.category[i]}\t{1 if gt.handle_visible[i] else 0}\t{hexes}")
    h = hashlib.sha256(b"posebench-gt-fingerprint/2\n")
    for line in sorted(lines):
        h.update(line.encode("utf-8") + b"\n")
    return "sha256:" + h.hexdigest()


def test_gt_fingerprint_equals_the_row_by_row_definition():
    from posebench.scoring.fingerprint import gt_fingerprint

    for n, seed in ((0, 0), (1, 1), (9, 2), (250, 3)):
        a = _gt_table(max(n, 1), seed).take(np.arange(n))
        if n > 2:   # equal frame ids, non-ASCII ids, extreme floats, signed zeros
            ids = a.image_id.copy()
            ids[:2] = "bowl/0001/1/0"
            ids[2] = "mügg/0001/1/0"
            a.image_id = ids
            t = a.t.copy()
            t[0] = [-0.0, 5e-324, 1e308]
            t[1] = [np.nextafter(1.0, 2.0), 1 / 3, -2.5e-7]
            a.t = t
        assert gt_fingerprint(a) == _gt_fingerprint_reference(a), n


def test_gt_fingerprint_ignores_row_order_layout_and_provenance():
    from posebench.scoring.fingerprint import gt_fingerprint

    a = _gt_table(8)
    ref = gt_fingerprint(a)
    b = a.take(np.array([5, 2, 7, 0, 1, 6, 3, 4]))
    b.source = np.array(["other.pkl:0"] * 8, dtype=object)
    b.score = np.zeros(8)
    b.time = np.full(8, 3.0)
    # another memory layout of the same values: Fortran order, strided views
    b.R = np.asfortranarray(b.R)
    b.RT = np.stack([b.RT, 0 * b.RT], axis=1)[:, 0]               # a strided view
    b.t = np.ascontiguousarray(b.t[:, ::-1])[:, ::-1]
    assert gt_fingerprint(b) == ref


def test_gt_fingerprint_sees_every_scored_value():
    from posebench.scoring.fingerprint import gt_fingerprint

    a = _gt_table(5)
    ref = gt_fingerprint(a)
    for field in ("R", "t", "size", "RT", "scale"):
        b = a.take(np.arange(len(a)))
        arr = getattr(b, field).copy()
        arr.flat[-1] = np.nextafter(arr.flat[-1], np.inf)       # one ulp of one number
        setattr(b, field, arr)
        assert gt_fingerprint(b) != ref, field
    b = a.take(np.arange(len(a)))
    b.handle_visible = ~b.handle_visible
    assert gt_fingerprint(b) != ref
    b = a.take(np.arange(len(a)))
    b.category = np.array(["bowl"] + list(b.category[1:]), dtype=object)
    assert gt_fingerprint(b) != ref
    b = a.take(np.arange(len(a)))
    t = b.t.copy()
    t[0, 0] = -0.0 if t[0, 0] == 0.0 else t[0, 0]
    b.t = t
    z = a.take(np.arange(len(a)))
    tz = z.t.copy()
    tz[0, 0], t[0, 0] = 0.0, -0.0
    z.t, b.t = tz, t
    assert gt_fingerprint(z) != gt_fingerprint(b)                # IEEE bits: -0.0 is not 0.0
    assert gt_fingerprint(a.take(np.arange(4))) != ref           # a dropped object


def test_frames_fingerprint_is_a_set_hash():
    import hashlib

    from posebench.scoring.fingerprint import frames_fingerprint

    frames = ["mug/0002/1/3", "bowl/0001/1/0", "bowl/0001/1/10", "bowl/0001/1/2"]
    ref = "sha256:" + hashlib.sha256(
        ("posebench-frames-fingerprint/2\n" + "".join(f + "\n" for f in sorted(frames))).encode()).hexdigest()
    assert frames_fingerprint(frames) == ref
    assert frames_fingerprint(frames[::-1] + frames[:1]) == ref
    assert frames_fingerprint(frames[:3]) != ref
    assert frames_fingerprint([]) != frames_fingerprint([""])
