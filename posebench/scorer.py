"""Score a predictions folder into the content of a score file: the library twin of
``posebench score`` (which adds argument checks, the data-root variables and the printing)::

    from posebench.scorer import score_predictions
    scored = score_predictions("preds/", "wild6d", "exact", data_root="Wild6D/test_set")
    scored.report["metrics"]["mean"]["10deg5cm"], len(scored.warnings)

The steps, in the order of the file's keys: read the ground truth and the predictions
(:func:`posebench.datasets.load_eval_set`), the sanity checks
(:func:`posebench.sanity.check_evalset`, beside the scoring when ``jobs`` allows),
:func:`posebench.scoring.evaluate`, the JSON report (:func:`posebench.scoring.to_json`), the
protocol's own blocks (:meth:`~posebench.protocols.base.Protocol.report_blocks`, e.g. a second
official table), the ``timing`` block, the ``warnings``, and on request the bootstrap intervals
(``ci``, :func:`posebench.statistics.bootstrap_ci`), the shape metrics (``shape``,
:func:`posebench.scoring.shape.score_shapes`), the failure breakdown (``breakdown``,
:func:`posebench.scoring.breakdown.breakdown_of`) and the official tool's own result file
(:meth:`~posebench.protocols.base.Protocol.native_document`). The same arguments give the same
report, byte for byte once written with :func:`posebench.scoring.dumps`, as the command.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Scored", "check_native", "meta_of", "score_predictions"]


@dataclass
class Scored:
    """The outcome of :func:`score_predictions`.

    Attributes:
        report: the score file's content (``posebench.scoring.dumps(report)`` is the file).
        warnings: the sanity warnings (:class:`posebench.sanity.Warning`), also in
            ``report["warnings"]``; empty when none.
        evalset: the ground truth and predictions that were scored.
        protocol: the :class:`posebench.protocols.base.Protocol` used.
        native: with ``native=True``, the text of the official tool's own result file
            (:meth:`~posebench.protocols.base.Protocol.native_document`); else ``None``.
    """

    report: dict
    warnings: list = field(default_factory=list)
    evalset: object = None
    protocol: object = None
    native: str | None = None


def meta_of(evalset, preds) -> dict:
    """The method's ``meta`` block of a report: the input's own (results pickles' or a CSV's),
    else ``preds/meta.json`` when there is one, else ``{}``."""
    meta = getattr(evalset, "meta", None)
    if isinstance(meta, dict):
        return dict(meta)
    path = Path(preds) / "meta.json"
    if path.is_file():
        from posebench.formats.predictions import read_meta

        return dict(read_meta(path))
    return {}


def score_predictions(preds, dataset: str, protocol="exact", *, data_root=None,
                      fmt: str = "auto", categories=None, force_dataset: bool = False,
                      per_video: bool = True, jobs: int | None = 1, progress: bool = False,
                      notes: tuple = (), strict: bool = False, ci: bool = False,
                      resamples: int | None = None, seed: int | None = None,
                      shape: bool = False, shape_samples: int | None = None,
                      native: bool = False, breakdown: bool = False) -> Scored:
    """Score ``preds`` (a predictions folder or file, or a folder of results pickles) against
    ``dataset``'s ground truth under ``protocol`` (a name or a Protocol).

    Args:
        data_root: the dataset's root (as given; no environment variable is read here).
        fmt, categories, force_dataset: as ``posebench score --format / --categories /
            --force-dataset``.
        per_video: the per-video breakdown (``--no-per-video`` is ``False``).
        jobs: worker processes (``1``: none, the default of the library; ``0``/``None``: all
            cores; the command passes its ``--jobs``).
        notes: notes put first in the report's ``notes`` (e.g. where the data root came from).
        strict: stop after the warnings when there are any: the report then has no
            ``warnings``, ``ci`` or ``shape`` block (the command prints the warnings and exits 1).
        ci, resamples, seed: add the bootstrap intervals (``--ci``; defaults of
            :mod:`posebench.statistics`).
        shape, shape_samples: add the shape metrics (``--shape``).
        breakdown: add the failure breakdown (``--breakdown``;
            :func:`posebench.scoring.breakdown.breakdown_of`, ``docs/breakdown.md``).
        native: also make the official tool's own result file (``--native-out``; refused with
            a PosebenchError, before any work, for a protocol that has none).

    Raises:
        PosebenchError: bad input, naming the file, row and field.
    """
    from posebench import parallel
    from posebench.datasets import load_eval_set
    from posebench.protocols import get_protocol
    from posebench.sanity import check_evalset
    from posebench.scoring import evaluate, to_json
    from posebench.timing import timing_summary

    proto = get_protocol(protocol) if isinstance(protocol, str) else protocol
    if native:
        check_native(proto)
    with parallel.using_jobs(jobs):
        evalset = load_eval_set(dataset, preds, data_root=data_root, fmt=fmt,
                                categories=categories, force_dataset=force_dataset)
        for note in reversed(tuple(notes)):
            evalset.info.setdefault("notes", []).insert(0, note)
        # the sanity checks read the input only: on another core, beside the scoring
        sanity = parallel.Background(check_evalset, evalset,
                                     inline=len(evalset.pred) < parallel.BACKGROUND_MIN_ROWS)
        scores = evaluate(evalset, proto, progress=progress, per_video=per_video, jobs=jobs,
                          keep_pairs=breakdown)
    report = to_json(scores, meta=meta_of(evalset, preds))
    report.update(proto.report_blocks(evalset, scores, jobs=jobs))  # a protocol's own tables
    # the predictions' `time` column per method: median and total seconds per image
    report["timing"] = timing_summary(evalset.pred.image_id, evalset.pred.time)
    warnings = list(sanity.result())
    out = Scored(report, warnings, evalset, proto)
    if strict and warnings:
        return out
    report["warnings"] = [w.to_json() for w in warnings]
    if ci:
        from posebench import statistics

        n = statistics.DEFAULT_RESAMPLES if resamples is None else resamples
        report["ci"] = statistics.bootstrap_ci(
            report, n_resamples=statistics.check_resamples(n),
            seed=statistics.DEFAULT_SEED if seed is None else seed)
    if shape:
        from posebench.scoring.shape import score_shapes

        report["shape"] = score_shapes(evalset, proto, gt_samples=shape_samples)
    if breakdown:
        from posebench.scoring.breakdown import breakdown_of

        # the scoring run's own pair values (not computed again)
        with parallel.using_jobs(jobs):
            report["breakdown"] = breakdown_of(evalset, proto, data_root=data_root,
                                               pairs=scores.pairs)
        scores.pairs = None
    if native:
        out.native = proto.native_document(evalset, report)
    return out


def check_native(proto) -> None:
    """Refuse (PosebenchError) a request for the native result file of a protocol without one."""
    if proto.native_format() is None:
        from posebench.errors import PosebenchError
        from posebench.protocols import native_protocols

        have = native_protocols()
        raise PosebenchError(f"--native-out: protocol {proto.name} has no native result file "
                             f"(protocols with one: {', '.join(have) or 'none'})")
