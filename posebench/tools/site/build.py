"""Collect boards, score files and published tables into a :class:`~posebench.tools.site.model.Site`
and write it (``posebench site``)."""
from __future__ import annotations

from pathlib import Path

from posebench.errors import PosebenchError
from posebench.published import POSE_METRICS
from posebench.text import plural
from posebench.tools.site.model import (
    DEFAULT_PUBLISHED,
    DEFAULT_SORT,
    METRIC_HELP,
    SUMMARY_LABELS,
    Column,
    Entry,
    Page,
    Site,
    Value,
    check_page_key,
    format_number,
    metric_label,
    page_name,
    read_ci,
    read_meta,
    read_time,
    slug,
)

#: A file in every generated site; ``--force`` replaces only folders that have it.
MARKER = ".posebench-site"


# --------------------------------------------------------------------------------------------
# Inputs


def _peek(path: Path):
    """The parsed JSON of ``path``, or ``None`` when it is not (bounded) JSON; anything but a
    regular file (a FIFO, a device) is an error, never a hang (:mod:`posebench.fileio`)."""
    from posebench.fileio import check_regular
    from posebench.jsonio import read_json

    check_regular(path)
    try:
        return read_json(path)
    except PosebenchError:
        return None


def find_boards(directory: Path) -> tuple[list[tuple[Path, dict]], list[Path]]:
    """The boards directly in ``directory`` (``*.json`` with the board schema), sorted by name,
    and the other ``*.json`` files there (score files kept next to the boards, or anything else;
    the caller reports them)."""
    from posebench.leaderboard import SCHEMAS, load_board

    if not directory.is_dir():
        raise PosebenchError("no such folder of leaderboards (--boards)" if not directory.exists()
                             else "not a folder (--boards expects the folder of boards)",
                             file=directory)
    boards, others = [], []
    for path in sorted(directory.glob("*.json")):
        if path.name.startswith(".") or path.is_dir():
            continue
        head = _peek(path)
        if isinstance(head, dict) and head.get("schema") in SCHEMAS:
            boards.append((path, load_board(path)))
        else:
            others.append(path)
    return boards, others


def find_scores(directories, exclude=()) -> tuple[list, list[str]]:
    """Every score file under ``directories`` (recursive ``*.json``; hidden files and folders
    skipped; :func:`posebench.scorefiles.scan_folder`), loaded with
    :func:`posebench.tables.load_scores`, and one note per folder naming the other JSON files
    found there and what they are (a compare result, a board, ...), which are skipped. A file
    that claims to be a score file (it has ``protocol``, ``dataset``, ``metrics``) but does not
    validate is an error naming it."""
    from posebench.scorefiles import scan_folder, skipped_note
    from posebench.tables import load_scores

    found, notes, seen = [], [], set()
    for d in directories:
        d = Path(d)
        if not d.is_dir():
            raise PosebenchError("no such folder of score files (--scores)" if not d.exists()
                                 else "not a folder (--scores expects a folder)", file=d)
        paths, skipped = scan_folder(d, recursive=True, exclude=exclude)
        for path in paths:
            real = path.resolve()
            if real not in seen:  # a folder given twice, or inside another one
                seen.add(real)
                found.append(load_scores(path))
        skipped = [(name, why) for name, why in skipped if (d / name).resolve() not in seen]
        seen.update((d / name).resolve() for name, _ in skipped)
        if skipped:
            notes.append(f"{d}: {skipped_note(skipped)}")
    return found, notes


def published_tables(names) -> list:
    """The published tables to show: ``names`` (table names or CSV paths), or
    :data:`~posebench.tools.site.model.DEFAULT_PUBLISHED` for an empty list; only percent tables
    (a Chamfer table is not a pose leaderboard: refused when named)."""
    from posebench.published import load_published

    out = []
    for name in (names or DEFAULT_PUBLISHED):
        t = load_published(name)
        if t.rows and t.rows[0].unit != "percent":
            raise PosebenchError(f"published table {t.name!r} holds {t.rows[0].unit} values, not "
                                 "pose AP in percent; it cannot be a leaderboard page",
                                 file=t.path)
        out.append(t)
    return out


# --------------------------------------------------------------------------------------------
# Matching score files to board entries


