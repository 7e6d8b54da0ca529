"""``posebench demo``: the main job end to end on embedded default data (logic:
posebench.cli._demo_impl)."""

from __future__ import annotations


def register(sub):
    from posebench.cli.options import add_seed

    p = sub.add_parser("demo", help="run the end-to-end demo on generated default data",
                       description="Generate a small synth wild test split, run the baselines, "
                                   "score them under %(demo_protocols_and)s, print the tables "
                                   "and write score files, tables and plots.")
    p.add_argument("--out", default="results/demo", metavar="DIR",
                   help="output folder (default results/demo; a previous demo there is replaced)")
    add_seed(p)
    p.add_argument("--videos", type=int, default=2, help="videos per category (default 2)")
    p.add_argument("--frames", type=int, default=4, help="frames per video (default 4)")
    p.add_argument(
        "--reponet",
        default=None,
        metavar="CHECKPOINT",
        help="also run RePoNet from this checkpoint (see `reponet predict --checkpoint`)",
    )
    p.add_argument("--jobs", type=int, default=0, metavar="N",
                   help="worker processes drawing the site's worst-frame thumbnails (default 0: "
                        "all cores)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    import time

    from posebench.cli._demo_impl import run_demo
    from posebench.cli.options import jobs_value

    t0 = time.perf_counter()
    res = run_demo(args.out, seed=args.seed, videos=args.videos, frames=args.frames,
                   reponet=args.reponet, progress=not args.quiet, jobs=jobs_value(args.jobs))
    for proto, text in res.tables.items():
        print(f"\n## Mean over categories, protocol `{proto}` (percent)\n")
        print(text)
    if res.shape_table:
        print("\n## Shape reconstruction (mean over categories)\n")
        print(res.shape_table)
    from posebench.text import plural

    print(f"\nwrote {plural(sum(len(v) for v in res.scores.values()), 'score file')}, "
          f"{plural(len(res.tables), 'table')} and {plural(len(res.plots), 'plot file')} under "
          f"{res.out} in {time.perf_counter() - t0:.0f} s")
    from posebench.tools.site.build import site_from_scores

    site = site_from_scores([p for v in res.scores.values() for p in v], res.out / "site",
                            boards_dir=res.out / "leaderboards", log=lambda *a: None,
                            thumbnails=res.thumbnails)
    print(f"leaderboard website of these scores: {res.out / 'site' / 'index.html'} (boards in "
          f"{res.out / 'leaderboards'}; {site_hint()})")
    c = site.counts
    print(f"  its method pages: {c['breakdowns']} of {c['entries']} with the failure breakdown"
          f", {c['thumbnail_pages']} with thumbnails of their worst frames "
          f"({plural(c['thumbnails'], 'picture')}, each linked to the full-size frame; "
          f"{res.seconds.get('thumbnails', 0):.1f} s to draw)")
    return 0


def site_hint() -> str:
    """Where to go from the demo's site, in the install at hand (``make site`` and ``docs/``
    exist only in a checkout)."""
    from posebench.paths import in_checkout

    if in_checkout():
        return "the repository's boards: `make site`, docs/site.md"
    return "a site of other boards: `posebench site --boards DIR --out SITE`"
