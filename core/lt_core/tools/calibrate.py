"""``lt-calibrate``: camera intrinsics from a board; a rig's extrinsics from a board or a person.

Intrinsics (one calibration per camera, a folder / glob of images or a video each)::

    lt-calibrate intrinsics --board checkerboard --board-size 4x7 --square 0.06 \\
        --out calib/intrinsics cam01='calib/int/cam01_*.jpg' cam02=calib/int/cam02.mp4

writes ``<camera>.yaml`` (ROS camera_info YAML, as camera_calibration writes it),
``intrinsics.toml`` (the Pose2Sim / anipose rig layout, cameras at the origin) and
``intrinsics_report.json``; prints every view's RMS, the views dropped as outliers (named), the
image regions the board never covered, and a verdict.

Extrinsics (synchronised images / videos of a board seen by several cameras at once)::

    lt-calibrate extrinsics --method board --board charuco --board-size 7x5 --square 0.08 \\
        --marker 0.06 --dictionary DICT_5X5_100 --intrinsics calib/intrinsics/intrinsics.toml \\
        --floor --out calib/rig cam01=ext/cam01.mp4 cam02=ext/cam02.mp4 cam03=ext/cam03.mp4

writes ``rig.toml`` (what the node's ``rig_file`` and ``lt-bag from-video --calibration`` read),
``<camera>.yaml`` (ROS), ``extrinsics_report.json`` and ``rig.png`` (the cameras' frusta and the
board poses); prints each camera's reprojection RMS in px and mrad and a verdict. Without
``--intrinsics`` each camera's intrinsics are estimated from the same frames (less accurate than
close-up intrinsics: see the README's measurements).

Extrinsics from a person (synchronised videos of ONE person walking through the capture volume,
the cameras' intrinsics given; no board)::

    lt-calibrate extrinsics --method person --intrinsics calib/intrinsics/intrinsics.toml \
        --stature 1.72 --out calib/rig cam01=walk/cam01.mp4 cam02=walk/cam02.mp4 cam03=walk/cam03.mp4

reads the person's 2D joints with the project's own 2D stage and solves the rig from them
(:mod:`lt_core.calibration.person`: essential matrices, PnP, bundle adjustment, scale from the
stature, Z up from the body and the floor under the feet); the same files as the board method.
``--refine rig.toml`` starts from an existing rig and keeps its world frame and scale.

Nothing that exists is overwritten without ``--force`` (checked for every output before any is
written). Verdict thresholds: ``lt_core.calibration.checks``. Exit status: 0 ok or warn, 1 when
the verdict is fail (the files are written, for inspection), 2 for bad input (a message, no
traceback).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from lt_core.calibration.boards import BOARD_KINDS, Board, parse_size
from lt_core.calibration.checks import RMS_MRAD, RMS_PX, worst
from lt_core.calibration.errors import CalibrationError
from lt_core.calibration.intrinsics import DISTORTION_MODELS, OUTLIER_FACTOR, OUTLIER_PX, calibrate_intrinsics
from lt_core.calibration.person import DEFAULT_STATURE_M, MIN_CONFIDENCE, PERSON_RMS_MRAD, PERSON_RMS_PX
from lt_core.calibration.sources import (
    check_synchronised,
    default_step,
    detect_board,
    parse_sources,
)
from lt_core.camera import CalibrationFileError, CameraError, load_rig, save_opencv_yaml, save_toml_rig

EXIT_FAIL = 1
EXIT_ERROR = 2
DEFAULT_MAX_FRAMES = {"intrinsics": 80, "extrinsics": 200}


def _say(*args, **kwargs):
    print(*args, **kwargs, flush=True)


def _warn(message: str) -> None:
    text = message if message.startswith("warning:") else f"warning: {message}"
    print(text, file=sys.stderr, flush=True)


def _board_from_args(args) -> Board:
    missing = [o for o, v in (("--board-size", args.board_size), ("--square", args.square)) if v is None]
    if missing:
        raise CalibrationError(f"a board calibration needs {' and '.join(missing)}")
    cols, rows = parse_size(args.board_size)
    if args.board == "charuco" and (args.marker is None or args.dictionary is None):
        raise CalibrationError(
            "--board charuco needs --marker (marker side) and --dictionary (e.g. DICT_5X5_100)"
        )
    if args.board == "checkerboard" and (args.marker is not None or args.dictionary is not None):
        raise CalibrationError("--marker and --dictionary are for --board charuco")
    return Board(
        kind=args.board,
        cols=cols,
        rows=rows,
        square=float(args.square),
        marker=None if args.marker is None else float(args.marker),
        dictionary=args.dictionary,
        legacy=bool(args.legacy_charuco),
    )


def _output_paths(out: Path, names: list[str], files: list[str]) -> list[Path]:
    return [out / f"{n}.yaml" for n in names] + [out / f for f in files]


def _check_outputs(paths: list[Path], force: bool) -> None:
    """Refuse to start when an output exists (without --force) or cannot be written."""
    out = paths[0].parent
    if out.exists() and not out.is_dir():
        raise CalibrationError(f"--out {out} exists and is not a folder")
    existing = [p for p in paths if p.exists()]
    if existing and not force:
        listing = ", ".join(str(p) for p in existing)
        raise CalibrationError(f"would overwrite {listing}: pass --force to replace, or choose another --out")
    dirs = [p for p in existing if p.is_dir()]
    if dirs:
        raise CalibrationError(f"{dirs[0]} is a folder, not a file: remove it or choose another --out")


def _detect_all(sources, board, indices_per_source, quiet: bool, detector: str = "auto"):
    detections = []
    for src, indices in zip(sources, indices_per_source):
        if not quiet:
            what = (
                f"{len(indices)} image(s)"
                if src.kind == "images"
                else f"{len(indices)} frame(s) of {src.paths[0].name}"
            )
            _say(f"{src.name}: looking for the board in {what} ...")
        thorough = None if detector == "auto" else detector == "thorough"
        det = detect_board(src, board, indices, log=_warn, thorough=thorough)
        if not quiet:
            _say(f"{src.name}: board found in {len(det.found)} of {len(det.labels)}")
        detections.append(det)
    return detections


def _indices(src, step, max_frames):
    if step is None:
        step = default_step(src.frame_count, max_frames) if src.kind == "video" else 1
        cap = max_frames if src.kind == "video" else None
    else:
        cap = None
    return src.frame_indices(step, cap)


def _fmt_dist(dist) -> str:
    return " ".join(f"{v:+.5f}" for v in dist) if len(dist) else "(none)"


def _print_intrinsics(result) -> None:
    cam = result.camera
    _say(f"\n{cam.name}  {cam.width}x{cam.height}  model {result.model}")
    _say(f"  {'view':<32} {'points':>6} {'RMS px':>8}")
    for v in result.views:
        _say(f"  {v.label:<32} {v.points:>6} {v.rms_px:>8.3f}")
    for d in result.dropped:
        _say(
            f"  {d.label:<32} {'':>6} {d.rms_px:>8.3f}  "
            f"DROPPED (round {d.round}: above {d.threshold_px:.3f} px)"
        )
    for label in result.not_found:
        _say(f"  {label:<32} {'':>6} {'-':>8}  no board")
    _say(f"  fx {cam.fx:.2f}  fy {cam.fy:.2f}  cx {cam.cx:.2f}  cy {cam.cy:.2f}  dist {_fmt_dist(cam.dist)}")
    _say(
        f"  RMS {result.rms_px:.3f} px = {result.rms_mrad:.3f} mrad over {len(result.views)} views; "
        f"board over {100 * result.coverage.fraction:.0f}% of the image"
    )
    _say(f"  verdict: {result.verdict.level}")
    for reason in result.verdict.reasons:
        _say(f"    {reason}")


def run_intrinsics(args) -> int:
    board = _board_from_args(args)
    sources = parse_sources(args.sources)
    out = Path(args.out)
    names = [s.name for s in sources]
    outputs = _output_paths(out, names, [args.toml_name, "intrinsics_report.json"])
    _check_outputs(outputs, args.force)
    indices = [_indices(s, args.step, args.max_frames) for s in sources]
    detections = _detect_all(sources, board, indices, args.quiet, args.detector)
    results = []
    for det in detections:
        results.append(
            calibrate_intrinsics(
                det,
                board,
                model=args.model,
                outlier_factor=args.outlier_factor,
                outlier_px=args.outlier_px,
                fix_principal_point=args.fix_principal_point,
                fix_aspect_ratio=args.fix_aspect_ratio,
                unit=args.unit,
            )
        )
    for r in results:
        _print_intrinsics(r)
        for reason in r.verdict.reasons:
            if reason.startswith("warn: the board never covered"):
                _warn(f"{r.camera.name}: {reason[len('warn: ') :]}")
    out.mkdir(parents=True, exist_ok=True)
    for r in results:
        save_opencv_yaml(r.camera, out / f"{r.camera.name}.yaml", overwrite=args.force, style="ros")
    save_toml_rig([r.camera for r in results], out / args.toml_name, overwrite=args.force)
    level = worst(r.verdict.level for r in results)
    report = {
        "command": "intrinsics",
        "board": board.describe(),
        "verdict": level,
        "thresholds": {"rms_px": RMS_PX, "rms_mrad": RMS_MRAD},
        "cameras": [r.to_dict() for r in results],
    }
    _write_json(out / "intrinsics_report.json", report, args.force)
    _say(
        f"\n{'camera':<12} {'fx':>9} {'fy':>9} {'cx':>8} {'cy':>8} {'RMS px':>7} {'mrad':>6} "
        f"{'views':>5}  verdict"
    )
    for r in results:
        c = r.camera
        _say(
            f"{c.name:<12} {c.fx:>9.2f} {c.fy:>9.2f} {c.cx:>8.2f} {c.cy:>8.2f} {r.rms_px:>7.3f} "
            f"{r.rms_mrad:>6.3f} {len(r.views):>5}  {r.verdict.level}"
        )
    _say(f"wrote {', '.join(str(p) for p in outputs)}")
    _say(f"verdict: {level.upper()}")
    return EXIT_FAIL if level == "fail" else 0


def _write_json(path: Path, data: dict, force: bool) -> None:
    if path.exists() and not force:
        raise FileExistsError(f"{path} exists; pass --force to replace it")

    def clean(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if isinstance(x, np.generic):
            return clean(x.item())
        return x

    path.write_text(json.dumps(clean(data), indent=2) + "\n", encoding="utf-8")


def _load_intrinsics(paths: list[str]):
    cameras, described = [], []
    for p in paths:
        try:
            rig = load_rig(p)
        except CalibrationFileError as exc:
            raise CalibrationError(f"--intrinsics: {exc}") from None
        cameras += rig
        described.append(str(p))
    return cameras, ", ".join(described)


def run_extrinsics(args) -> int:
    sources = parse_sources(args.sources)
    if len(sources) < 2:
        raise CalibrationError(f"extrinsics need at least 2 cameras, got {len(sources)} source(s)")
    check_synchronised(sources)
    out = Path(args.out)
    names = [s.name for s in sources]
    files = [args.toml_name, "extrinsics_report.json"] + ([] if args.no_plot else ["rig.png"])
    outputs = _output_paths(out, names, files)
    _check_outputs(outputs, args.force)
    run = {"board": _board_extrinsics, "person": _person_extrinsics}[args.method]
    result = run(args, sources)
    return _write_rig(result, args, out, outputs)


def _board_extrinsics(args, sources):
    from lt_core.calibration.extrinsics import calibrate_board_extrinsics

    board = _board_from_args(args)
    if args.stature is not None or args.refine is not None:
        raise CalibrationError("--stature and --refine are for --method person")
    intrinsics, intrinsics_source = (None, "")
    if args.intrinsics:
        intrinsics, intrinsics_source = _load_intrinsics(args.intrinsics)
    if board.orientation_ambiguous:
        raise CalibrationError(
            f"a {board.cols}x{board.rows} checkerboard looks the same turned by 180 degrees (inner "
            "corner counts with an even sum), so cameras may number its corners from opposite ends: use "
            "one with one even and one odd count (e.g. 9x6, 4x7), or a ChArUco board"
        )
    indices = _indices(sources[0], args.step, args.max_frames)
    detections = _detect_all(sources, board, [indices] * len(sources), args.quiet, args.detector)
    return calibrate_board_extrinsics(
        detections,
        board,
        intrinsics,
        model=args.model,
        refine_intrinsics=args.refine_intrinsics,
        floor=args.floor,
        origin_frame=args.origin_frame,
        outlier_factor=args.outlier_factor,
        outlier_px=args.outlier_px,
        unit=args.unit,
        intrinsics_source=intrinsics_source,
        log=_warn,
    )


def _source_size(src) -> tuple[int, int]:
    """(width, height) of a source's frames (its first image, for image sets)."""
    if src.video_size is not None:
        return src.video_size
    _, image = next(src.frames([0]))
    return image.shape[1], image.shape[0]


