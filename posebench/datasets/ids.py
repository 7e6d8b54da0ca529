"""Frame ids (``image_id``) per dataset, and the legacy results-file names they map to.

Schemes (canonical forms; see ``docs/format.md``):

- ``wild6d``, ``synth``: ``<category>/<object>/<sequence>/<frame>``, the folder path of the video
  plus the frame number without leading zeros, e.g. ``bottle/0001/1/12``. ``<object>`` and
  ``<sequence>`` are kept exactly as the folder names; a zero-padded frame (``.../0012``) is
  accepted and canonicalised to ``12``. A Wild6D test-list path is accepted too and
  normalised to that form: ``test_set/bottle/0001/1/images/12.jpg``,
  ``bottle/0001/1/images/12.jpg``, ``data/UCSD_POSE_RGBD/test_set/bottle/0001/1/rgbd/12.jpg``
  (any prefix, ``images`` or ``rgbd``, ``.jpg`` / ``.jpeg`` / ``.png``) all give
  ``bottle/0001/1/12``.
- ``real275``: ``scene_<n>/<frame:04d>``, e.g. ``scene_1/0000`` (the NOCS ``Real/test`` folder
  and image index); a leading ``test/`` or ``Real/test/`` (as in Shape-Prior's
  ``test_list.txt``) is accepted and stripped, an unpadded frame is padded.
- ``camera25``: ``<scene:05d>/<frame:04d>``, e.g. ``00000/0000`` (the NOCS ``CAMERA/val``
  folders); a leading ``val/`` or ``CAMERA/val/`` is accepted and stripped.

Legacy results files (one pickle per image) are named as the NOCS / Shape-Prior / Wild6D scripts
name them: ``results_test_scene_1_0000.pkl``, ``results_val_00000_0000.pkl``,
``results_bottle_0001_1_12.pkl``. The evaluation-frame order of an :class:`EvalSet` is the sorted
order of these names (what the legacy evaluators' ``sorted(glob(...))`` produces).
"""
from __future__ import annotations

import re

#: Spellings of category names found in legacy files, mapped to the canonical name.
CATEGORY_ALIASES = {"cup": "mug"}

_REAL = re.compile(r"^(?:real/)?(?:test/)?scene_([0-9]+)/([0-9]+)$", re.IGNORECASE)
_CAMERA = re.compile(r"^(?:camera/)?(?:val/)?([0-9]+)/([0-9]+)$", re.IGNORECASE)
_WILD = re.compile(r"^([^/\s]+)/([^/\s]+)/([^/\s]+)/([0-9]+)$")
# a test-list path: [prefix/]<cat>/<obj>/<seq>/(images|rgbd)/<frame>.jpg
_WILD_PATH = re.compile(r"^(?:.*/)?([^/\s]+)/([^/\s]+)/([^/\s]+)/(?:images|rgbd)/([0-9]+)"
                        r"\.(?:jpg|jpeg|png)$", re.IGNORECASE)

SCHEMES = {
    "wild6d": "<category>/<object>/<sequence>/<frame>, e.g. bottle/0001/1/12",
    "synth": "<category>/<object>/<sequence>/<frame>, e.g. bottle/0001/1/12",
    "real275": "scene_<n>/<frame>, e.g. scene_1/0000",
    "camera25": "<scene>/<frame>, e.g. 00000/0000",
}


def canonical_category(name: str) -> str:
    """Lower-case, stripped, with legacy aliases (``cup`` -> ``mug``) resolved."""
    c = str(name).strip().lower()
    return CATEGORY_ALIASES.get(c, c)


def canonical_image_id(dataset: str, image_id: str) -> str:
    """The canonical form of ``image_id`` for ``dataset``; ``ValueError`` if it is malformed."""
    s = str(image_id).strip().replace("\\", "/")
    if dataset in ("wild6d", "synth"):
        m = _WILD.match(s) or _WILD_PATH.match(s)
        if not m:
            raise ValueError(f"image_id {image_id!r} does not follow the {dataset} scheme "
                             f"{SCHEMES[dataset]}")
        cat, obj, seq, frame = m.groups()
        return f"{canonical_category(cat)}/{obj}/{seq}/{int(frame)}"
    if dataset == "real275":
        m = _REAL.match(s)
        if not m:
            raise ValueError(f"image_id {image_id!r} does not follow the real275 scheme "
                             f"{SCHEMES['real275']}")
        return f"scene_{int(m.group(1))}/{int(m.group(2)):04d}"
    if dataset == "camera25":
        m = _CAMERA.match(s)
        if not m:
            raise ValueError(f"image_id {image_id!r} does not follow the camera25 scheme "
                             f"{SCHEMES['camera25']}")
        return f"{int(m.group(1)):05d}/{int(m.group(2)):04d}"
    raise ValueError(f"unknown dataset {dataset!r}")


def legacy_result_name(dataset: str, image_id: str) -> str:
    """The legacy per-image results file name of ``image_id`` (e.g. ``results_test_scene_1_0000.pkl``)."""
    if dataset == "real275":
        return f"results_test_{image_id.replace('/', '_')}.pkl"
    if dataset == "camera25":
        return f"results_val_{image_id.replace('/', '_')}.pkl"
    return f"results_{image_id.replace('/', '_')}.pkl"


def image_id_from_result_name(dataset: str, stem: str) -> str | None:
    """Inverse of :func:`legacy_result_name` for a file stem (name without ``.pkl``).

    Returns ``None`` when the stem does not follow the dataset's legacy naming.
    ``real275``: ``results_test_scene_<n>_<frame>`` (also ``results_real_test_...`` and
    ``results_scene_...``); ``camera25``: ``results_val_<scene>_<frame>``; ``wild6d`` / ``synth``:
    ``results_<cat>_<obj>_<seq>_<frame>`` (``cup`` read as ``mug``).
    """
    s = stem[len("results_"):] if stem.startswith("results_") else stem
    if dataset == "real275":
        m = re.match(r"^(?:real_)?(?:test_)?scene_([0-9]+)_([0-9]+)$", s, re.IGNORECASE)
        return f"scene_{int(m.group(1))}/{int(m.group(2)):04d}" if m else None
    if dataset == "camera25":
        m = re.match(r"^(?:val_)?([0-9]+)_([0-9]+)$", s, re.IGNORECASE)
        return f"{int(m.group(1)):05d}/{int(m.group(2)):04d}" if m else None
    if dataset in ("wild6d", "synth"):
        parts = s.split("_")
        if len(parts) < 4 or not (parts[-1].isascii() and parts[-1].isdigit()) or not parts[0]:
            return None
        cat = canonical_category(parts[0])
        obj = "_".join(parts[1:-2])
        seq = parts[-2]
        if not obj or not seq:
            return None
        return f"{cat}/{obj}/{seq}/{int(parts[-1])}"
    return None


def image_id_from_image_path(dataset: str, path: str) -> str | None:
    """An id from a legacy ``image_path`` entry (NOCS writes e.g. ``data/real/test/scene_1/0000``)."""
    parts = [p for p in str(path).replace("\\", "/").split("/") if p]
    try:
        if dataset in ("real275", "camera25") and len(parts) >= 2:
            return canonical_image_id(dataset, "/".join(parts[-2:]))
        if dataset in ("wild6d", "synth") and len(parts) >= 4:
            return canonical_image_id(dataset, "/".join(parts[-4:]))
    except ValueError:
        return None
    return None


def frame_sort_key(dataset: str, image_id: str) -> str:
    """Sort key giving the legacy evaluators' frame order (sorted results-file names)."""
    return legacy_result_name(dataset, image_id)
