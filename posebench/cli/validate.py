"""``posebench validate PREDS --dataset D [--data-root DIR] [--format ...]``: check, don't score.

Lists every problem of a submission, one line each (``error: <file>, row <n>, field '<col>':
<what is wrong>``), then warnings about what will be ignored (predictions on frames that are not
evaluation frames, skipped files, ...), then one summary line (``OK: ...`` / ``FAILED: ...``), all
on stdout. Exit code 2 if there is any problem, 0 otherwise; with problems, stderr gets the
usual single ``posebench: error: ...`` line (their number and the first one). A fatal error
(unknown dataset, missing folder, unreadable data root) is that single stderr line alone.

With the ground truth at hand (``--data-root`` or its environment variable), the predictions are
also matched to the GT (same frame and category, nearest centre) and checked for convention
mistakes (:mod:`posebench.sanity`: half-extents, normalised sizes, wrong units, transposed or
flipped rotations, a mirrored camera, categories without predictions, predictions that may be
of another split than the GT), reported as ``warning:`` lines with the numbers. A submission of
which not one prediction is scored (an empty folder, files without rows, every prediction
ignored) is one ``warning:`` line saying why and how many evaluation frames get no prediction.
``--strict`` makes any warning exit 1.
"""
from __future__ import annotations


def register(sub):
    p = sub.add_parser(
        "validate", help="check a predictions folder without scoring it",
        description="Check a predictions folder (standard CSV format or NOCS-style results "
                    "pickles) and list every problem: file, row, column, what is wrong. "
                    "Exit code 2 if there is any problem, 0 otherwise.")
    p.add_argument("preds", metavar="PREDS", help="predictions folder or file")
    p.add_argument("--dataset", required=True,
                   help="%(datasets_or)s")
    p.add_argument("--data-root", metavar="DIR", default=None,
                   help="dataset folder with the ground truth (for CSV predictions; without it "
                        "the predictions are checked on their own); %(data_root_env)s")
    p.add_argument("--categories", nargs="+", metavar="CAT", default=None,
                   help="check only these categories (as `posebench score --categories`)")
    p.add_argument("--force-dataset", action="store_true",
                   help="accept a meta.json naming another, incompatible dataset")
    p.add_argument("--strict", action="store_true",
                   help="warnings are errors: exit 1 when there is a warning (a suspected "
                        "convention mistake, no prediction to score, ground truth that may be "
                        "another split; notes about ignored files or rows do not count) and no "
                        "error")
    p.add_argument("--format", dest="fmt", default="auto", metavar="FMT",
                   help="%(input_formats)s (default auto)")
    p.add_argument("--max-problems", type=int, default=0, metavar="N",
                   help="print at most N problems (default 0 = all); the summary counts all")
    p.add_argument("--quiet", action="store_true", help="print only the summary line")
    p.set_defaults(func=run)
    return p


#: Sanity warnings that are not convention mistakes, as the summary line counts them.
NOT_CONVENTION = {"no-predictions": "no prediction to score",
                  "other-split": "the ground truth may be another split"}



def run(args) -> int:
    import sys

    from posebench.datasets import check_submission
    from posebench.cli.options import data_root_for
    from posebench.errors import PosebenchError
    from posebench.sanity import check_evalset
    from posebench.text import plural

    if args.max_problems < 0:
        raise PosebenchError(f"must be >= 0 (0 = all), got {args.max_problems}",
                             field="max-problems")
    data_root, root_note = data_root_for(args.dataset, args.data_root, args.preds, args.fmt)
    problems, es = check_submission(args.dataset, args.preds, data_root=data_root,
                                    fmt=args.fmt, categories=args.categories,
                                    force_dataset=args.force_dataset)
    notes = ([root_note] if root_note else []) + list(es.info.get("notes", []))
    sanity = check_evalset(es)
    warnings = [" ".join(str(n).split()) for n in notes] + [w.message for w in sanity]
    c = es.counts
    if not args.quiet:
        shown = problems if args.max_problems <= 0 else problems[: args.max_problems]
        for err in shown:
            print(f"error: {err}")
        if len(shown) < len(problems):
            print(f"error: ... and {plural(len(problems) - len(shown), 'more problem')}")
        for w in warnings:
            print(f"warning: {w}")
    files = {str(getattr(e, "file", None)) for e in problems if getattr(e, "file", None)}
    parts = [f"{plural(len(es.info.get('files', [])), 'file')} read ({es.info.get('format')})"]
    if "pred_rows_read" in c:
        parts.append(plural(c["pred_rows_read"], "prediction row"))
    parts.append(f"{plural(c.get('predictions', 0), 'prediction')} kept on "
                 f"{plural(c.get('frames', 0), 'evaluation frame')} with "
                 f"{plural(c.get('gt_objects', 0), 'GT object')}")
    ignored = sum(int(c.get(k, 0)) for k in ("pred_ignored_not_eval_frame",
                                             "pred_ignored_unknown_frame",
                                             "pred_ignored_category",
                                             "pred_ignored_background"))
    if ignored:
        parts.append(f"{plural(ignored, 'prediction')} ignored")
    if c.get("files_skipped"):
        parts.append(f"{plural(c['files_skipped'], 'file')} skipped")
    if problems:
        print(f"FAILED: {plural(len(problems), 'problem')} in {plural(len(files), 'file')}; "
              + "; ".join(parts))
        sys.stdout.flush()
        print(f"posebench: error: validation failed with {plural(len(problems), 'problem')}; "
              f"first: {problems[0]}", file=sys.stderr)
        return 2
    mistakes = [w for w in sanity if w.code not in NOT_CONVENTION]
    if mistakes:
        parts.append(f"{plural(len(mistakes), 'suspected convention mistake')} (warnings above)")
    parts += [f"{NOT_CONVENTION[w.code]} (warning above)" for w in sanity
              if w.code in NOT_CONVENTION]
    if args.strict and sanity:
        print(f"FAILED (--strict): no problems but {plural(len(sanity), 'warning')}; "
              + "; ".join(parts))
        return 1
    print("OK: no problems; " + "; ".join(parts))
    return 0
