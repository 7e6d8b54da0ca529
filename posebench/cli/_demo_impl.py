"""The end-to-end demo (``posebench demo``): the main job of posebench on embedded default data.

It runs methods, so it belongs to the CLI layer (only ``posebench.cli`` imports the method
packages); the command module :mod:`posebench.cli.demo` imports this one inside ``run``.

1. generate a small ``synth`` wild test split (Wild6D layout, deterministic given the seed);
2. run the runnable baselines on it (and RePoNet where a trained checkpoint is given);
3. score every method under the ``exact`` and ``nocs-fixed`` protocols, with the failure
   breakdown (``posebench score --breakdown``);
4. print one table per protocol (numbers of different protocols never share a table) and write
   the score files, tables and plots under ``out``;
5. draw the worst frames of each method per category (``posebench show``'s library,
   :func:`posebench.tools.show.pipeline.worst_frame_pictures`) for the site's method pages.

Everything is regenerated from scratch on each run; nothing is downloaded.
"""
from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from posebench.text import plural

#: Methods run by the demo, in table order: (display name, baseline name, options).
DEMO_METHODS: tuple[tuple[str, str, dict], ...] = (
    ("pca-box", "pca-box", {}),
    ("prior-icp", "prior-icp", {}),
    ("nocs-oracle", "nocs-oracle", {}),
    ("nocs-oracle-noisy", "nocs-oracle", {"noise": 0.02, "outliers": 0.2}),
)

#: Protocols the demo scores under, each giving its own table.
DEMO_PROTOCOLS: tuple[str, ...] = ("exact", "nocs-fixed")
#: The site's worst-frame thumbnails: per method, protocol and category this many frames, this
#: many pixels wide (each links to the frame at full size).
THUMBNAILS_PER_CATEGORY = 2
THUMBNAIL_WIDTH = 240


@dataclass
class DemoResult:
    """What the demo wrote: score files per protocol, tables per protocol, plot files."""

    out: Path
    scores: dict = field(default_factory=dict)   # protocol -> [score file paths]
    tables: dict = field(default_factory=dict)   # protocol -> markdown text
    plots: list = field(default_factory=list)
    seconds: dict = field(default_factory=dict)
    shape_table: str = ""                        # shape metrics of the first protocol's pairs
    #: {(dataset, protocol, method): [(caption, thumbnail PNG, full-size JPEG)]} for the site
    thumbnails: dict = field(default_factory=dict)