def _person_extrinsics(args, sources):
    from lt_core.calibration.extrinsics import match_intrinsics
    from lt_core.calibration.person import calibrate_person_extrinsics
    from lt_core.calibration.person_views import read_person
    from lt_core.camera import MAX_ENCODER_CROP_PX

    board_options = ("board_size", "square", "marker", "dictionary")
    given = [f"--{o.replace('_', '-')}" for o in board_options if getattr(args, o) is not None]
    if given or args.floor or args.origin_frame is not None or args.refine_intrinsics:
        extra = given + [
            f for f, on in (("--floor", args.floor), ("--refine-intrinsics", args.refine_intrinsics)) if on
        ]
        extra += ["--origin-frame"] if args.origin_frame is not None else []
        raise CalibrationError(f"{', '.join(extra)}: board options, not for --method person")
    names = [s.name for s in sources]
    sizes = [_source_size(s) for s in sources]
    refine = None
    if args.refine:
        rig, _ = _load_intrinsics([args.refine])
        refine = match_intrinsics(names, sizes, rig, _warn, MAX_ENCODER_CROP_PX)
    if args.intrinsics:
        intrinsics, intrinsics_source = _load_intrinsics(args.intrinsics)
    elif refine is not None:
        intrinsics, intrinsics_source = refine, f"{args.refine} (--refine)"
    else:
        raise CalibrationError(
            "--method person needs the cameras' intrinsics: --intrinsics FILE (any rig file lt_core reads; "
            "its extrinsics are ignored), e.g. from lt-calibrate intrinsics, or --refine RIG"
        )
    cameras = match_intrinsics(names, sizes, intrinsics, _warn, MAX_ENCODER_CROP_PX)
    cameras = [c.with_unit("m").with_pose(np.eye(3), np.zeros(3)) for c in cameras]
    indices = _indices(sources[0], args.step, args.max_frames)
    if not args.quiet:
        _say(f"reading the person's 2D joints in {len(indices)} frame(s) of {len(sources)} cameras ...")
    obs = read_person(sources, cameras, indices, log=None if args.quiet else _say, warn=_warn)
    return calibrate_person_extrinsics(
        obs,
        stature_m=args.stature,
        refine=refine,
        unit=args.unit,
        min_confidence=args.min_confidence,
        intrinsics_source=intrinsics_source,
        log=None if args.quiet else _say,
    )