def match_scores(entry: dict, board: dict, scores: list):
    """The score file behind a board entry: same dataset and protocol, and the same hash
    (:func:`posebench.leaderboard.predictions_hash`) and method name; else the only file with
    that hash. Returns ``(Scores or None, note)``; the note says why a same-named file was not
    used."""
    from posebench.leaderboard import predictions_hash

    same = [s for s in scores if s.data_source == board["dataset"] and
            s.protocol == board["protocol"]]
    want = (entry.get("predictions_hash"), entry.get("hash_of"))
    hashed = [s for s in same if want[0] and predictions_hash(s) == want]
    named = [s for s in hashed if s.method == entry["method"]]
    if named:
        return named[0], ""
    if len(hashed) == 1:
        return hashed[0], ""
    stale = [s for s in same if s.method == entry["method"]]
    if stale:
        files = plural(len(stale), "score file")
        verb = "does" if len(stale) == 1 else "do"
        return None, (f"{files} of this method ({stale[0].path}) {verb} not match the board "
                      "entry (other predictions or numbers): not used")
    return None, ""


# --------------------------------------------------------------------------------------------
# Pages


def _column_order(key: str) -> int:
    """Headline metrics in their canonical order, anything else after them."""
    return POSE_METRICS.index(key) if key in POSE_METRICS else len(POSE_METRICS)


def _columns(metric_keys, with_time: bool) -> list[Column]:
    cols = [Column(k, metric_label(k), METRIC_HELP.get(k, k), ranked=k in POSE_METRICS)
            for k in metric_keys]
    if with_time:
        cols.append(Column("time", "Time", "median seconds per image (the predictions' time "
                           "column); lower is better", unit="s", higher_is_better=False))
    return cols


def _scored_entry(entry: dict, board: dict, board_path: Path, scores: list, cols_keys,
                  decimals: int, ci_from_records: dict | None = None) -> Entry:
    s, note = match_scores(entry, board, scores)
    raw = s.raw if s is not None else {}
    ci, ci_info = read_ci(entry)
    if not ci:
        ci, ci_info = read_ci(raw)
    ci_note = ""
    if not ci and ci_from_records is not None and s is not None:
        ci, ci_info, ci_note = _computed_ci(s, **ci_from_records)
    t = read_time(entry) or read_time(raw)
    mean = entry["scores"].get("mean", {})
    values = {}
    for k in cols_keys:
        v = mean.get(k)
        values[k] = Value(None, "") if v is None else \
            Value(float(v), format_number(float(v), decimals), ci=ci.get("mean", {}).get(k))
    if t:
        values["time"] = Value(t["median"], "")
    cats = tuple(c for c in entry["scores"] if c != "mean")
    meta = read_meta(entry.get("meta"), raw.get("meta"))
    meta.setdefault("method", entry["method"])
    curves = {}
    if s is not None:
        from posebench.plots import read_curves

        curves = read_curves(s, "ap")
    pv = entry.get("protocol_version")
    facts = [("Dataset", board["dataset"]),
             ("Protocol", board["protocol"] + ("" if pv is None else f" v{pv}")),
             ("Scored by", "posebench " + str(entry.get("posebench_version") or "(unknown)")),
             ("Recorded", str(entry.get("date") or "")),
             ("Hash", f"{entry.get('predictions_hash', '')} (" +
              ("a hash of the predictions" if entry.get("hash_of") == "predictions" else
               "a hash of the score file's metrics: the score file carries no predictions hash")
              + ")"),
             ("Board", board_path.name)]
    if s is not None:
        facts.append(("Score file", s.path.name))
    if t:
        facts.append(("Time", _time_text(t)))
    if ci_info:
        facts.append(("Intervals", ci_info))
    e = Entry(method=entry["method"], source="scored",
              source_text="scored" + ("" if pv is None else f" (v{pv})"),
              protocol=board["protocol"], protocol_version=None if pv is None else str(pv),
              protocol_basis="computed", categories=cats, values=values,
              href=f"methods/{slug(board['dataset'], board['protocol'], entry['method'])}.html",
              meta=meta, scores=entry["scores"], ci=ci, ci_info=ci_info, time=t, curves=curves,
              facts=facts, score_file=None if s is None else str(s.path),
              summaries=_summaries(raw.get("summaries")) or _summaries(
                  {c: {k: v for k, v in vals.items() if k in SUMMARY_LABELS}
                   for c, vals in entry["scores"].items()}),
              score_notes=[str(n) for n in raw.get("notes", [])
                           if isinstance(n, (str, int, float))]
              if isinstance(raw.get("notes"), list) else [])
    from posebench.tools.site.failures import read_breakdown

    e.breakdown, e.breakdown_note = read_breakdown(raw)
    e.messages += [n for n in (note, ci_note, e.breakdown_note) if n]
    return e


