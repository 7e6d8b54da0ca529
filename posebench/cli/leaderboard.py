"""``posebench leaderboard add|check|show``: leaderboards that CI guards against regressions.

Exit codes of ``check``: 0 when nothing regressed; 1 when a tracked metric dropped by more than
the tolerance, a tracked value or a board entry disappeared, a protocol version changed, or a
score file was made from no predictions; 3 when nothing of that but the score files of some
board are on another data split than the board's (not compared: another split, not a
regression); 2 for bad input (unreadable files, a score file of another dataset or protocol than
the board, an unknown ``--method``).
"""
from __future__ import annotations

#: Exit code of ``check`` when score files are on another split than their board's.
EXIT_OTHER_SPLIT = 3

NAME_HELP = ("method name of a score file; repeat it, one per score file in file order: "
             "--name A --name B (default: meta.method, else the file stem)")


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
    a.add_argument("scores", nargs="+", metavar="SCORES.json",
                   help="score files written by `posebench score`, all on the board's data "
                        "split")
    a.add_argument("--name", action="append", default=[], metavar="NAME", help=NAME_HELP)
    a.add_argument("--date", default=None, help="date to record (default: now, UTC, ISO 8601)")
    a.add_argument("--replace-split", action="store_true",
                   help="record the data split of these score files as the board's; when "
                        "that changes the board's split, the entries not given are removed "
                        "(they are on the previous split). Without it a score file on another "
                        "split than the board's is refused")
    common(a)
    a.set_defaults(func=run_add)

    c = lsub.add_parser("check", help="fail (exit 1) naming method and metric when a tracked "
                                      "metric dropped by more than the tolerance or an entry "
                                      "has no score file; exit 3 when the score files are on "
                                      "another data split than the board's")
    c.add_argument("scores", nargs="+", metavar="SCORES.json",
                   help="fresh score files written by `posebench score`")
    c.add_argument("--name", action="append", default=[], metavar="NAME", help=NAME_HELP)
    c.add_argument("--method", action="append", default=[], metavar="NAME",
                   help="check only this method (a board entry and the score file of that "
                        "method); repeatable. Default: every entry of the boards")
    c.add_argument("--tolerance", type=float, default=0.1,
                   help="allowed drop in percentage points (default 0.1)")
    c.add_argument("--quiet", action="store_true",
                   help="print only problems (FAIL and SPLIT lines)")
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
    s.add_argument("--format", default="markdown", choices=["markdown", "latex", "csv"],
                   help="output format (default markdown)")
    s.add_argument("--category", default="mean",
                   help="which entry of the boards' scores to show: a category, or mean "
                        "(default)")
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


def _load(args):
    from posebench.cli.name_option import check_names
    from posebench.tables import load_many

    check_names(args.scores, args.name)
    return load_many(args.scores, args.name)


def run_add(args) -> int:
    from posebench.errors import PosebenchError
    from posebench.leaderboard import (add_entry, check, check_compatible, describe_split,
                                       load_board, locked_boards, make_entry, new_board,
                                       save_board, split_after_add)
    from posebench.scorefiles import empty_predictions

    scores = _load(args)
    # each board's read-modify-write holds its lock (concurrent adds lose nothing)
    for path, group in locked_boards(_board_for(args, scores)):
        board = load_board(path) if path.exists() else \
            new_board(group[0].dataset, group[0].protocol)
        for s in group:
            check_compatible(board, s, path)
            why = empty_predictions(s)
            if why:
                raise PosebenchError(f"{why}; not recorded",
                                     file=s.path, field="counts")
        before = board.get("split")
        split, dropped, notes = split_after_add(board, group, args.replace_split)
        board["split"] = split
        board["entries"] = [e for e in board["entries"] if e["method"] not in dropped]
        report = []  # printed once the board is safely written
        for s in group:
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
        report += [f"removed {m!r} from {path} (recorded on the board's previous split)"
                   for m in dropped]
        if split is not None and split != before:
            report.append(f"  split of {path}: {describe_split(split)}")
        report += [f"  {n}" for n in notes]
        try:
            save_board(board, path)
        except OSError as err:
            raise PosebenchError(f"cannot write: {err.strerror or err}", file=path) from None
        print("\n".join(report))
    return 0


def _check_methods(wanted, boards: dict, scores) -> None:
    """Refuse (one line) a ``--method`` that is on none of the ``boards`` (``{path: board}``)
    and in none of the score files, listing the boards' methods and the closest one."""
    import difflib

    from posebench.errors import PosebenchError

    on_boards = list(dict.fromkeys(e["method"] for b in boards.values() for e in b["entries"]))
    known = set(on_boards) | {s.method for s in scores}
    for name in wanted:
        if name in known:
            continue
        where = (f"the board {next(iter(boards))}" if len(boards) == 1 else
                 f"any of the {len(boards)} boards checked")
        close = difflib.get_close_matches(name, on_boards or sorted(known), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        their = "its" if len(boards) == 1 else "their"
        raise PosebenchError(f"--method {name!r} is not on {where} ({their} methods: "
                             f"{', '.join(on_boards) or 'none'}) nor in the score files{hint}")


def run_check(args) -> int:
    from dataclasses import replace

    from posebench.leaderboard import check, check_compatible, load_board
    from posebench.text import plural

    scores = _load(args)
    groups = _board_for(args, scores)
    boards = {path: load_board(path) for path in groups}
    for path, group in groups.items():
        for s in group:
            check_compatible(boards[path], s, path)
    wanted = list(dict.fromkeys(args.method)) or None
    if wanted:
        _check_methods(wanted, boards, scores)
        ignored = [s for s in scores if s.method not in wanted]
        if ignored and not args.quiet:
            n = len(ignored)
            print(f"note: {plural(n, 'score file')} of other methods not checked "
                  f"(--method {' --method '.join(wanted)})")
    n_fail, split_boards = 0, []
    for path, group in groups.items():
        board = boards[path]
        entries = board["entries"]
        if wanted:
            entries = [e for e in entries if e["method"] in wanted]
            if not entries and not any(s.method in wanted for s in group):
                continue  # none of the methods asked for is on this board or its files
        findings = check(board, group, args.tolerance, wanted)
        if getattr(args, "any_change", False):
            findings = [replace(f, kind="changed", message=f.message.split(";")[0] +
                                "; re-record with `posebench leaderboard add` if intended")
                        if f.kind == "improved" else f for f in findings]
        fails = [f for f in findings if (f.failed or f.kind == "changed") and f.kind != "split"]
        n_fail += len(fails)
        if any(f.kind == "split" for f in findings):
            split_boards.append(path)
        if not args.quiet:
            checking = f" ({len(entries)} checked: --method)" if wanted else ""
            print(f"{path} ({board['dataset']}, {board['protocol']}): "
                  f"{plural(len(board['entries']), 'entry', 'entries')}{checking}, "
                  f"tolerance {args.tolerance:g}")
        for f in findings:
            bad = f.failed or f.kind == "changed"
            if bad or not args.quiet:
                tag = "SPLIT" if f.kind == "split" else "FAIL" if bad else f.kind
                print(f"{tag:<9} {f.method or path}: {f.message}")
    problems = []
    if n_fail:
        problems.append(plural(n_fail, "problem"))
    if split_boards:
        problems.append(f"{plural(len(split_boards), 'board')} on another data split (not "
                        "compared)")
    if problems:
        print(f"leaderboard check failed: {'; '.join(problems)}")
        return 1 if n_fail else EXIT_OTHER_SPLIT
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
