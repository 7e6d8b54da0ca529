"""``posebench site``: a static leaderboard website from the boards (see posebench.tools.site)."""
from __future__ import annotations


def register(sub):
    from posebench.cli.options import add_out_force, add_resamples, add_seed

    p = sub.add_parser(
        "site", help="write a static leaderboard website from the boards",
        description="Write a static website (plain HTML, CSS and a little JavaScript; works from "
                    "file:// with no network) with one sortable table per dataset and protocol, "
                    "a page per method and an index. Score files next to the boards (or under "
                    "--scores) give the method pages their curves, intervals and meta fields.")
    p.add_argument("--boards", default=None, metavar="DIR",
                   help="folder of leaderboards (*.json); default: $POSEBENCH_BOARDS_DIR, else "
                        "results/leaderboards of the checkout, when it exists")
    p.add_argument("--scores", action="append", default=[], metavar="DIR",
                   help="also search this folder (recursively) for the score files behind the "
                        "entries; repeatable (the boards folder is always searched)")
    p.add_argument("--published", nargs="*", default=None, metavar="NAME",
                   help="add published rows: these tables of results/published (%(published)s; "
                        "default: %(site_published_and)s, the method comparisons)")
    add_out_force(p, metavar="SITE", required=True,
                  help="output folder; refused when it exists and is not empty, unless --force "
                       "and it holds a site written by this command",
                  force_help="replace a previous site in --out")
    p.add_argument("--decimals", type=int, default=1,
                   help="decimals shown for scored values (default 1; the exact value is in "
                        "each cell's tooltip)")
    p.add_argument("--ci", action="store_true",
                   help="entries whose score file has no intervals get 95%% bootstrap intervals "
                        "computed from its records (as `posebench table --ci`)")
    add_resamples(p, "for --ci", default=1000)
    add_seed(p, "for --ci")
    p.add_argument("--thumbnails", default=None, metavar="PREDS_DIR",
                   help="folder of predictions folders named by method (as the demo's preds/): "
                        "the method pages of those entries show the frame of the largest "
                        "rotation error per category, drawn by `posebench show` (needs "
                        "--data-root)")
    p.add_argument("--data-root", default=None, metavar="DIR",
                   help="for --thumbnails: the dataset root holding the frames")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    import os

    from posebench.errors import PosebenchError
    from posebench.paths import boards_dir
    from posebench.tools.site.build import build_site

    if not 0 <= args.decimals <= 6:
        raise PosebenchError("--decimals must be between 0 and 6")
    boards = args.boards
    if boards is None:
        default = boards_dir()
        if default.is_dir():
            boards = default
        elif args.published is None:   # nothing at all to show: say so once, with the way out
            from posebench.paths import ENV_BOARDS_DIR

            where = (f"no {default} folder (from ${ENV_BOARDS_DIR})"
                     if os.environ.get(ENV_BOARDS_DIR) else
                     f"no {default} folder here, no --boards and no ${ENV_BOARDS_DIR}")
            scores = ("; score files (--scores) are shown through the board entries that "
                      "`posebench leaderboard add` records" if args.scores else "")
            raise PosebenchError(f"nothing to show: {where}{scores}; pass --boards DIR, or "
                                 "--published for a site of the published numbers only")
        else:
            print(f"note: no {default} folder; the site shows published numbers only")
    thumbs = None
    if getattr(args, "thumbnails", None) is not None:
        thumbs = _thumbnails(args.thumbnails, args.data_root)
    build_site(args.out, boards_dir=boards, score_dirs=args.scores, published=args.published,
               force=args.force, decimals=args.decimals,
               ci_resamples=args.resamples if args.ci else None, ci_seed=args.seed,
               thumbnails=thumbs)
    return 0


def _thumbnails(preds_dir, data_root):
    """The function the site builder calls per scored entry: the worst frames of
    ``<preds_dir>/<method>/`` (``posebench.tools.show``), or none when there is no such folder
    or no image (a note says why)."""
    from pathlib import Path

    from posebench.errors import PosebenchError
    from posebench.tools.show.pipeline import worst_thumbnails

    root = Path(preds_dir)
    if not root.is_dir():
        raise PosebenchError("--thumbnails: not a folder", file=root)
    if data_root is None:
        raise PosebenchError("--thumbnails needs --data-root (the frames are read from it)")

    def pictures(dataset, protocol, method):
        folder = root / method
        if not folder.is_dir():
            return []
        try:
            return worst_thumbnails(folder, dataset, data_root, protocol, full=True)
        except PosebenchError as err:
            print(f"note: no thumbnails for {method} ({dataset}, {protocol}): {err.format()}")
            return []

    return pictures