def _computed_ci(s, resamples: int, seed: int) -> tuple[dict, str, str]:
    """Bootstrap intervals from a score file's per-prediction records
    (:func:`posebench.statistics.bootstrap_ci`, as ``posebench table --ci``): ``(ci, info,
    note)``; no intervals and a note when the file has no records."""
    from posebench import statistics

    try:
        block = statistics.bootstrap_ci(s.raw, n_resamples=resamples, seed=seed)
    except statistics.StatisticsError as exc:
        return {}, "", f"no intervals computed from {s.path.name}: {exc}"
    ci, info = read_ci({"ci": block})
    return ci, info + " (computed by posebench site from the score file's records)", ""


def _summaries(block) -> dict:
    """``{category: {key: float}}`` from a score file's ``summaries`` (numbers only)."""
    if not isinstance(block, dict):
        return {}
    out = {}
    for cat, vals in block.items():
        if isinstance(vals, dict):
            row = {str(k): (None if v is None else float(v)) for k, v in vals.items()
                   if v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)
                                    and v == v and abs(v) != float("inf"))}
            if row:
                out[str(cat)] = row
    return out


def _time_text(t: dict) -> str:
    from posebench.tools.site.model import format_seconds

    parts = [f"median {format_seconds(t['median'])} s per image"]
    if "total" in t:
        parts.append(f"total {format_seconds(t['total'])} s")
    if "frames" in t:
        parts.append(plural(int(t['frames']), "image"))
    return ", ".join(parts)


def _published_entry(row, table, cols_keys) -> Entry:
    values = {}
    for k in cols_keys:
        v = row.values.get(k)
        values[k] = Value(None, "") if v is None else Value(v.value, v.text, v.qualifier)
    short = row.table.split(" (")[0]
    basis = row.protocol_basis
    facts = [("Dataset", row.dataset),
             ("Protocol", row.protocol if row.protocol == "unknown" else
              f"{row.protocol} ({basis})"),
             ("Paper", row.paper), ("Table", row.table),
             ("Categories", " ".join(row.categories)),
             ("Training data", row.training_data),
             ("Source file", f"{table.path.name}, row {row.line} (posebench's published tables)")]
    meta = {"method": row.method}
    if row.variant:
        meta["variant"] = row.variant
    if row.notes:
        meta["notes"] = row.notes
    return Entry(method=row.label, source="paper", source_text=f"{short}, protocol " +
                 (row.protocol if basis == "unknown" else basis),
                 protocol=row.protocol, protocol_version=None, protocol_basis=basis,
                 categories=tuple(row.categories), values=values,
                 href=f"methods/{slug(row.dataset, row.protocol, 'paper', table.name, row.label)}"
                      ".html", meta=meta, facts=facts)


def _mark_best(page: Page) -> None:
    for c in page.columns:
        cand = [e.values[c.key] for e in page.entries if c.key in e.values and
                e.values[c.key].value is not None and not e.values[c.key].qualifier]
        if len(cand) < 2 or not c.ranked:
            continue
        shown = [float(v.text) if v.text else v.value for v in cand]
        best = max(shown) if c.higher_is_better else min(shown)
        for v, x in zip(cand, shown):
            v.best = x == best


def sort_entries(entries: list, key: str, descending: bool = True) -> list:
    """Rows ordered by ``key``'s value (descending by default), missing values last in either
    direction, ties in their original order (:attr:`Entry.index`): the same rule as site.js."""
    have = [e for e in entries if e.values.get(key) is not None and e.values[key].value is not None]
    missing = [e for e in entries if e not in have]
    have.sort(key=lambda e: ((-1 if descending else 1) * e.values[key].value, e.index))
    missing.sort(key=lambda e: e.index)
    return have + missing