def _write_rig(result, args, out: Path, outputs: list[Path]) -> int:
    """Print the rig's report and write its files (the TOML, ROS YAML, report, picture)."""
    _say(f"\nworld: {result.world}")
    _say(f"intrinsics: {result.intrinsics_source}")
    _say(
        f"{'camera':<12} {'RMS px':>7} {'mrad':>6} {'frames':>6} {'points':>6}  "
        f"centre ({result.unit})  verdict"
    )
    for cam, rep in zip(result.cameras, result.reports):
        centre = " ".join(f"{v:+.3f}" for v in cam.center)
        _say(
            f"{rep.name:<12} {rep.rms_px:>7.3f} {rep.rms_mrad:>6.3f} {rep.frames:>6} {rep.points:>6}  "
            f"[{centre}]  {rep.verdict.level}"
        )
        for d in rep.dropped:
            _say(f"    dropped frame {d}")
        for reason in rep.verdict.reasons:
            _say(f"    {reason}")
    for reason in result.verdict.reasons:
        _say(f"  rig: {reason}")
    out.mkdir(parents=True, exist_ok=True)
    save_toml_rig(result.cameras, out / args.toml_name, overwrite=args.force)
    for cam in result.cameras:
        save_opencv_yaml(
            cam.with_pose(np.eye(3), np.zeros(3)), out / f"{cam.name}.yaml", overwrite=args.force, style="ros"
        )
    thresholds = (PERSON_RMS_PX, PERSON_RMS_MRAD) if result.method == "person" else (RMS_PX, RMS_MRAD)
    report = {
        "command": "extrinsics",
        **result.to_dict(),
        "thresholds": {"rms_px": thresholds[0], "rms_mrad": thresholds[1]},
    }
    _write_json(out / "extrinsics_report.json", report, args.force)
    written = [p for p in outputs if p.name != "rig.png"]
    if not args.no_plot:
        try:
            from lt_core.calibration.plot import plot_rig

            plot_rig(result, out / "rig.png")
            written.append(out / "rig.png")
        except ImportError:
            _warn("matplotlib is not installed: no rig.png (pip install matplotlib)")
    _say(f"wrote {', '.join(str(p) for p in written)}")
    level = result.overall_verdict()
    _say(f"verdict: {level.upper()}")
    return EXIT_FAIL if level == "fail" else 0


