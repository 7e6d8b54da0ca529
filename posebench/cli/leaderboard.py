"""``posebench leaderboard add|check|show``: leaderboards that CI guards against regressions.

Exit codes of ``check``: 0 when nothing regressed, 1 when a tracked metric dropped by more than
the tolerance, a tracked value or a board entry disappeared, or a protocol version changed; 2 for
bad input (unreadable files, a score file of another dataset or protocol than the board).
"""
from __future__ import annotations


def register(sub):
    p = sub.add_parser("leaderboard", help="record scores on a leaderboard, or check for "
                                           "regressions (what CI runs)")
    lsub = p.add_subparsers(dest="leaderboard_command", metavar="ACTION")

    def common(q):
        q.add_argument("--board", default=None, metavar="FILE",
                       help="the board (default: BOARDS_DIR/<dataset>-<protocol>.json of the "
                            "scores)")
        q.add_argument("--boards-dir", default=None, metavar="DIR",
                       help="folder of the default boards (default: $POSEBENCH_BOARDS_DIR, else "
                            "results/leaderboards of the checkout containing the working "
                            "directory, else ./results/leaderboards)")

    a = lsub.add_parser("add", help="add or replace the entries of these score files")
    a.add_argument("scores", nargs="+", metavar="SCORES.json")
    a.add_argument("--name", action="append", default=[], metavar="NAME",
                   help="method name per score file, in order (default: meta.method, else the "
                        "file stem)")
    a.add_argument("--date", default=None, help="date to record (default: now, UTC, ISO 8601)")
    common(a)
    a.set_defaults(func=run_add)

    c = lsub.add_parser("check", help="fail (exit 1) naming method and metric when a tracked "
                                      "metric dropped by more than the tolerance or an entry "
                                      "has no score file")
    c.add_argument("scores", nargs="+", metavar="SCORES.json")
    c.add_argument("--name", action="append", default=[], metavar="NAME")
    c.add_argument("--tolerance", type=float, default=0.1,
                   help="allowed drop in percentage points (default 0.1)")
    c.add_argument("--quiet", action="store_true", help="print only problems")
    c.add_argument("--any-change", action="store_true",
                   help="a rise beyond the tolerance fails too (the board must then be "
                        "re-recorded deliberately); what the repository's own CI uses")
    common(c)
    c.set_defaults(func=run_check)

    s = lsub.add_parser("show", help="print boards as tables (default: every board in the "
                                     "boards folder)")
    common(s)
    s.add_argument("--dataset", default=None, help="only the boards of this dataset")
    s.add_argument("--protocol", default=None, help="only the boards of this protocol")
    s.add_argument("--format", default="markdown", choices=["markdown", "latex", "csv"])
    s.add_argument("--category", default="mean")
    s.set_defaults(func=run_show)

    p.set_defaults(func=lambda args: _no_action(p))
    return p


def _no_action(parser) -> int:
    from posebench.errors import PosebenchError

    parser.print_help()
    raise PosebenchError(f"missing ACTION (add, check or show); see `{parser.prog} --help`")


def _board_for(args, scores):
    """Group score files by the board they belong to: ``{path: [ScoreFile, ...]}``."""
    from pathlib import Path

    from posebench.leaderboard import default_board_path

    groups = {}
    for s in scores:
        path = Path(args.board) if args.board else \
            default_board_path(s.dataset, s.protocol, args.boards_dir)
        groups.setdefault(path, []).append(s)
    return groups