def build_model(boards, scores, published, decimals: int = 1,
                ci_from_records: dict | None = None) -> Site:
    """The :class:`Site` of ``boards`` (``[(path, board dict)]``), ``scores`` (loaded score
    files) and ``published`` (:class:`~posebench.published.PublishedTable` list)."""
    seen: dict = {}
    pages: dict = {}
    messages: list = []
    counts = {"boards": len(boards), "entries": 0, "published_rows": 0, "score_files": len(scores),
              "score_files_used": 0, "entries_without_score_file": 0}
    for path, board in boards:
        check_page_key(board["dataset"], board["protocol"], seen, str(path))
        keys = list(board["tracked_metrics"])
        for e in board["entries"]:  # metrics an entry has beyond the tracked ones
            for k in e["scores"].get("mean", {}):
                if k not in keys and k in POSE_METRICS:
                    keys.append(k)
        keys.sort(key=_column_order)
        entries = [_scored_entry(e, board, path, scores, keys, decimals, ci_from_records)
                   for e in board["entries"]]
        counts["entries"] += len(entries)
        used = sum(1 for e in entries if e.score_file)
        counts["score_files_used"] += used
        counts["entries_without_score_file"] += len(entries) - used
        for e in entries:
            messages += [f"{path.name}: {e.method}: {n}" for n in e.messages]
        versions = sorted({e.protocol_version for e in entries if e.protocol_version})
        desc = next((s.raw.get("protocol_info", {}).get("description", "") for s in scores
                     if s.data_source == board["dataset"] and s.protocol == board["protocol"] and
                     isinstance(s.raw.get("protocol_info"), dict)), "")
        pages[(board["dataset"], board["protocol"])] = Page(
            dataset=board["dataset"], protocol=board["protocol"],
            href=page_name(board["dataset"], board["protocol"]), columns=keys,
            entries=entries, versions=versions, board=path.name, sort_key="",
            description=desc if isinstance(desc, str) else "")
    rows_of: dict = {}
    for t in published:
        for r in t.rows:
            key = (r.dataset, r.protocol)
            if key not in pages:
                pages[key] = Page(dataset=r.dataset, protocol=r.protocol,
                                  href=page_name(r.dataset, r.protocol),
                                  columns=[], entries=[], versions=[], board=None, sort_key="")
            page = pages[key]
            if t.name not in [n for n, _ in page.published_sources]:
                page.published_sources.append((t.name, f"{r.paper}, {r.table}"))
            page.columns += [k for k in t.metrics if k not in page.columns]
            rows_of.setdefault(key, []).append((r, t))
            counts["published_rows"] += 1
    out = []
    for key, page in sorted(pages.items()):
        page.columns.sort(key=_column_order)
        # published rows first (as in the paper's tables), then the board's entries
        page.entries = [_published_entry(r, t, page.columns) for r, t in rows_of.get(key, [])] \
            + page.entries
        for i, e in enumerate(page.entries):
            e.index = i
        has_time = any("time" in e.values for e in page.entries)
        page.columns = _columns(page.columns, has_time)
        page.sort_key = next((k for k in DEFAULT_SORT if k in [c.key for c in page.columns]),
                             page.columns[0].key if page.columns else "")
        if not page.description:
            page.description = _protocol_description(page.protocol)
        _notes(page)
        _mark_best(page)
        page.entries = sort_entries(page.entries, page.sort_key)
        out.append(page)
    return Site(pages=out, counts=counts, messages=messages)


def _protocol_description(name: str) -> str:
    """The registered protocol's one-line description ("" for an unknown name)."""
    if name == "unknown":
        return "the paper does not say which evaluation code produced these numbers"
    try:
        from posebench.protocols import get_protocol

        return str(get_protocol(name).description)
    except (PosebenchError, KeyError, ValueError, ImportError):
        return ""


def _notes(page: Page) -> None:
    """Row notes where a mean is over other categories than the scored rows'."""
    ref = next((e.categories for e in page.entries if e.source == "scored"), None)
    if ref is None:
        return
    for e in page.entries:
        if e.source == "paper" and set(e.categories) != set(ref):
            e.notes.append(f"mean over {plural(len(e.categories), 'category', 'categories')} "
                           f"({', '.join(e.categories)}), not the {len(ref)} of the scored rows")


# --------------------------------------------------------------------------------------------
# Writing


