"""``posebench synth OUT --preset camera|wild``: generate the procedural benchmark; or
``posebench synth --preview PATH``: write a PNG contact sheet of generated data.

The data is written in the Wild6D layout (``docs/synth.md``): the test split to
``OUT/test_set/`` (score it with ``posebench score PREDS --dataset synth --data-root
OUT/test_set``), the train split to ``OUT/<cat>/...``; ``OUT/synth.json`` records how.
"""
from __future__ import annotations


def register(sub):
    from posebench.cli.names import Choices
    from posebench.cli.options import add_force, add_seed
    from posebench.tools.synth import DEFAULT_FRAMES, DEFAULT_VIDEOS

    p = sub.add_parser(
        "synth", help="generate the procedural synth benchmark (Wild6D layout), or preview it",
        description="Generate posebench's procedural RGB-D benchmark in the Wild6D file layout: "
                    "the 'camera' preset (clean, fully labelled; the CAMERA25 stand-in) or the "
                    "'wild' preset (cluttered, noisy, videos; the Wild6D stand-in). Or, with "
                    "--preview, write a PNG contact sheet of generated data.")
    p.add_argument("out", nargs="?", metavar="OUT", help="output folder")
    p.add_argument("--preset", default="wild", metavar="NAME",
                   help="%(synth_presets_or)s (default wild)")
    p.add_argument("--split", default=None, metavar="SPLIT",
                   help="train or test (default: train for camera, test for wild); test goes "
                        "to OUT/test_set/, train to OUT/<cat>/")
    p.add_argument("--videos", type=int, default=None, metavar="N",
                   help=f"videos per category (default {DEFAULT_VIDEOS})")
    p.add_argument("--frames", type=int, default=None, metavar="F",
                   help=f"frames per video (default {DEFAULT_FRAMES})")
    add_seed(p)
    p.add_argument("--categories", nargs="+", default=None, metavar="CAT",
                   help="categories (space or comma separated; default: camera all six NOCS "
                        "categories, wild the five Wild6D ones)")
    p.add_argument(
        "--keyframes-every",
        type=int,
        default=None,
        metavar="N",
        help="also write each video's keyframe file for posebench annotate (GT poses "
        "of frames 0, N, 2N, ...) to <split root>/keyframes/<cat>/<cat>-<obj>-<seq>.json",
    )
    p.add_argument("--clean-masks", action="store_true",
                   help="write the exact visible-object masks instead of the preset's segmenter "
                        "masks (everything else identical; e.g. to measure what mask noise costs)")
    p.add_argument("--layout", default="wild6d", metavar="L", choices=Choices("synth_layouts"),
                   help="the files to write: %(synth_layout_lines)s")
    p.add_argument(
        "--no-labels",
        action="store_true",
        help="with --layout camera25/real275: no Shape-Prior _label.pkl (plain NOCS layout)",
    )
    add_force(p, "replace this split if OUT already holds it")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--preview", metavar="PATH", default=None,
                   help="instead of generating: write a contact sheet of the videos under PATH")
    p.add_argument("-o", "--output", metavar="PNG", default=None,
                   help="contact sheet file for --preview (default synth-preview.png)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from posebench.errors import PosebenchError

    if args.preview is not None:
        if args.out is not None:
            raise PosebenchError("give either OUT (to generate) or --preview PATH, not both",
                                 field="preview")
        from posebench.tools.synth.preview import contact_sheet

        path = contact_sheet(args.preview, args.output)
        print(f"wrote the contact sheet {path}")
        return 0
    if args.out is None:
        raise PosebenchError("missing the output folder OUT (or pass --preview PATH)",
                             field="OUT")
    cats = None
    if args.categories is not None:
        cats = [c.strip().lower() for arg in args.categories for c in arg.split(",") if c.strip()]
    if args.layout == "housecat6d":
        from posebench.tools.synth.housecat6d_layout import generate_housecat6d_layout

        r = generate_housecat6d_layout(args.out, args.videos, args.frames, args.seed, cats,
                                       preset=args.preset, progress=not args.quiet)
        print(f"posebench synth: {r['frames']} frames in {r['scenes']} scenes (housecat6d layout) "
              f"under {r['base']}; score with --dataset housecat6d --data-root {r['base']}")
        return 0
    if args.layout == "omni6dpose":
        from posebench.tools.synth.omni6dpose_layout import generate_omni6dpose_layout

        if args.split not in (None, "test"):
            raise PosebenchError("--layout omni6dpose writes a test split (no --split train)",
                                 field="layout")
        r = generate_omni6dpose_layout(args.out, args.preset, args.videos, args.frames,
                                       args.seed, cats, progress=not args.quiet)
        print(f"posebench synth: {r['frames']} frame(s) in {r['scenes']} scene(s) (omni6dpose "
              f"layout) under {r['base']}; score with: posebench score PREDS --dataset "
              f"omni6dpose --data-root {r['base']}")
        return 0
    if args.layout == "redwood75":
        from posebench.tools.synth.redwood75_layout import generate_redwood75_layout

        for given, flag in ((args.split, "--split"), (args.keyframes_every, "--keyframes-every"),
                            (args.clean_masks or None, "--clean-masks")):
            if given is not None:
                raise PosebenchError(f"--layout redwood75 writes the camera preset's labelled "
                                     f"videos as REDWOOD75 samples (no {flag})", field="layout")

        r = generate_redwood75_layout(args.out, args.videos, args.frames, args.seed, cats,
                                      progress=not args.quiet)
        print(f"posebench synth: {r['frames']} frame(s) in {r['sequences']} sequence(s) "
              f"(redwood75 layout); score with: posebench score PREDS --dataset redwood75 "
              f"--data-root {r['root']}")
        return 0
    if args.layout == "real275" and args.split == "test":
        from posebench.tools.synth.real275_test_layout import generate_real275_test_layout

        r = generate_real275_test_layout(args.out, args.preset, args.videos, args.frames,
                                         args.seed, cats, progress=not args.quiet)
        print(f"posebench synth: {r['frames']} frames in {r['scenes']} scenes (real275 test "
              f"layout) under {r['base']}; score with: posebench score PREDS --dataset real275 "
              f"--data-root {r['root']}")
        return 0
    if args.layout != "wild6d":
        from posebench.tools.synth.nocs_layout import generate_nocs_layout

        if args.split not in (None, "train"):
            raise PosebenchError("--layout camera25/real275 writes the camera preset's train split "
                                 "(and real275 a test split with --split test)", field="layout")
        r = generate_nocs_layout(args.out, args.layout, args.videos, args.frames, args.seed, cats,
                                 progress=not args.quiet, shape_prior=not args.no_labels)
        from posebench.text import plural

        print(f"posebench synth: {plural(r['frames'], 'frame')} in {plural(r['scenes'], 'scene')} "
              f"({args.layout} layout) under {r['base']}")
        return 0
    from posebench.tools.synth.generate import generate

    rep = generate(args.out, args.preset, args.split, args.videos, args.frames, args.seed, cats,
                   force=args.force, progress=not args.quiet,
                   keyframes_every=args.keyframes_every, clean_masks=args.clean_masks)
    print(rep.summary())
    if args.keyframes_every is not None:
        print(f"keyframes (every {args.keyframes_every} frames): {rep.root}/keyframes/")
    if rep.split == "test":
        print(
            f"score predictions with: posebench score PREDS --dataset synth --data-root {rep.root}"
        )
    return 0
