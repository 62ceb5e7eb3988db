"""`lt-synth`: render a synthetic multi-view dataset (Human3.6M-as-prepared format) from real CMU motion.

Example::

    lt-synth --out data/synth-train --motion 01_01 --frames 200 --num-rigs 4
    lt-synth --out data/synth-test --motion 01_03 --frames 200 --seed 1
    lt-synth --out data/synth-people --motion 01_03 --frames 100 --num-people 2 4 --paths crossing
    lt-synth --alone-of data/synth-people --out data/synth-people-alone

The training capture (01_01) and the held-out test capture (01_03) go to separate folders; see
``lt_core.synth.generate`` for the layout and the decisions. ``--alone-of DIR`` renders each person
of the multi-person dataset DIR alone, the others removed (``lt_core.synth.alone``), into
``<out>/person<id>/`` (the scene's settings come from DIR's manifest: no other setting is taken).
"""

from __future__ import annotations

import argparse
import sys

from ..datasets.mocap import MOTIONS
from ..synth.alone import render_alone
from ..synth.config import MAX_PEOPLE, PATHS, RIGS, SynthConfig
from ..synth.generate import generate_dataset

_DEFAULTS = SynthConfig()


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="lt-synth", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="output folder (must be empty unless --overwrite)")
    p.add_argument(
        "--motion",
        choices=sorted(MOTIONS.values()),
        help=f"CMU capture: {MOTIONS['train']} (training) or {MOTIONS['test']} (held-out test); "
        "required unless --alone-of",
    )
    p.add_argument(
        "--alone-of",
        metavar="DIR",
        default=None,
        help="render each person of the multi-person dataset DIR alone (same scene, the others removed) "
        "into OUT/person<id>/; its settings are DIR's",
    )
    p.add_argument(
        "--people",
        type=int,
        nargs="+",
        default=None,
        metavar="ID",
        help="with --alone-of: the person ids to render (default: all)",
    )
    p.add_argument(
        "--frames", type=int, default=_DEFAULTS.frames, help="frames per sequence (default: the whole motion)"
    )
    p.add_argument(
        "--rate-hz",
        type=float,
        default=_DEFAULTS.rate_hz,
        help="motion resampling rate (default %(default)g)",
    )
    p.add_argument(
        "--every-nth",
        type=int,
        default=_DEFAULTS.every_nth,
        help="stride between rendered frames (default %(default)s)",
    )
    p.add_argument("--rig", choices=RIGS, default=_DEFAULTS.rig, help="camera rig (default %(default)s)")
    p.add_argument(
        "--num-rigs",
        type=int,
        default=_DEFAULTS.num_rigs,
        help="number of sequences / subjects S1..Sk (default %(default)s)",
    )
    p.add_argument(
        "--num-cameras",
        type=int,
        nargs="+",
        default=_DEFAULTS.num_cameras,
        metavar="N",
        help="random rigs: cameras per rig, or LO HI for a random count per sequence (default 4)",
    )
    p.add_argument("--seed", type=int, default=_DEFAULTS.seed, help="random seed (default %(default)s)")
    p.add_argument(
        "--image-size",
        type=int,
        nargs=2,
        default=_DEFAULTS.image_size,
        metavar=("W", "H"),
        help="image size (random rigs: default 1000 1000; h36m: the real cameras rescaled)",
    )
    p.add_argument(
        "--lens-pool",
        type=int,
        default=_DEFAULTS.lens_pool,
        help="random rigs: distinct lenses drawn per dataset (0: one per camera; default %(default)s)",
    )
    p.add_argument(
        "--occluder-prob",
        type=float,
        default=_DEFAULTS.occluder_prob,
        help="share of frames with occluding objects (default %(default)s)",
    )
    p.add_argument(
        "--floor-prob",
        type=float,
        default=_DEFAULTS.floor_prob,
        help="share of sequences with a floor (default %(default)s)",
    )
    p.add_argument(
        "--mirror-prob",
        type=float,
        default=_DEFAULTS.mirror_prob,
        help="share of frames rendered with the pose mirrored, left and right swapped (training sets)",
    )
    p.add_argument(
        "--pose-jitter-deg",
        type=float,
        default=_DEFAULTS.pose_jitter_deg,
        help="std. dev. of random limb rotations per frame, degrees (training sets; default 0)",
    )
    p.add_argument(
        "--num-people",
        type=int,
        nargs="+",
        default=None,
        metavar="N",
        help=f"people per scene (1..{MAX_PEOPLE}), or LO HI for a random count per sequence; more than "
        f"one person (or a range) adds the per-person ground truth people.npz (default 1)",
    )
    p.add_argument(
        "--paths",
        choices=PATHS,
        default=_DEFAULTS.paths,
        help="static: people move as captured; crossing: each also walks a straight line and the paths "
        "of persons 1 and 2 (3 and 4) cross (needs 2 or more people; default %(default)s)",
    )
    p.add_argument(
        "--jpeg-quality", type=int, default=_DEFAULTS.jpeg_quality, help="1..100 (default %(default)s)"
    )
    p.add_argument("--undistorted-copies", action="store_true", help="also write imageSequence-undistorted")
    p.add_argument("--overwrite", action="store_true", help="write into a non-empty folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def config_from_args(args: argparse.Namespace) -> SynthConfig:
    """The ``SynthConfig`` of parsed ``lt-synth`` flags (``ValueError`` for a malformed --num-cameras
    or --num-people)."""
    num_cameras = None
    if args.num_cameras is not None:
        if len(args.num_cameras) > 2:
            raise ValueError("--num-cameras takes N or LO HI")
        num_cameras = args.num_cameras[0] if len(args.num_cameras) == 1 else tuple(args.num_cameras)
    num_people = _DEFAULTS.num_people
    if args.num_people is not None:
        if len(args.num_people) > 2:
            raise ValueError("--num-people takes N or LO HI")
        num_people = args.num_people[0] if len(args.num_people) == 1 else tuple(args.num_people)
    return SynthConfig(
        motion=args.motion,
        frames=args.frames,
        rate_hz=args.rate_hz,
        every_nth=args.every_nth,
        rig=args.rig,
        num_rigs=args.num_rigs,
        num_cameras=num_cameras,
        seed=args.seed,
        image_size=None if args.image_size is None else tuple(args.image_size),
        occluder_prob=args.occluder_prob,
        floor_prob=args.floor_prob,
        lens_pool=args.lens_pool or None,  # 0: a new lens for every camera
        jpeg_quality=args.jpeg_quality,
        undistorted_copies=args.undistorted_copies,
        mirror_prob=args.mirror_prob,
        pose_jitter_deg=args.pose_jitter_deg,
        num_people=num_people,
        paths=args.paths,
    )


def _main_alone(args) -> int:
    try:
        summaries = render_alone(
            args.alone_of, args.out, args.people, overwrite=args.overwrite, progress=not args.no_progress
        )
    except (FileExistsError, FileNotFoundError, ValueError) as exc:
        print(f"lt-synth: error: {exc}", file=sys.stderr)
        return 2
    for person, s in summaries.items():
        print(
            f"lt-synth: person {person} of {args.alone_of} alone: {s.num_frames} frames "
            f"({s.num_sequences} sequences), {s.images_written} images in {s.out_dir} "
            f"({s.seconds_total:.1f} s)"
        )
    return 0


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.alone_of is not None:
        own = {"out", "alone_of", "people", "overwrite", "no_progress"}
        given = sorted(k for k, v in vars(args).items() if k not in own and v != parser.get_default(k))
        if given:
            parser.error(f"--alone-of takes its scene from DIR's manifest; drop {given}")
        return _main_alone(args)
    if args.motion is None:
        parser.error("the following arguments are required: --motion (or --alone-of)")
    if args.people is not None:
        parser.error("--people goes with --alone-of")
    try:
        summary = generate_dataset(
            args.out, config_from_args(args), overwrite=args.overwrite, progress=not args.no_progress
        )
    except (FileExistsError, ValueError) as exc:
        print(f"lt-synth: error: {exc}", file=sys.stderr)
        return 2
    s = summary
    print(
        f"lt-synth: wrote {s.num_frames} frames "
        f"({s.num_sequences} sequences x {s.num_frames // s.num_sequences}) of "
        f"motion {s.motion} ({s.split} split), {len(s.camera_names)} cameras, {s.images_written} images"
    )
    print(f"  labels: {s.labels_path}")
    if s.people_path is not None:
        print(f"  people: {s.people_path} (lt_core.synth.load_people)")
    print(f"  images: {s.out_dir}/<subject>/{s.motion}/imageSequence/<camera>/img_%06d.jpg")
    print(
        f"  speed: {s.frames_per_second:.2f} multi-view frames/s rendering + writing "
        f"({s.seconds_total:.1f} s in all)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