def check_out(out: Path, force: bool) -> None:
    """Refuse an existing non-empty ``out`` unless ``force``; with ``force``, refuse a folder
    that is not a site written here (no :data:`MARKER` file): it is never deleted."""
    if out.exists() and not out.is_dir():
        raise PosebenchError("exists and is not a folder (--out expects a folder for the site)",
                             file=out)
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise PosebenchError("exists and is not empty; pass --force to replace a site "
                                 "written by `posebench site`", file=out)
        if not (out / MARKER).is_file():
            raise PosebenchError(f"exists, is not empty and is not a site written by "
                                 f"`posebench site` (no {MARKER} file); refusing to replace it "
                                 "even with --force", file=out)


def write_site(site: Site, out: Path, force: bool = False, images: dict | None = None
               ) -> list[Path]:
    """Render ``site`` into a temporary folder next to ``out``, then move it into place
    (:func:`posebench.fileio.atomic_folder`; a previous site there is replaced, with ``force``,
    only once the new one is complete). Returns the files written, relative to ``out``."""
    from posebench import __version__
    from posebench.fileio import atomic_folder
    from posebench.tools.site import render

    check_out(out, force)
    files = render.render_site(site, __version__)
    with atomic_folder(out, force=force) as tmp:
        for rel, text in files.items():
            dest = tmp / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_text(text, encoding="utf-8", newline="\n")
        for rel, data in (images or {}).items():   # the method pages' thumbnails (PNG bytes)
            dest = tmp / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_bytes(data)
        (tmp / MARKER).write_text(f"written by posebench {__version__} `posebench site`; "
                                  "`--force` replaces this folder\n", encoding="utf-8")
    return sorted(Path(p) for p in [*files, *(images or {})])


def build_site(out, *, boards_dir=None, score_dirs=(), published=None, force: bool = False,
               decimals: int = 1, ci_resamples: int | None = None, ci_seed: int = 0,
               log=print, thumbnails: dict | None = None) -> Site:
    """Build the site into ``out``.

    Args:
        out: the site folder (refused when it exists and is not empty, unless ``force`` and
            it holds a previous site).
        boards_dir: folder of boards (``*.json`` with the board schema); score files found in
            it and below are used too. ``None``: no boards.
        score_dirs: more folders searched (recursively) for the score files behind the entries.
        published: ``None`` for no published numbers, else a list of published table names
            (empty: :data:`~posebench.tools.site.model.DEFAULT_PUBLISHED`).
        decimals: decimals shown for scored values.
        ci_resamples: when given, entries whose score file has no ``ci`` block get bootstrap
            intervals computed from its records with this many resamples and ``ci_seed``.
        log: where the summary goes.
        thumbnails: ``{(dataset, protocol, method): [(caption, PNG bytes)]}`` (or a function
            of ``(dataset, protocol, method)`` returning that list): pictures shown
            on the method pages of those scored entries (``posebench site --thumbnails`` passes
            the worst frames per category that ``posebench show`` draws); written under
            ``methods/thumbs/``. An item ``(caption, PNG bytes, full-size PNG or JPEG bytes)``
            makes the thumbnail a link to its full-size picture.

    Raises :class:`PosebenchError` for bad input or an output that cannot be written.
    """
    out = Path(out)
    check_out(out, force)
    boards, others = ([], []) if boards_dir is None else find_boards(Path(boards_dir))
    dirs = ([Path(boards_dir)] if boards_dir is not None else []) + [Path(d) for d in score_dirs]
    scores, skipped = find_scores(dirs, exclude=[p for p, _ in boards])
    tables = [] if published is None else published_tables(published)
    if not boards and not tables:
        raise PosebenchError("nothing to show: no leaderboard in " +
                             (str(boards_dir) if boards_dir is not None else "(no --boards)") +
                             "; add boards with `posebench leaderboard add` or pass --published")
    if ci_resamples is not None:
        from posebench.statistics import check_resamples

        check_resamples(ci_resamples)
    site = build_model(boards, scores, tables, decimals,
                       None if ci_resamples is None else
                       {"resamples": ci_resamples, "seed": ci_seed})
    images = attach_thumbnails(site, thumbnails or {})
    files = write_site(site, out, force, images)
    c = site.counts
    scored = [e for p in site.pages for e in p.entries if e.source == "scored"]
    c["breakdowns"] = sum(1 for e in scored if e.breakdown)
    c["thumbnails"] = sum(len(e.thumbnails) for e in scored)
    c["thumbnail_pages"] = sum(1 for e in scored if e.thumbnails)
    if boards_dir is not None and not boards:
        log(f"note: no leaderboards in {boards_dir}; the site shows published numbers only")
    log(f"wrote {plural(len(files), 'file')} to {out}: {plural(len(site.pages), 'table page')} "
        f"from {plural(c['boards'], 'board')} ({plural(c['entries'], 'entry', 'entries')}) and "
        f"{plural(c['published_rows'], 'published row')}")
    n_bare = c["entries_without_score_file"]
    log(f"score files: {c['score_files']} found, {c['score_files_used']} matched to entries; "
        f"{plural(n_bare, 'entry has', 'entries have')} no score file (no curves)")
    log(f"method pages of the {plural(len(scored), 'scored entry', 'scored entries')}: "
        f"{c['breakdowns']} with a failure breakdown, {c['thumbnail_pages']} with thumbnails "
        f"of their worst frames ({plural(c['thumbnails'], 'picture')})")
    for m in skipped + site.messages:
        log(f"note: {m}")
    log(f"open {out / 'index.html'}")
    return site


