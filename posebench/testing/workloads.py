"""Seeded synthetic workloads shared by the tests and the benchmarks (numpy / scipy only).

One definition per workload, so that a benchmark times the inputs the tests check. Every
generator is deterministic in its ``seed`` (or the ``rng`` it is given) and imports neither torch
nor any method package. Conventions as in ``docs/conventions.md``: ``x_cam = R @ x_obj + t``,
metres, ``size`` the full extents.

- :func:`random_rotation`, :func:`small_rotation`: rotations drawn from a generator.
- :func:`realistic_box_pairs`: prediction / ground-truth box pairs a few degrees and centimetres
  apart (the exact-IoU benchmark, the IoU tests).
- :func:`alignment_instance`: a NOCS-to-depth similarity alignment problem with outliers (the
  RANSAC benchmark and tests).
- :func:`random_box_table`: a prediction table with random boxes (the CSV reader benchmark and
  tests).
- :func:`real275_like_results`: REAL275-sized per-image results dicts (the scoring benchmark).
"""
from __future__ import annotations

import numpy as np


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation ``(3, 3)`` from a normalised Gaussian quaternion.

    >>> R = random_rotation(np.random.default_rng(0))
    >>> bool(np.allclose(R @ R.T, np.eye(3))), round(float(np.linalg.det(R)), 12)
    (True, 1.0)
    """
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def small_rotation(rng: np.random.Generator, max_deg: float) -> np.ndarray:
    """A rotation ``(3, 3)`` about a random axis by an angle uniform in ``[0, max_deg]`` degrees
    (Rodrigues' formula)."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    ang = np.deg2rad(rng.uniform(0, max_deg))
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K


def realistic_box_pairs(n: int, seed: int = 0) -> tuple[np.ndarray, ...]:
    """``(R1, t1, size1, R2, t2, size2)``, each with ``n`` rows: box 1 the prediction, box 2 the
    ground truth.

    Object-sized boxes (extents 5-40 cm), the ground truth 0.5-3 m in front of the camera in a
    random orientation, the prediction about 3 degrees (rms per axis) and 2 cm (rms per axis)
    off, its extents within +-15 %.

    >>> R1, t1, s1, R2, t2, s2 = realistic_box_pairs(4)
    >>> R1.shape, t1.shape, s2.shape
    ((4, 3, 3), (4, 3), (4, 3))
    """
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    R2 = Rotation.random(n, random_state=seed).as_matrix()
    t2 = np.column_stack([rng.uniform(-0.4, 0.4, n), rng.uniform(-0.3, 0.3, n),
                          rng.uniform(0.5, 3.0, n)])
    size2 = rng.uniform(0.05, 0.40, (n, 3))
    dR = Rotation.from_rotvec(rng.normal(0.0, np.radians(3.0), (n, 3))).as_matrix()
    R1 = R2 @ dR
    t1 = t2 + rng.normal(0.0, 0.02, (n, 3))
    size1 = size2 * rng.uniform(0.85, 1.15, (n, 3))
    return R1, t1, size1, R2, t2, size2


def alignment_instance(seed: int, n: int = 1024, outlier_ratio: float = 0.4,
                       noise: float = 0.0025, s: float | None = None):
    """A NOCS-to-depth similarity alignment problem.

    ``src (n, 3)``: points on the surface of a box of random proportions in a unit-diagonal,
    centred frame (NOCS coordinates); ``dst (n, 3)``: ``s * R @ src + t`` in metres (scale
    0.15-0.35 unless ``s`` is given, 0.5-1.0 m from the camera) plus Gaussian noise of ``noise``
    metres. A fraction ``outlier_ratio`` are outliers: half with wrong NOCS coordinates, half
    replaced by background depth points.

    Returns:
        ``(src, dst, (s, R, t), inlier_mask)``.

    >>> src, dst, (s, R, t), inl = alignment_instance(0, n=100)
    >>> src.shape, dst.shape, inl.dtype.name
    ((100, 3), (100, 3), 'bool')
    """
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    ext = rng.uniform(0.4, 1.0, size=3)
    ext /= np.linalg.norm(ext)
    face = rng.integers(0, 3, size=n)
    src = rng.uniform(-0.5, 0.5, size=(n, 3))
    src[np.arange(n), face] = np.where(rng.random(n) < 0.5, -0.5, 0.5)
    src *= ext
    s = rng.uniform(0.15, 0.35) if s is None else s
    R = Rotation.random(random_state=seed).as_matrix()
    t = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(0.5, 1.0)])
    dst = s * src @ R.T + t + rng.normal(scale=noise, size=(n, 3))
    out = rng.random(n) < outlier_ratio
    half = out & (rng.random(n) < 0.5)
    src[half] = rng.uniform(-0.5, 0.5, size=(half.sum(), 3)) * ext  # wrong NOCS prediction
    bg = out & ~half
    dst[bg] = t + rng.uniform(-0.3, 0.3, size=(bg.sum(), 3))  # background depth points
    return src, dst, (s, R, t), ~out