def run_demo(out="results/demo", *, seed: int = 0, videos: int = 2, frames: int = 4,
             methods=DEMO_METHODS, protocols=DEMO_PROTOCOLS, reponet=None,
             progress: bool = True, log=print,
             thumbnails: int = THUMBNAILS_PER_CATEGORY, jobs: int | None = 1) -> DemoResult:
    """Run the demo into ``out`` (replaced if it holds a previous demo).

    Args:
        out: output folder; ``out/data`` (the generated split), ``out/preds/<method>``,
            ``out/scores/<method>-<protocol>.json``, ``out/table-<protocol>.md``,
            ``out/plots/<protocol>/*.png|pdf``.
        seed: seed of the generator and the baselines.
        videos, frames: size of the generated split (per category / per video).
        methods: ``(display name, baseline, options)`` triples.
        reponet: optional RePoNet checkpoint (a run folder, a ``.pt``/``.onnx`` file or a folder
            of them, as ``reponet predict --checkpoint``); adds a ``RePoNet`` row, scored on the
            categories that have a model only (its mean is over those; the log says so).
        protocols: protocol names.
        progress: progress bars on stderr.
        log: where the narration goes.
        thumbnails: worst frames drawn per method, protocol and category for the site
            (``0``: none).
        jobs: worker processes drawing them (one method and protocol each;
            :func:`posebench.parallel.resolve_jobs`: ``0`` or ``None`` all cores; the command
            passes its ``--jobs``, default 0).
    """
    from posebench.errors import make_folder
    from posebench.fileio import write_file
    from posebench.protocols import get_protocol
    from posebench.tools.synth.generate import check_args, generate

    # every argument is checked before anything is deleted or written
    check_args("wild", "test", videos, frames, seed, None)
    for proto in protocols:
        get_protocol(proto)
    out = Path(out)
    _clear_demo_folder(out)
    make_folder(out)
    res = DemoResult(out=out)

    t0 = time.perf_counter()
    steps = 5 if thumbnails else 4
    log(f"[1/{steps}] generating a synth wild test split ({plural(videos, 'video')} x "
        f"{plural(frames, 'frame')} per category, seed {seed}) ...")
    generate(out / "data", preset="wild", split="test", videos=videos, frames=frames, seed=seed,
             progress=progress)
    data_root = out / "data" / "test_set"
    res.seconds["generate"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    log(f"[2/{steps}] running {plural(len(methods), 'method')} ...")
    subsets: dict = {}
    names = _run_methods(out, data_root, methods, reponet, seed, progress, log, subsets)
    res.seconds["methods"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    log(f"[3/{steps}] scoring under {', '.join(protocols)}, with the failure breakdown ...")
    make_folder(out / "scores")
    evalsets: dict = {}
    for proto in protocols:
        res.scores[proto] = [_score(out, data_root, display, proto, shape=proto == protocols[0],
                                    categories=subsets.get(display), evalsets=evalsets)
                             for display in names]
    res.seconds["score"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    log(f"[4/{steps}] tables and plots ...")
    _tables_and_plots(res, protocols)
    if protocols:
        _shape_table(res, protocols[0])
    res.seconds["tables_plots"] = time.perf_counter() - t0

    if thumbnails:
        t0 = time.perf_counter()
        log(f"[5/{steps}] worst frames for the site ({thumbnails} per method, protocol and "
            f"category) ...")
        _thumbnails(res, evalsets, data_root, thumbnails, jobs)
        res.seconds["thumbnails"] = time.perf_counter() - t0

    write_file(out / "demo.json", json.dumps({
        "seed": seed, "videos": videos, "frames": frames,
        "methods": names, "protocols": list(protocols),
        "seconds": {k: round(v, 2) for k, v in res.seconds.items()},
    }, indent=1) + "\n")
    return res


def _clear_demo_folder(out: Path) -> None:
    """Delete a previous demo in ``out``; refuse anything else that is not empty."""
    from posebench.errors import PosebenchError

    if out.exists():
        empty = out.is_dir() and not any(out.iterdir())
        if not empty and not (out / "demo.json").is_file():
            raise PosebenchError("exists and is not a posebench demo folder (no demo.json); "
                                 "refusing to replace it", file=out)
        shutil.rmtree(out)


def _run_methods(out: Path, data_root: Path, methods, reponet, seed: int, progress: bool,
                 log, subsets: dict | None = None) -> list[str]:
    """Predictions of every method (and RePoNet if a checkpoint is given) under
    ``out/preds/<display name>``; returns the display names in table order. ``subsets`` gets
    ``{display name: categories}`` for a method run on some categories only (RePoNet: those
    with a model)."""
    from posebench.runner import run_method

    for display, name, options in methods:
        rep = run_method(name, "synth", data_root, out / "preds" / display, seed=seed,
                         options=dict(options), progress=progress)
        _rename_method(out / "preds" / display / "meta.json", display)
        log(f"      {display}: {_summary(rep)}")
    names = [m[0] for m in methods]
    if reponet is not None:
        from reponet.predict import predict as reponet_predict

        rep = reponet_predict(reponet, "synth", data_root, out / "preds" / "RePoNet", seed=seed,
                              progress=progress)
        _rename_method(out / "preds" / "RePoNet" / "meta.json", "RePoNet")
        names.append("RePoNet")
        log(f"      RePoNet: {_summary(rep)}")
        cats = tuple(rep.details.get("categories") or ())
        if subsets is not None and cats:
            subsets["RePoNet"] = cats
            log(f"      RePoNet is scored on the {plural(len(cats), 'category', 'categories')} "
                "with a model only "
                f"({', '.join(cats)}): its mean is over these, not over every category")
    return names


def _score(out: Path, data_root: Path, display: str, proto: str, shape: bool = False,
           categories=None, evalsets: dict | None = None) -> Path:
    """Score one method's predictions under one protocol with the failure breakdown (as
    ``posebench score --breakdown``; with ``shape``: also its shapes, as ``--shape``; with
    ``categories``: on those only, as ``--categories``); the score file written.
    ``evalsets`` gets ``{(protocol, display): evalset}``."""
    from posebench.datasets import load_eval_set
    from posebench.fileio import write_file
    from posebench.scoring import dumps, evaluate, to_json
    from posebench.scoring.breakdown import breakdown_of

    evalset = load_eval_set("synth", out / "preds" / display, data_root=data_root,
                            categories=categories)
    if evalsets is not None:
        evalsets[(proto, display)] = evalset
    report = to_json(evaluate(evalset, proto, progress=False),
                     meta=dict(getattr(evalset, "meta", None) or {}, method=display))
    report["breakdown"] = breakdown_of(evalset, proto, data_root=data_root)
    if shape:
        from posebench.scoring.shape import score_shapes

        report["shape"] = score_shapes(evalset, proto)
    path = out / "scores" / f"{display}-{proto}.json"
    write_file(path, dumps(report) + "\n")
    return path


def _thumbnails(res: DemoResult, evalsets: dict, data_root: Path, per_category: int,
                jobs: int | None = 1) -> None:
    """``res.thumbnails``: the worst frames of each scored method per category, drawn by
    ``posebench show``'s library (a thumbnail and the full-size frame each), one method and
    protocol per worker (``jobs``)."""
    from posebench import parallel
    from posebench.tools.show.pipeline import worst_frame_pictures

    keys = list(evalsets)

    def draw(key):
        return worst_frame_pictures(evalsets[key], key[0], data_root, per_category=per_category,
                                    width=THUMBNAIL_WIDTH, full=True)

    with parallel.using_jobs(jobs):
        pictures = parallel.map_ordered(draw, keys)
    for (proto, display), pics in zip(keys, pictures):
        res.thumbnails[(evalsets[(proto, display)].dataset, proto, display)] = pics


def _tables_and_plots(res: DemoResult, protocols) -> None:
    """One table (``table-<protocol>.md``) and one set of plots per protocol."""
    from posebench.fileio import write_file
    from posebench.plots import plot_scores
    from posebench.tables import build_table, load_scores, render

    for proto in protocols:
        scores = [load_scores(p) for p in res.scores[proto]]
        text = render(build_table(scores, layout="custom"), "markdown")
        res.tables[proto] = text
        write_file(res.out / f"table-{proto}.md", text + "\n")
        res.plots += plot_scores(scores, res.out / "plots" / proto)


def _shape_table(res: DemoResult, proto: str) -> None:
    """The shape table (``table-shape.md``): one row per method, from the score files of
    ``proto`` (those carry ``shape``)."""
    from posebench.fileio import write_file
    from posebench.scoring.shape import format_methods_shape_table

    entries = []
    for p in res.scores[proto]:
        data = json.loads(Path(p).read_text(encoding="utf-8"))
        if "shape" in data:
            entries.append((data.get("meta", {}).get("method", Path(p).stem), data["shape"]))
    if entries:
        res.shape_table = format_methods_shape_table(entries, proto)
        write_file(res.out / "table-shape.md", res.shape_table + "\n")


def _rename_method(meta_path: Path, display: str) -> None:
    meta = json.loads(meta_path.read_text(encoding="utf-8")) if meta_path.is_file() else {}
    meta["method"] = display
    from posebench.fileio import write_file

    write_file(meta_path, json.dumps(meta, indent=1) + "\n")


def _summary(rep) -> str:
    return (f"{plural(rep.frames, 'frame')}, {plural(rep.predictions, 'prediction')}, "
            f"{plural(len(rep.failures), 'failure')}, {rep.seconds:.1f} s")