def attach_thumbnails(site: Site, thumbnails: dict) -> dict:
    """Give the scored entries named in ``thumbnails`` (a mapping or a function, see
    :func:`build_site`) their pictures; returns
    ``{path from the site root: PNG bytes}``."""
    images = {}
    for p in site.pages:
        for e in p.entries:
            if e.source != "scored":
                continue
            key = (p.dataset, p.protocol, e.method)
            pics = thumbnails(*key) if callable(thumbnails) else thumbnails.get(key)
            for k, pic in enumerate(pics or ()):
                caption, data = pic[0], pic[1]
                stem = Path(e.href).stem
                rel = f"methods/thumbs/{stem}-{k + 1}.png"
                images[rel] = bytes(data)
                full = ""
                if len(pic) > 2 and pic[2]:
                    full = f"methods/thumbs/{stem}-{k + 1}-full.{_image_ext(pic[2])}"
                    images[full] = bytes(pic[2])
                e.thumbnails.append((rel, str(caption), full))
    return images


def _image_ext(data: bytes) -> str:
    """``png`` or ``jpg`` from the image's first bytes (anything else is refused)."""
    if bytes(data[:8]) == b"\x89PNG\r\n\x1a\n":
        return "png"
    if bytes(data[:3]) == b"\xff\xd8\xff":
        return "jpg"
    raise PosebenchError("thumbnails: a full-size image that is neither PNG nor JPEG",
                         field="thumbnails")


def site_from_scores(score_files, out, *, boards_dir, date: str | None = None,
                     force: bool = False, log=print, thumbnails: dict | None = None) -> Site:
    """Record ``score_files`` on fresh boards in ``boards_dir`` (one per dataset and protocol;
    refused if a board is already there) and build the site of those boards, with the score
    files' folders searched for the files behind the entries, into ``out`` (what ``posebench
    demo`` does with its scores; ``thumbnails`` as :func:`build_site`'s)."""
    from posebench.leaderboard import (add_entry, default_board_path, make_entry, new_board,
                                       save_board, split_of)
    from posebench.tables import load_scores

    boards: dict = {}
    for p in score_files:
        s = load_scores(p)
        # a board per data source: synth data scored as wild6d is a synth board, never wild6d's
        path = default_board_path(s.data_source, s.protocol, boards_dir)
        if path not in boards:
            if path.exists():
                raise PosebenchError("a board is already there; give an empty --boards folder",
                                     file=path)
            boards[path] = new_board(s.data_source, s.protocol, split=split_of(s))
        add_entry(boards[path], make_entry(s, date))
    for path, board in boards.items():
        try:
            save_board(board, path)
        except OSError as err:
            raise PosebenchError(f"cannot write: {err.strerror or err}", file=path) from None
    folders = sorted({str(Path(p).parent) for p in score_files})   # their curves, breakdowns
    return build_site(out, boards_dir=boards_dir, score_dirs=folders, force=force, log=log,
                      thumbnails=thumbnails)
