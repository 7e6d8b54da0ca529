"""``posebench compare A.json B.json``: is B's gain over A larger than the resampling noise?

Paired bootstrap over the same videos (Wild6D, synth) or scenes (REAL275, CAMERA25) of the
difference B - A of every headline AP, per category and the mean (``posebench.statistics``,
``docs/statistics.md``). Prints a table; ``--out`` writes the JSON.
"""
from __future__ import annotations

import argparse


def register(sub):
    from posebench.cli.options import add_out_force, add_resamples, add_seed

    p = sub.add_parser(
        "compare", help="paired bootstrap of the difference between two score files",
        description="Paired bootstrap over the same videos / scenes of B - A for every headline "
                    "AP (per category and mean): the difference, its 95 % interval, and the "
                    "fraction of resamples in which B is not better (a tie counts as not better; "
                    "differences within floating-point noise are 0). Both score files must come "
                    "from `posebench score` on the same dataset, protocol and ground truth.")
    p.add_argument("a", metavar="A.json", help="score file of the baseline")
    p.add_argument("b", metavar="B.json", help="score file of the method compared with it")
    p.add_argument("--metrics", metavar="KEYS", default=None,
                   help="comma-separated headline keys (default all: iou25,iou50,iou75,"
                        "5deg2cm,5deg5cm,10deg2cm,10deg5cm,10deg10cm)")
    add_resamples(p)
    add_seed(p, default=None)
    add_out_force(p, metavar="F.json", help="write the JSON result here")
    p.set_defaults(func=run)
    return p


def _read(path):
    import os
    from pathlib import Path

    from posebench.errors import PosebenchError
    from posebench.jsonio import read_json

    p = Path(path)
    if p.is_dir():
        raise PosebenchError("expected a score file (JSON written by `posebench score --out`), "
                             "got a folder", file=p)
    if not os.path.lexists(p):
        raise PosebenchError("no such score file", file=p)
    from posebench.scorefiles import not_a_score_file

    rep = read_json(p, what="score file", lead="not a score file: ")
    why = not_a_score_file(rep)  # another JSON of posebench's, named by what it is
    if why is not None:
        raise PosebenchError(why, file=p)
    return rep


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from posebench import statistics as st
    from posebench.errors import PosebenchError
    from posebench.fileio import write_file

    out = Path(args.out) if args.out else None
    if out is not None and out.is_dir():
        raise PosebenchError("--out must be a file path, not a folder", file=out)
    if out is not None:
        from posebench.fileio import check_overwrite

        check_overwrite(out, getattr(args, "force", False))
    keys = st.HEADLINE_KEYS if not args.metrics else tuple(
        k.strip() for k in args.metrics.split(",") if k.strip())
    if not keys:
        raise PosebenchError("--metrics: no metric given", field="metrics")
    from posebench.cli.options import resamples_value, seed_value

    n, seed = resamples_value(args.resamples), seed_value(args.seed)
    a, b = _read(args.a), _read(args.b)
    try:
        res = st.compare(a, b, metrics=keys, n_resamples=n, seed=seed)
    except st.StatisticsError as exc:
        raise PosebenchError(str(exc)) from None
    import json

    if out is not None:
        write_file(out, json.dumps(res, indent=1, allow_nan=False) + "\n")
    print(st.format_compare(res, name_a=a.get("method") or Path(args.a).name,
                            name_b=b.get("method") or Path(args.b).name))
    if out is not None:
        print(f"comparison written to {out}")
    return 0
