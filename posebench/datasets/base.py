"""A dataset is an object: what posebench knows of a benchmark, and how to read it.

:class:`Dataset` owns everything that differs between benchmarks: its name, categories and split,
its frame-id scheme (canonical ids, legacy results-file names, the resampling unit of the
bootstrap), its data root (the environment variable ``--data-root`` falls back to, the layout
check and its "did you mean" hint), its ground-truth loader, whether methods can read its RGB-D
frames, the flavour of its legacy results pickles, and its ground-truth shapes. Code outside a
dataset's own module asks the object (``get_dataset(name).unit_of(frame)``), never compares its
name.

Two families share a frame-id scheme and are subclassed by the built-in datasets:

- :class:`VideoDataset`: Wild6D-layout ids ``<category>/<object>/<sequence>/<frame>``, the
  ``test_set/`` root with ``test_list_<cat>.txt``; a video is the resampling unit and its first
  component names the category of the annotated object (``wild6d``, ``synth``).
- :class:`SceneDataset`: NOCS ids ``<scene>/<frame>`` under a Shape-Prior ``data/`` root; a
  scene is the resampling unit (``real275``, ``camera25``).

A new dataset is one module defining an instance (of one of these, or of :class:`Dataset` with
its own methods) and one registration line: in :data:`posebench.datasets.registry.BUILTIN`, or,
from another package, an entry point in the group ``posebench.datasets`` naming the instance.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from posebench.categories import canonical_category


@dataclass(frozen=True)
class Dataset:
    """A benchmark posebench scores.

    Attributes:
        name: the ``--dataset`` name (lower case).
        categories: the categories the mean is taken over, in table order.
        split: the evaluated split.
        default_format: the predictions format ``auto`` falls back to for an empty folder.
        data_root: what ``--data-root`` must point at (for CSV predictions), for messages.
        image_id: the frame-id scheme with an example, for messages and ``docs/format.md``.
        description: one line for listings and the docs.
        env_var: the environment variable ``--data-root`` falls back to.
        compatible: datasets whose predictions (same layout and ids) may be scored as this one
            without ``--force-dataset``.
        synthetic: the data is generated (``posebench synth``), never a real benchmark.
        has_frames: methods (``posebench baseline``) can read its RGB-D frames.
        video_ids: a frame id names its video and the category of the video's annotated object
            (the Wild6D rule: GT and predictions of other categories in a video are ignored).
        pickle_flavour: the legacy results-pickle flavour written for it (``posebench convert``).
        category_from_file_name: its results pickles carry no usable class ids: the category
            of a frame's objects is the one its file name (frame id) names (the official
            Wild6D script's files).
        aliases: other accepted spellings of ``name``.
        symmetries: this dataset's symmetry table, ``((category, label), ...)`` with labels of
            :mod:`metrics.symmetry` (``"y+flip"``, ``"z:2"``, ...): the label of a GT object
            of that category that carries none of its own (its loader may set one per
            instance). Categories not in it take :func:`posebench.categories.default_symmetry`.
    """

    name: str
    categories: tuple
    split: str = "test"
    default_format: str = "csv"
    data_root: str = ""
    image_id: str = ""
    description: str = ""
    env_var: str = ""
    compatible: tuple = ()
    synthetic: bool = False
    has_frames: bool = False
    video_ids: bool = False
    pickle_flavour: str = "nocs"
    category_from_file_name: bool = False
    aliases: tuple = ()
    symmetries: tuple = ()

    # ----- frame ids --------------------------------------------------------------------------
    def canonical_image_id(self, image_id: str) -> str:
        """The canonical form of ``image_id``; ``ValueError`` if it is malformed."""
        raise NotImplementedError

    def legacy_result_name(self, image_id: str) -> str:
        """The legacy per-image results file name of ``image_id``."""
        return f"results_{image_id.replace('/', '_')}.pkl"

    def image_id_from_result_name(self, stem: str) -> str | None:
        """Inverse of :meth:`legacy_result_name` for a file stem; ``None`` when not of this
        dataset's naming."""
        return None

    def image_id_from_image_path(self, path: str) -> str | None:
        """A frame id from a legacy ``image_path`` entry, or ``None``."""
        return None

    def category_of_image_id(self, image_id: str) -> str | None:
        """The category an id names (its video's, for :attr:`video_ids`), else ``None``."""
        return None

    def unit_of(self, frame_id: str) -> tuple[str, str]:
        """``(unit, kind)`` the bootstrap resamples a frame with; the frame itself by default."""
        return str(frame_id), "frame"

    # ----- helpers for subclasses ---------------------------------------------------------------
    def match_image_id(self, pattern, image_id: str):
        """``pattern.match`` of ``image_id`` (stripped, ``\\`` as ``/``); ``ValueError`` naming
        this dataset's scheme (:attr:`image_id`) when it does not match."""
        m = pattern.match(str(image_id).strip().replace("\\", "/"))
        if not m:
            raise ValueError(f"image_id {image_id!r} does not follow the {self.name} scheme "
                             f"{self.image_id}")
        return m

    @staticmethod
    def scene_unit(frame_id: str) -> tuple[str, str]:
        """:meth:`unit_of` of a ``SCENE/FRAME`` id: its scene (else the frame itself)."""
        parts = str(frame_id).split("/")
        if len(parts) == 2:
            return parts[0], "scene"
        return str(frame_id), "frame"

    # ----- data root --------------------------------------------------------------------------
    def root_marker(self) -> str:
        """The file whose absence says a folder is not this dataset's root, for messages."""
        raise NotImplementedError

    def has_layout(self, folder: Path) -> bool:
        """Whether ``folder`` holds this dataset's root layout (its lists only; no annotation
        is read)."""
        raise NotImplementedError

    def gt_from_root(self) -> bool:
        """Whether CSV predictions are the natural input (GT from the data root), so that an
        empty predictions folder is read as CSV."""
        return self.default_format == "csv"

    # ----- ground truth -----------------------------------------------------------------------
    def load_gt(self, data_root, problems=None):
        """The :class:`~posebench.datasets.wild6d.GroundTruth` under ``data_root``."""
        raise NotImplementedError

    def with_symmetry(self, gt):
        """``gt`` (a :class:`~posebench.records.BoxTable`) with the rows that carry no symmetry
        label of their own labelled from :attr:`symmetries` (unchanged without a table)."""
        if not self.symmetries or len(gt) == 0:
            return gt
        import dataclasses

        import numpy as np

        from posebench.records import symmetry_labels

        table = dict(self.symmetries)
        own = np.asarray(gt.symmetry, dtype=object).copy()
        for i, (label, cat) in enumerate(zip(own.tolist(), gt.category.tolist())):
            if label is None and cat in table:
                own[i] = table[cat]
        return dataclasses.replace(gt, symmetry=symmetry_labels(own, len(gt)))

    def accepted_categories(self, gtset) -> tuple:
        """The categories a prediction may name, given the loaded GT (``gtset``, a
        :class:`~posebench.datasets.common.GroundTruth`, or ``None`` without data root):
        :attr:`categories` by default; a dataset whose classes are listed in its data overrides
        it."""
        return self.categories

    def evaluated_categories(self, present) -> tuple:
        """The categories evaluated when the GT holds ``present`` (results pickles):
        :attr:`categories` by default."""
        return self.categories

    def frame_gt(self, data_root):
        """The GT of the evaluation frames for methods that read RGB-D frames
        (:attr:`has_frames`)."""
        raise NotImplementedError(f"{self.name} has no RGB-D frames for methods")

    # ----- frames for methods -----------------------------------------------------------------
    def frame_refs(self, data_root, categories=None) -> tuple[list, dict]:
        """What a method runs on (:attr:`has_frames`): ``(refs, info)``, the references of the
        evaluation frames in the harness' order (one per frame; one per GT object, carrying its
        ``instance_id``, where the protocol evaluates per GT object) and ``info = {"categories":
        (...), "counts": {...}, "notes": [...]}``. A reference has ``image_id``, ``category``
        and ``path(kind)`` (``rgb``, ``depth``, ``mask``, ``nocs``: a path no folder holds for a
        kind the layout lacks). ``categories`` restricts them (:meth:`select_categories`).

        Raises:
            PosebenchError: no frames for methods, not this dataset's layout, unknown category.
        """
        from posebench.errors import PosebenchError

        raise PosebenchError(f"methods cannot read {self.name} frames: posebench has no frame "
                             "reader for it", field="dataset")

    def read_observation(self, ref, cache=None):
        """The :class:`posebench.datasets.frames.Observation` of one of :meth:`frame_refs`'
        references (``cache``: the run's :class:`~posebench.datasets.frames.MetaCache`, for
        what several frames share). Default: the reference's own reader, ``ref.observe(cache)``.

        Raises:
            posebench.datasets.frames.FrameFailure: missing or unreadable files.
        """
        return ref.observe(cache)

    def select_categories(self, available, categories=None) -> tuple:
        """``available`` cut to ``categories`` (case and blanks ignored; ``None`` or empty: all),
        in ``available``'s order; a category not in it is one
        :class:`~posebench.errors.PosebenchError`."""
        from posebench.errors import PosebenchError

        cats = tuple(available)
        if not categories:
            return cats
        want = [str(c).strip().lower() for c in categories]
        unknown = [c for c in want if c not in cats]
        if unknown:
            raise PosebenchError(f"categor{'y' if len(unknown) == 1 else 'ies'} "
                                 f"{', '.join(unknown)} not in this {self.name} test set "
                                 f"(it has: {', '.join(cats)})", field="categories")
        return tuple(c for c in cats if c in want)

    def gt_shapes(self, data_root, obj_models=None):
        """A :class:`posebench.shapes.ShapeSource` for the GT meshes, or ``(None, reason)``
        when the dataset has none; see :mod:`posebench.shapes`."""
        return None, f"no ground-truth shapes known for dataset '{self.name}'"

    def visible_fractions(self, data_root, gt):
        """The visible fraction of each row of ``gt`` for the failure breakdown: a
        :class:`posebench.visibility.Visibility` (``docs/breakdown.md``). Default: none, with
        the reason (a dataset with per-instance masks and GT meshes overrides it)."""
        from posebench.errors import PosebenchError
        from posebench.visibility import Visibility

        try:
            src, why = self.gt_shapes(data_root)
        except PosebenchError as err:
            src, why = None, err.message
        if src is None:
            return Visibility(None, f"no visible fractions for {self.name}: the full silhouette "
                              f"needs the GT meshes ({why or 'none known'})")
        return Visibility(None, f"no visible fractions for {self.name}: posebench reads no "
                          "per-instance visible masks of it")

    def rgb_reader(self, data_root):
        """This dataset's own reader of the RGB frames under ``data_root``: a function
        ``image_id -> (rgb (H, W, 3) uint8, K (3, 3))``, or ``None`` (the default): then
        :func:`posebench.datasets.rgb.rgb_reader` reads the frames methods read
        (:attr:`has_frames`), else there are no RGB frames posebench reads."""
        return None


