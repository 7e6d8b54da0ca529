"""Ground truth of a posebench ``synth`` benchmark: the Wild6D layout plus a ``synth.json``.

``posebench synth`` (``posebench/tools/synth/``) writes the test split in exactly the Wild6D
``test_set/`` layout (``posebench.datasets.wild6d``) and a ``synth.json`` describing how it was
generated. ``--data-root`` is that ``test_set/`` folder; ``synth.json`` is looked up in it and in
its parent folder (the generator's output root). Its absence is an error (it is what makes a
folder a ``synth`` dataset; a genuine Wild6D folder is ``--dataset wild6d``).

Differences from ``wild6d``:

- categories: ``synth.json``'s ``categories`` list if it has one, else every NOCS category with
  a ``test_list_<cat>.txt``, in NOCS order;
- mug handle visibility is taken from an annotation's ``handle_visibility`` key when present
  (else visible);
- ``EvalSet.info["synth"]`` carries the ``synth.json`` content.
"""
from __future__ import annotations

from pathlib import Path

from posebench.datasets.common import GroundTruth
from posebench.datasets.wild6d import load_wild6d
from posebench.errors import PosebenchError
from posebench.provenance import find_synth_json  # noqa: F401 (re-exported)
from posebench.records import NOCS_CATEGORIES


def load_synth(data_root, *, problems: list | None = None) -> GroundTruth:
    """Read the GT of a ``synth`` test split (see the module docstring)."""
    root = Path(data_root)
    if not root.is_dir():
        raise PosebenchError("--data-root is not a folder (expected the synth test_set/ folder)",
                             file=root)
    sj = find_synth_json(root)
    if sj is None:
        raise PosebenchError(
            "no synth.json in this folder or its parent: not a posebench synth dataset "
            "(for a real Wild6D test_set/ use --dataset wild6d)", file=root)
    from posebench.jsonio import read_json

    info = read_json(sj, what="synth.json", lead="cannot read synth.json: ")
    if not isinstance(info, dict):
        raise PosebenchError(f"must hold a JSON object, got {type(info).__name__}", file=sj)
    cats = info.get("categories")
    if cats is not None:
        if not isinstance(cats, list) or not all(isinstance(c, str) for c in cats):
            raise PosebenchError("must be a list of category names", file=sj, field="categories")
        unknown = [c for c in cats if c not in NOCS_CATEGORIES]
        if unknown:
            from posebench.text import unknown as unknown_message

            raise PosebenchError(unknown_message("category", unknown, NOCS_CATEGORIES,
                                                 kinds="categories"), file=sj, field="categories")
        categories = tuple(c for c in NOCS_CATEGORIES if c in cats)
    else:
        categories = tuple(c for c in NOCS_CATEGORIES if (root / f"test_list_{c}.txt").is_file())
        if not categories:
            raise PosebenchError("no test_list_<cat>.txt in this folder", file=root)
    gt = load_wild6d(root, categories=categories, dataset="synth", problems=problems,
                     handle_from_annotation=True)
    gt.info["synth"] = info
    gt.info["synth_json"] = str(sj)
    return gt


# ----- the dataset ---------------------------------------------------------------------------
from posebench.datasets.base import VideoDataset  # noqa: E402  (after the reader it uses)


class Synth(VideoDataset):
    """``posebench synth`` data in the Wild6D layout (:mod:`posebench.datasets.base`); the
    categories are those of its ``synth.json``."""

    def load_gt(self, data_root, problems=None) -> GroundTruth:
        return load_synth(data_root, problems=problems)

    def frame_gt(self, data_root) -> GroundTruth:
        return load_synth(data_root)

    def evaluated_categories(self, present) -> tuple:
        present = set(present)
        return tuple(c for c in NOCS_CATEGORIES if c in present) or NOCS_CATEGORIES

    def gt_shapes(self, data_root, obj_models=None):
        """The generated meshes, metric: ``obj_models/<object>/<instance>.obj`` of the split
        (the model key is ``<category>/<object>`` of the frame id)."""
        from posebench.shapes import NEEDS_DATA_ROOT, ShapeSource

        if data_root is None:
            return None, NEEDS_DATA_ROOT

        def mesh(folder, category, key):
            obj, _, inst = key.partition("/")
            return folder / obj / f"{inst}.obj"

        folder = Path(obj_models) if obj_models is not None else Path(data_root) / "obj_models"
        return ShapeSource(folder, mesh, model_from_image_id=True, metric_meshes=True), ""

    def visible_fractions(self, data_root, gt):
        """The visible fractions (:mod:`posebench.visibility`) from each frame's
        ``images/<frame>-mask.png`` (the annotated object's mask, read by the frame reader's
        :func:`~posebench.datasets.observation.read_mask`) and the generated mesh. Only where the
        masks are exact: a split written by a preset without mask noise (:data:`EXACT_MASKS`)
        or with ``--clean-masks``; the other presets' masks are a segmenter's."""
        from posebench.datasets.observation import FrameFailure, MetaCache, read_mask
        from posebench.jsonio import read_json
        from posebench.shapes import GTShapes
        from posebench.visibility import Visibility, frame_fractions

        root = Path(data_root)
        sj = find_synth_json(root)
        info = read_json(sj, what="synth.json") if sj is not None else {}
        split = (info.get("splits") or {}).get("test") or {}
        if not (split.get("clean_masks") or info.get("preset") in EXACT_MASKS):
            return Visibility(None, "no visible fractions for this synth split: its masks are "
                              f"the {info.get('preset')} preset's segmenter masks (`posebench "
                              "synth --clean-masks` writes the exact visible masks)")
        shapes = GTShapes(self.name, root)
        if not shapes.available:
            return Visibility(None, f"no visible fractions for synth: {shapes.reason}")
        refs = {r.image_id: r for r in self.frame_refs(root)[0]}
        cache = MetaCache()

        def reader(image_id, rows):
            ref = refs.get(image_id)
            if ref is None:
                raise FrameFailure("missing_mask", f"{image_id} is not an evaluation frame here")
            mask = read_mask(ref.path("mask"))
            K = cache.K(ref.video)
            if len(rows) != 1:   # the mask is of the one annotated object of the frame
                return ["ambiguous_mask"] * len(rows), K
            return [mask], K

        return frame_fractions(gt, reader, lambda i: shapes.mesh(gt, i), what="synth")


#: The presets whose ``-mask.png`` are the exact visible masks (no segmenter noise).
EXACT_MASKS = ("camera",)

DATASET = Synth(
    "synth", NOCS_CATEGORIES, split="test", default_format="csv",
    data_root="the test_set/ folder written by `posebench synth` (synth.json in it or its parent)",
    description="posebench's procedural benchmark in the Wild6D layout; categories from "
                "synth.json",
    env_var="POSEBENCH_SYNTH", compatible=("wild6d",), synthetic=True)