def _add_common(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "sources",
        nargs="+",
        metavar="[NAME=]SOURCE",
        help="per camera: a folder of images, a quoted glob ('cam01_*.jpg') or a video; NAME= names the "
        "camera (default: the folder, the video's stem or the glob's literal prefix)",
    )
    b = p.add_argument_group("board")
    b.add_argument(
        "--board", choices=BOARD_KINDS, default="checkerboard", help="board kind (default checkerboard)"
    )
    b.add_argument(
        "--board-size",
        help="COLSxROWS: a checkerboard's INNER corners (4x7), a ChArUco board's squares (7x5)",
    )
    b.add_argument("--square", type=float, help="square side, metres (sets the rig's unit)")
    b.add_argument("--marker", type=float, help="ChArUco marker side, metres")
    b.add_argument("--dictionary", help="ChArUco ArUco dictionary, e.g. DICT_4X4_50, DICT_5X5_100")
    b.add_argument("--legacy-charuco", action="store_true", help="ChArUco board made with OpenCV < 4.6")
    b.add_argument(
        "--detector",
        choices=("auto", "classic", "thorough"),
        default="auto",
        help="checkerboards: thorough adds OpenCV's sector-based detector where the classic one fails (finds "
        "more boards, ~0.7 s per HD frame); auto: thorough for images, classic for video frames",
    )
    p.add_argument(
        "--model",
        choices=tuple(DISTORTION_MODELS),
        default="plumb_bob",
        help="distortion model: " + "; ".join(f"{k}: {v[1]}" for k, v in DISTORTION_MODELS.items()),
    )
    p.add_argument(
        "--outlier-factor",
        type=float,
        default=OUTLIER_FACTOR,
        help=f"drop views with RMS above max(FACTOR x median, --outlier-px) (default {OUTLIER_FACTOR:g})",
    )
    p.add_argument(
        "--outlier-px", type=float, default=OUTLIER_PX, help=f"see --outlier-factor (default {OUTLIER_PX:g})"
    )
    p.add_argument(
        "--step", type=int, help="examine every STEP-th frame (videos: default so that at most --max-frames)"
    )
    p.add_argument(
        "--max-frames",
        type=int,
        default=DEFAULT_MAX_FRAMES[what],
        help=f"videos: examine at most this many frames (default {DEFAULT_MAX_FRAMES[what]})",
    )
    p.add_argument("--unit", choices=("m", "mm"), default="m", help="the unit --square is in (default m)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--force", action="store_true", help="replace existing output files")
    p.add_argument("--quiet", action="store_true", help="print less")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lt-calibrate",
        description="Camera calibration from a checkerboard or ChArUco board: intrinsics per camera, then "
        "a rig's extrinsics. Writes ROS camera_info YAML and the rig TOML the node and lt-bag read.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("intrinsics", help="per camera: K and distortion from views of a board")
    _add_common(p, "intrinsics")
    p.add_argument(
        "--fix-principal-point", action="store_true", help="keep the principal point at the image centre"
    )
    p.add_argument("--fix-aspect-ratio", action="store_true", help="square pixels (fx = fy)")
    p.add_argument(
        "--toml-name", default="intrinsics.toml", help="name of the rig TOML (default intrinsics.toml)"
    )
    p.set_defaults(run=run_intrinsics)

    p = sub.add_parser(
        "extrinsics", help="the rig: camera poses from a board seen by several cameras at once"
    )
    p.add_argument(
        "--method",
        choices=("board", "person"),
        default="board",
        help="board: synchronised views of a board; person: synchronised videos of ONE person walking "
        "through the capture volume (intrinsics needed)",
    )
    _add_common(p, "extrinsics")
    p.add_argument(
        "--intrinsics",
        nargs="+",
        metavar="FILE",
        help="the cameras' intrinsics: rig files lt_core reads (.toml, .yaml, .qca.txt), matched by camera "
        "name; default: estimated from these frames and refined with the rig (less accurate than close-up "
        "intrinsics)",
    )
    p.add_argument(
        "--refine-intrinsics",
        action="store_true",
        help="refine the --intrinsics with the rig (bundle adjustment); by default they are kept",
    )
    p.add_argument(
        "--floor", action="store_true", help="the board lies face up on the floor in the origin frame: Z up"
    )
    p.add_argument(
        "--origin-frame",
        type=int,
        help="frame index whose board defines the world (default: the one seen by the most cameras)",
    )
    person = p.add_argument_group("person (--method person)")
    person.add_argument(
        "--stature",
        type=float,
        help=f"the person's height, metres: the rig's scale (default: a {DEFAULT_STATURE_M} m adult's bone "
        "lengths, about +-8 %%)",
    )
    person.add_argument(
        "--refine",
        metavar="RIG",
        help="start from this rig (any rig file lt_core reads) and keep its world frame and scale",
    )
    person.add_argument(
        "--min-confidence",
        type=float,
        default=MIN_CONFIDENCE,
        help=f"2D joints below this confidence are not used (default {MIN_CONFIDENCE})",
    )
    p.add_argument("--no-plot", action="store_true", help="do not draw rig.png")
    p.add_argument("--toml-name", default="rig.toml", help="name of the rig TOML (default rig.toml)")
    p.set_defaults(run=run_extrinsics)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except (CalibrationError, CalibrationFileError, CameraError, FileExistsError) as exc:
        print(f"lt-calibrate: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except OSError as exc:
        print(f"lt-calibrate: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("lt-calibrate: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