# ----- the Wild6D layout ---------------------------------------------------------------------
_WILD = re.compile(r"^([^/\s]+)/([^/\s]+)/([^/\s]+)/([0-9]+)$")
# a test-list path: [prefix/]<cat>/<obj>/<seq>/(images|rgbd)/<frame>.jpg
_WILD_PATH = re.compile(r"^(?:.*/)?([^/\s]+)/([^/\s]+)/([^/\s]+)/(?:images|rgbd)/([0-9]+)"
                        r"\.(?:jpg|jpeg|png)$", re.IGNORECASE)

WILD_SCHEME = "<category>/<object>/<sequence>/<frame>, e.g. bottle/0001/1/12"


@dataclass(frozen=True)
class VideoDataset(Dataset):
    """Wild6D-layout ids and root (see the module docstring)."""

    image_id: str = WILD_SCHEME
    has_frames: bool = True
    video_ids: bool = True
    pickle_flavour: str = "wild6d"

    def canonical_image_id(self, image_id: str) -> str:
        s = str(image_id).strip().replace("\\", "/")
        m = _WILD.match(s) or _WILD_PATH.match(s)
        if not m:
            raise ValueError(f"image_id {image_id!r} does not follow the {self.name} scheme "
                             f"{self.image_id}")
        cat, obj, seq, frame = m.groups()
        return f"{canonical_category(cat)}/{obj}/{seq}/{int(frame)}"

    def image_id_from_result_name(self, stem: str) -> str | None:
        s = stem[len("results_"):] if stem.startswith("results_") else stem
        parts = s.split("_")
        if len(parts) < 4 or not (parts[-1].isascii() and parts[-1].isdigit()) or not parts[0]:
            return None
        cat = canonical_category(parts[0])
        obj = "_".join(parts[1:-2])
        seq = parts[-2]
        if not obj or not seq:
            return None
        return f"{cat}/{obj}/{seq}/{int(parts[-1])}"

    def image_id_from_image_path(self, path: str) -> str | None:
        parts = [p for p in str(path).replace("\\", "/").split("/") if p]
        try:
            return self.canonical_image_id("/".join(parts[-4:])) if len(parts) >= 4 else None
        except ValueError:
            return None

    def category_of_image_id(self, image_id: str) -> str | None:
        return canonical_category(image_id.split("/")[0]) if "/" in image_id else None

    def unit_of(self, frame_id: str) -> tuple[str, str]:
        parts = str(frame_id).split("/")
        if len(parts) == 4:
            return "/".join(parts[:3]), "video"
        return str(frame_id), "frame"

    def root_marker(self) -> str:
        return "test_list_<cat>.txt"

    def frame_refs(self, data_root, categories=None) -> tuple[list, dict]:
        """The Wild6D-layout frames (:func:`posebench.datasets.observation.wild6d_frame_refs`)."""
        from posebench.datasets.observation import wild6d_frame_refs

        return wild6d_frame_refs(self, data_root, categories)

    def read_observation(self, ref, cache=None):
        """The Wild6D-layout reader (:func:`posebench.datasets.observation.load_observation`)."""
        from posebench.datasets.observation import load_observation

        return load_observation(ref, meta_cache=cache)

    def has_layout(self, folder: Path) -> bool:
        try:
            return folder.is_dir() and any(folder.glob("test_list_*.txt"))
        except OSError:
            return False