def run_add(args) -> int:
    from posebench.errors import PosebenchError
    from posebench.leaderboard import (add_entry, check, check_compatible, load_board,
                                       locked_boards, make_entry, new_board, save_board)
    from posebench.tables import load_many

    scores = load_many(args.scores, args.name)
    # each board's read-modify-write holds its lock (concurrent adds lose nothing)
    for path, group in locked_boards(_board_for(args, scores)):
        board = load_board(path) if path.exists() else \
            new_board(group[0].dataset, group[0].protocol)
        report = []  # printed once the board is safely written
        for s in group:
            check_compatible(board, s, path)
            old = [e for e in board["entries"] if e["method"] == s.method]
            # what changed: the findings of a zero-tolerance check against the old entry
            changes = [f for f in check({**board, "entries": old}, [s], 0.0) if f.metric]
            entry = make_entry(s, args.date)
            add_entry(board, entry)
            verb = "replaced" if old else "added"
            report.append(f"{verb} {s.method!r} on {path} ({board['dataset']}, "
                          f"{board['protocol']})")
            if entry["hash_of"] == "score-metrics":
                report.append(f"  note: {s.path} carries no predictions hash; recorded a hash of "
                              "its metrics instead")
            report += [f"  {f.message.split(';')[0]}" for f in changes]
        try:
            save_board(board, path)
        except OSError as err:
            raise PosebenchError(f"cannot write: {err.strerror or err}", file=path) from None
        print("\n".join(report))
    return 0


def run_check(args) -> int:
    from dataclasses import replace

    from posebench.leaderboard import check, check_compatible, load_board
    from posebench.tables import load_many
    from posebench.text import plural

    scores = load_many(args.scores, args.name)
    n_fail = 0
    for path, group in _board_for(args, scores).items():
        board = load_board(path)
        for s in group:
            check_compatible(board, s, path)
        findings = check(board, group, args.tolerance)
        if getattr(args, "any_change", False):
            findings = [replace(f, kind="changed", message=f.message.split(";")[0] +
                                "; re-record with `posebench leaderboard add` if intended")
                        if f.kind == "improved" else f for f in findings]
        fails = [f for f in findings if f.failed or f.kind == "changed"]
        n_fail += len(fails)
        if not args.quiet:
            print(f"{path} ({board['dataset']}, {board['protocol']}): "
                  f"{plural(len(board['entries']), 'entry', 'entries')}, "
                  f"tolerance {args.tolerance:g}")
        for f in findings:
            bad = f.failed or f.kind == "changed"
            if bad or not args.quiet:
                tag = "FAIL" if bad else f.kind
                print(f"{tag:<9} {f.method}: {f.message}")
    if n_fail:
        print(f"leaderboard check failed: {plural(n_fail, 'problem')}")
        return 1
    if not args.quiet:
        print("leaderboard check passed")
    return 0


def _boards_to_show(args):
    """The boards ``show`` prints: ``--board``, else every ``<dataset>-<protocol>.json`` of the
    boards folder (the one ``add`` and ``check`` default to), filtered by --dataset/--protocol."""
    from pathlib import Path

    from posebench.errors import PosebenchError
    from posebench.leaderboard import default_board_path
    from posebench.paths import boards_dir

    if args.board:
        return [Path(args.board)]
    if args.dataset and args.protocol:
        return [default_board_path(args.dataset.lower(), args.protocol.lower(),
                                   args.boards_dir)]
    folder = boards_dir(args.boards_dir)
    paths = sorted(p for p in folder.glob("*.json") if p.is_file()) if folder.is_dir() else []
    if args.dataset:
        paths = [p for p in paths if p.stem.startswith(args.dataset.lower() + "-")]
    if args.protocol:
        paths = [p for p in paths if p.stem.endswith("-" + args.protocol.lower())]
    if not paths:
        raise PosebenchError("no leaderboard here (--board FILE or --boards-dir DIR); create one "
                             "with `posebench leaderboard add SCORES.json`", file=folder)
    return paths


def run_show(args) -> int:
    from posebench.leaderboard import load_board
    from posebench.tables import ScoreFile, build_table, render

    paths = _boards_to_show(args)
    for n, path in enumerate(paths):
        board = load_board(path)
        if len(paths) > 1:
            print(("\n" if n else "") + f"{path} ({board['dataset']}, {board['protocol']})\n")
        rows = [ScoreFile(path=path, method=e["method"], dataset=board["dataset"],
                          protocol=board["protocol"], protocol_version=e.get("protocol_version"),
                          posebench_version=e.get("posebench_version"), metrics=e["scores"],
                          raw=e)
                for e in board["entries"]]
        if not rows:
            print(f"{path}: no entries")
            continue
        table = build_table(rows, layout="custom", columns=list(board["tracked_metrics"]),
                            category=args.category, allow_mixed_protocols=True)
        print(render(table, args.format), end="")
    return 0
