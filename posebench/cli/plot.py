"""``posebench plot``: AP curves (IoU, rotation, translation thresholds) of score files."""
from __future__ import annotations


def register(sub):
    p = sub.add_parser(
        "plot", help="plot AP against IoU, rotation and translation thresholds (PNG and PDF)",
        description="One figure per curve family with a panel per category and one for the "
                    "mean, several methods overlaid, plus overview.png/pdf with the means.")
    p.add_argument("scores", nargs="+", metavar="SCORES.json",
                   help="score files written by `posebench score`")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the figures")
    p.add_argument("--name", action="append", default=[], metavar="NAME",
                   help="method name per score file, in order (default: meta.method, else the "
                        "file stem)")
    p.add_argument("--formats", default="png,pdf", metavar="FMT,FMT",
                   help="image formats (default png,pdf; svg also possible)")
    p.add_argument("--kind", default="ap", choices=["ap", "acc", "ap_gated", "acc_gated"],
                   help="which curves: AP (default), accuracy, or their IoU-gated variants")
    p.add_argument("--allow-mixed-protocols", action="store_true",
                   help="overlay curves of different protocols (the legend names each)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from posebench.plots import CI_NOTE, plot_scores
    from posebench.tables import load_many

    scores = load_many(args.scores, args.name)
    formats = tuple(f.strip().lower() for f in args.formats.split(",") if f.strip())
    written = plot_scores(scores, args.out, kind=args.kind, formats=formats,
                          allow_mixed_protocols=args.allow_mixed_protocols)
    for path in written:
        print(f"wrote {path}")
    print(f"note: {CI_NOTE}")
    return 0