# ----- the NOCS layout -----------------------------------------------------------------------
@dataclass(frozen=True)
class SceneDataset(Dataset):
    """NOCS ids ``<scene>/<frame>`` under a Shape-Prior ``data/`` root.

    Attributes (besides :class:`Dataset`'s):
        folder: the sub-folder of ``data/`` (``Real``, ``CAMERA``).
        subset: the split's folder and results-name prefix (``test``, ``val``).
        list_name: the split's list file under ``folder``.
        scene_prefix: the scene folders' prefix (``scene_`` or none).
        scene_digits: the zero padding of unprefixed scene numbers.
        result_lead: what may precede the scene in a results-file stem (a regex).
    """

    default_format: str = "nocs-pkl"
    folder: str = ""
    subset: str = ""
    list_name: str = ""
    scene_prefix: str = ""
    scene_digits: int = 0
    result_lead: str = ""

    def _id_pattern(self):
        lead = rf"(?:{re.escape(self.folder.lower())}/)?(?:{re.escape(self.subset)}/)?"
        return re.compile(rf"^{lead}{re.escape(self.scene_prefix)}([0-9]+)/([0-9]+)$",
                          re.IGNORECASE)

    def _id(self, scene: str, frame: str) -> str:
        sc = int(scene)
        head = f"{self.scene_prefix}{sc}" if self.scene_prefix else f"{sc:0{self.scene_digits}d}"
        return f"{head}/{int(frame):04d}"

    def canonical_image_id(self, image_id: str) -> str:
        s = str(image_id).strip().replace("\\", "/")
        m = self._id_pattern().match(s)
        if not m:
            raise ValueError(f"image_id {image_id!r} does not follow the {self.name} scheme "
                             f"{self.image_id}")
        return self._id(m.group(1), m.group(2))

    def legacy_result_name(self, image_id: str) -> str:
        return f"results_{self.subset}_{image_id.replace('/', '_')}.pkl"

    def image_id_from_result_name(self, stem: str) -> str | None:
        s = stem[len("results_"):] if stem.startswith("results_") else stem
        m = re.match(rf"^{self.result_lead}{re.escape(self.scene_prefix)}([0-9]+)_([0-9]+)$",
                     s, re.IGNORECASE)
        return self._id(m.group(1), m.group(2)) if m else None

    def image_id_from_image_path(self, path: str) -> str | None:
        parts = [p for p in str(path).replace("\\", "/").split("/") if p]
        try:
            return self.canonical_image_id("/".join(parts[-2:])) if len(parts) >= 2 else None
        except ValueError:
            return None

    def unit_of(self, frame_id: str) -> tuple[str, str]:
        return self.scene_unit(frame_id)

    def root_marker(self) -> str:
        return f"{self.folder}/{self.list_name}"

    def has_layout(self, folder: Path) -> bool:
        try:   # what the loader accepts: data/ or data/<folder>/
            return any((base / self.list_name).is_file() or (base / self.subset).is_dir()
                       for base in (folder / self.folder, folder))
        except OSError:
            return False
