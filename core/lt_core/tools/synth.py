"""`lt-synth`: render a synthetic multi-view dataset (Human3.6M-as-prepared format) from real CMU motion.

Example::

    lt-synth --out data/synth-train --motion 01_01 --frames 200 --num-rigs 4
    lt-synth --out data/synth-test --motion 01_03 --frames 200 --seed 1

The training capture (01_01) and the held-out test capture (01_03) go to separate folders; see
``lt_core.synth.generate`` for the layout and the decisions.
"""

from __future__ import annotations

import argparse
import sys

from ..datasets.mocap import MOTIONS
from ..synth.generate import RIGS, generate_dataset


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="lt-synth", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="output folder (must be empty unless --overwrite)")
    p.add_argument("--motion", required=True, choices=sorted(MOTIONS.values()),
                   help=f"CMU capture: {MOTIONS['train']} (training) or {MOTIONS['test']} (held-out test)")
    p.add_argument("--frames", type=int, default=None, help="frames per sequence (default: the whole motion)")
    p.add_argument("--rate-hz", type=float, default=50.0, help="motion resampling rate (default 50)")
    p.add_argument("--every-nth", type=int, default=1, help="stride between rendered frames (default 1)")
    p.add_argument("--rig", choices=RIGS, default="h36m", help="camera rig (default h36m)")
    p.add_argument("--num-rigs", type=int, default=1, help="number of sequences / subjects S1..Sk (default 1)")
    p.add_argument("--num-cameras", type=int, nargs="+", default=None, metavar="N",
                   help="random rigs: cameras per rig, or LO HI for a random count per sequence (default 4)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--image-size", type=int, nargs=2, default=None, metavar=("W", "H"),
                   help="image size (random rigs: default 1000 1000; h36m: the real cameras rescaled)")
    p.add_argument("--lens-pool", type=int, default=8,
                   help="random rigs: number of distinct lenses drawn per dataset (0: one per camera)")
    p.add_argument("--occluder-prob", type=float, default=0.3, help="share of frames with occluding objects")
    p.add_argument("--floor-prob", type=float, default=0.7, help="share of sequences with a floor")
    p.add_argument("--mirror-prob", type=float, default=0.0,
                   help="share of frames rendered with the pose mirrored, left and right swapped (training sets)")
    p.add_argument("--pose-jitter-deg", type=float, default=0.0,
                   help="std. dev. of random limb rotations per frame, degrees (training sets; default 0)")
    p.add_argument("--jpeg-quality", type=int, default=92)
    p.add_argument("--undistorted-copies", action="store_true", help="also write imageSequence-undistorted")
    p.add_argument("--overwrite", action="store_true", help="write into a non-empty folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    num_cameras = None
    if args.num_cameras is not None:
        if len(args.num_cameras) > 2:
            print("lt-synth: error: --num-cameras takes N or LO HI", file=sys.stderr)
            return 2
        num_cameras = args.num_cameras[0] if len(args.num_cameras) == 1 else tuple(args.num_cameras)
    try:
        summary = generate_dataset(
            args.out, motion=args.motion, frames=args.frames, rate_hz=args.rate_hz, every_nth=args.every_nth,
            rig=args.rig, num_rigs=args.num_rigs, num_cameras=num_cameras, seed=args.seed,
            image_size=args.image_size, lens_pool=args.lens_pool or None, occluder_prob=args.occluder_prob,
            floor_prob=args.floor_prob, mirror_prob=args.mirror_prob, pose_jitter_deg=args.pose_jitter_deg,
            jpeg_quality=args.jpeg_quality, undistorted_copies=args.undistorted_copies, overwrite=args.overwrite,
            progress=not args.no_progress)
    except (FileExistsError, ValueError) as exc:
        print(f"lt-synth: error: {exc}", file=sys.stderr)
        return 2
    s = summary
    print(f"lt-synth: wrote {s.num_frames} frames ({s.num_sequences} sequences x {s.num_frames // s.num_sequences}) of "
          f"motion {s.motion} ({s.split} split), {len(s.camera_names)} cameras, {s.images_written} images")
    print(f"  labels: {s.labels_path}")
    print(f"  images: {s.out_dir}/<subject>/{s.motion}/imageSequence/<camera>/img_%06d.jpg")
    print(f"  speed: {s.frames_per_second:.2f} multi-view frames/s rendering + writing "
          f"({s.seconds_total:.1f} s in all)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
