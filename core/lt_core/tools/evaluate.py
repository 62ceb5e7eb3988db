"""`lt-eval`: the paper's tables for one or more models on a Human3.6M-format dataset.

Example::

    lt-eval --data data/h36m --subjects S9 S11 --every-nth 5 \\
        --method algebraic=live_alg:runs/live_alg/weights.pth \\
        --method volumetric_softmax=live_vol_softmax:runs/live_vol/weights.pth --sweep --out eval/

Writes ``results.md``, ``results.json``, ``per_joint.png`` and, with ``--sweep``,
``camera_sweep.png`` to ``--out`` (refuses to replace them unless ``--overwrite``). A method
without ``:WEIGHTS`` runs with random weights (useful only to check the pipeline).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import torch

from ..datasets.h36m_format import LABELS_FILENAME
from ..datasets.human36m import Human36MMultiView
from ..models import build_model, get_config, load_weights
from ..training.evaluation import (
    PELVIS_SOURCES,
    camera_sweep,
    evaluate_methods,
    plot_camera_sweep,
    plot_per_joint,
    write_json,
    write_markdown,
)

OUTPUTS = ("results.md", "results.json", "per_joint.png", "camera_sweep.png")


def parse_method(text: str) -> tuple[str, str, str | None]:
    """ "NAME=PRESET[:WEIGHTS]" -> (name, preset, weights or None)."""
    name, sep, rest = text.partition("=")
    if not sep or not name or not rest:
        raise ValueError(f"--method must be NAME=PRESET[:WEIGHTS], got {text!r}")
    preset, _, weights = rest.partition(":")
    if not preset:
        raise ValueError(f"--method {text!r}: empty preset")
    return name, preset, weights or None


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="lt-eval", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, help="dataset root (Human3.6M as prepared, or lt-synth output)")
    p.add_argument("--labels", default=None, help=f"labels file (default: ROOT/{LABELS_FILENAME})")
    p.add_argument(
        "--subjects", nargs="+", default=None, help="subjects to evaluate (default: all in the labels)"
    )
    p.add_argument(
        "--method",
        action="append",
        required=True,
        metavar="NAME=PRESET[:WEIGHTS]",
        help="a model to evaluate (repeatable), e.g. algebraic=live_alg:runs/live_alg/weights.pth",
    )
    p.add_argument(
        "--every-nth", type=int, default=5, help="evaluate every n-th frame (default 5, the paper's)"
    )
    p.add_argument("--undistorted", action="store_true", help="read the imageSequence-undistorted folders")
    p.add_argument(
        "--pelvis",
        choices=PELVIS_SOURCES,
        default="model",
        help="volumetric cube centre: the model's own estimate (default, the paper's) or the GT pelvis",
    )
    p.add_argument(
        "--include-damaged",
        action="store_true",
        help="keep the damaged S9 trials in the absolute error too (default: excluded)",
    )
    p.add_argument("--sweep", action="store_true", help="also run the camera-count sweep")
    p.add_argument("--subsets-per-count", type=int, default=5, help="camera subsets per count in the sweep")
    p.add_argument("--seed", type=int, default=0, help="seed of the sweep's subset draw")
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--out", default="eval", help="output folder (default ./eval)")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    p.add_argument("--device", default="auto", help="cpu, cuda, cuda:1 or auto (default)")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        specs = [parse_method(m) for m in args.method]
    except ValueError as exc:
        print(f"lt-eval: {exc}", file=sys.stderr)
        return 2
    names = [s[0] for s in specs]
    if len(set(names)) != len(names):
        print(f"lt-eval: method names must be distinct, got {names}", file=sys.stderr)
        return 2
    out = Path(args.out)
    existing = [str(out / f) for f in OUTPUTS if (out / f).exists()]
    if existing and not args.overwrite:
        print(f"lt-eval: outputs exist: {existing}; pass --overwrite to replace them", file=sys.stderr)
        return 1
    device = torch.device(
        ("cuda" if torch.cuda.is_available() else "cpu") if args.device == "auto" else args.device
    )
    labels = args.labels or os.path.join(args.data, LABELS_FILENAME)

    models, datasets = {}, {}
    for name, preset, weights in specs:
        config = get_config(preset)
        model = build_model(config)
        if weights:
            load_weights(model, weights, map_location="cpu")
        models[name] = model.to(device).eval()
        datasets[name] = Human36MMultiView(
            args.data,
            labels,
            args.subjects,
            config=config,
            every_nth_frame=args.every_nth,
            undistorted=args.undistorted,
        )
    common = dict(
        batch_size=args.batch_size,
        device=device,
        pelvis=args.pelvis,
        exclude_damaged=not args.include_damaged,
    )
    results = evaluate_methods(models, datasets, **common)
    results["meta"] = {
        "data": str(args.data),
        "subjects": args.subjects,
        "every_nth_frame": args.every_nth,
        "pelvis": args.pelvis,
        "methods": {n: {"preset": p, "weights": w} for n, p, w in specs},
        "num_frames": len(next(iter(datasets.values()))),
    }
    if args.sweep:
        results["camera_sweep"] = {
            name: camera_sweep(
                models[name],
                datasets[name],
                subsets_per_count=args.subsets_per_count,
                seed=args.seed,
                **common,
            )
            for name in models
        }
    written = [
        write_markdown(results, out / "results.md", overwrite=args.overwrite),
        write_json(results, out / "results.json", overwrite=args.overwrite),
        plot_per_joint(results, out / "per_joint.png", overwrite=args.overwrite),
    ]
    if args.sweep:
        written.append(plot_camera_sweep(results, out / "camera_sweep.png", overwrite=args.overwrite))
    for name, table in results["methods"].items():
        print(f"{name}: MPJPE relative {table['mpjpe_relative']:.1f} mm, absolute {table['mpjpe']:.1f} mm")
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


if __name__ == "__main__":
    sys.exit(main())