def random_box_table(n: int, seed: int = 0, *, with_time: bool = False,
                     ids: str = "wild6d"):
    """A :class:`posebench.records.BoxTable` of ``n`` random predictions.

    Rotations uniform, ``t`` in ``[-0.5, 0.5] x [-0.5, 0.5] x [0.2, 2.0]`` m, extents 2-60 cm,
    scores uniform in [0, 1], categories cycling through the six NOCS categories.

    Args:
        n: number of rows. seed: the seed of every draw.
        with_time: add a per-row ``time`` column (every third value NaN).
        ids: a dataset whose id scheme the rows follow: one with video ids (``"wild6d"``:
            ``<cat>/<obj>/<seq>/<frame>`` with random numbers) or scene ids (``"real275"``:
            ``scene_<k>/<frame>``, six scenes of up to 500 frames).

    >>> tab = random_box_table(6, ids="real275")
    >>> len(tab), tab.image_id[0]
    (6, 'scene_1/0000')
    """
    from scipy.spatial.transform import Rotation

    from posebench.records import NOCS_CATEGORIES, BoxTable

    rng = np.random.default_rng(seed)
    R = Rotation.random(n, random_state=seed).as_matrix() if n else np.zeros((0, 3, 3))
    from posebench.datasets.registry import get_dataset

    ds = get_dataset(ids)
    if ds.video_ids:
        image_ids = [f"{NOCS_CATEGORIES[i % 6]}/{rng.integers(1, 50):04d}/{rng.integers(1, 4)}/"
                     f"{rng.integers(0, 500)}" for i in range(n)]
    else:   # scene ids: six scenes of up to 500 frames, in the dataset's spelling
        prefix = getattr(ds, "scene_prefix", "")
        image_ids = [ds.canonical_image_id(f"{prefix}{1 + i % 6}/{(i // 6) % 500}")
                     for i in range(n)]
    cats = [NOCS_CATEGORIES[i % 6] for i in range(n)]
    time = rng.uniform(0, 0.2, n) if with_time else None
    if with_time and n:
        time[::3] = np.nan
    return BoxTable.from_poses(image_ids, cats, R,
                               rng.uniform([-0.5, -0.5, 0.2], [0.5, 0.5, 2.0], (n, 3)),
                               rng.uniform(0.02, 0.6, (n, 3)), score=rng.uniform(0, 1, n),
                               time=time)


def real275_like_results(seed: int = 0, n_images: int = 2754) -> tuple[list[dict], list[str]]:
    """REAL275-sized per-image results dicts in the NOCS convention, and their frame ids.

    ``n_images`` images in 6 scenes of 8 objects each (every category once, two more at random),
    about 2.9 objects visible per image (about 8,000 GT objects for the default size); each
    visible object is detected once (10 % missed, 10 % twice) a few degrees, centimetres and per
    cent of size off; on average 0.8 false positives per image. Matrices are ``s * R`` with
    NOCS-normalised scales, as the NOCS and Shape-Prior scripts write them; scores float32.

    Returns:
        ``(results, frame_ids)``: one dict per image (the keys of the legacy results pickle),
        and ids ``scene_<k>/<iiii>``.

    >>> results, frames = real275_like_results(n_images=3)
    >>> len(results), frames[0].startswith("scene_"), sorted(results[0])[:2]
    (3, True, ['gt_RTs', 'gt_class_ids'])
    """
    rng = np.random.default_rng(seed)
    scene_of = np.sort(rng.integers(0, 6, size=n_images))
    scenes = []
    for _ in range(6):  # objects of a scene: every category once, some twice
        objs = [(c, random_rotation(rng), rng.uniform([-0.25, -0.2, 0.6], [0.25, 0.2, 1.2]),
                 rng.uniform(0.06, 0.3, size=3), int(rng.random() < 0.5))
                for c in list(range(1, 7)) + list(rng.integers(1, 7, size=2))]
        scenes.append(objs)

    def legacy(R, t, size):
        s = float(np.linalg.norm(size))
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = s * R, t
        return M, size / s

    results = []
    for i in range(n_images):
        objs = scenes[scene_of[i]]
        vis = [o for o in objs if rng.random() < 2.9 / len(objs)]
        preds = []
        for c, R, t, size, _ in vis:
            if rng.random() < 0.1:
                continue
            for _ in range(1 + int(rng.random() < 0.1)):
                Rp = small_rotation(rng, rng.choice([3, 8, 20])) @ R
                tp = t + rng.normal(size=3) * rng.choice([0.005, 0.015, 0.04])
                sp = size * rng.uniform(0.8, 1.2, size=3)
                preds.append((c, Rp, tp, sp))
        for _ in range(int(rng.poisson(0.8))):
            preds.append((int(rng.integers(1, 7)), random_rotation(rng),
                          rng.uniform([-0.25, -0.2, 0.6], [0.25, 0.2, 1.2]),
                          rng.uniform(0.06, 0.3, size=3)))
        g = [legacy(o[1], o[2], o[3]) for o in vis]
        p = [legacy(o[1], o[2], o[3]) for o in preds]
        results.append({
            "gt_class_ids": np.array([o[0] for o in vis], dtype=np.int32),
            "gt_RTs": np.array([x[0] for x in g]).reshape(-1, 4, 4),
            "gt_scales": np.array([x[1] for x in g]).reshape(-1, 3),
            "gt_handle_visibility": np.array([o[4] for o in vis], dtype=np.int32),
            "pred_class_ids": np.array([o[0] for o in preds], dtype=np.int32),
            "pred_RTs": np.array([x[0] for x in p]).reshape(-1, 4, 4),
            "pred_scales": np.array([x[1] for x in p]).reshape(-1, 3),
            "pred_scores": rng.uniform(0.05, 1.0, size=len(preds)).astype(np.float32),
        })
    frames = [f"scene_{scene_of[i] + 1}/{i:04d}" for i in range(n_images)]
    return results, frames


__all__ = ["alignment_instance", "random_box_table", "random_rotation", "real275_like_results",
           "realistic_box_pairs", "small_rotation"]
