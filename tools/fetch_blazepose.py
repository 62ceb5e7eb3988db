#!/usr/bin/env python3
"""Fetch MediaPipe's BlazePose GHUM models (Apache-2.0, Google) for lt_core's real-image 2D stage.

The two .tflite files ship inside the ``mediapipe`` wheel on PyPI. This script downloads that one
pinned wheel with pip (``--no-deps --only-binary=:all:``, nothing installed, mediapipe never
imported), checks the wheel's sha256, extracts just the two models with ``zipfile``, checks their
sha256 and writes them to ``core/lt_core/data/blazepose/`` (git-ignored). Idempotent: it does
nothing when both files are there with the pinned checksums. Called by ``tools/setup.sh``.

    python tools/fetch_blazepose.py [--dest DIR] [--force]
"""

from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

MEDIAPIPE_VERSION = "0.10.21"
WHEEL = f"mediapipe-{MEDIAPIPE_VERSION}-cp311-cp311-manylinux_2_28_x86_64.whl"
WHEEL_SHA256 = "05dc4a9e593655a79558d05d6227d31018c2537a4bd3362b51e230cf22aecfe3"
# file name -> (path inside the wheel, sha256)
MODELS = {
    "pose_detection.tflite": (
        "mediapipe/modules/pose_detection/pose_detection.tflite",
        "9ba9dd3d42efaaba86b4ff0122b06f29c4122e756b329d89dca1e297fd8f866c",
    ),
    "pose_landmark_full.tflite": (
        "mediapipe/modules/pose_landmark/pose_landmark_full.tflite",
        "e9a5c5cb17f736fafd4c2ec1da3b3d331d6edbe8a0d32395855aeb2cdfd64b9f",
    ),
}
DEFAULT_DEST = Path(__file__).resolve().parent.parent / "core" / "lt_core" / "data" / "blazepose"


def sha256(data_or_path: bytes | Path) -> str:
    if isinstance(data_or_path, bytes):
        return hashlib.sha256(data_or_path).hexdigest()
    return hashlib.sha256(data_or_path.read_bytes()).hexdigest()


def up_to_date(dest: Path) -> bool:
    return all(
        (dest / name).is_file() and sha256(dest / name) == digest for name, (_, digest) in MODELS.items()
    )


def fetch(dest: Path) -> None:
    with tempfile.TemporaryDirectory(prefix="lt_blazepose_") as tmp:
        cmd = [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--only-binary=:all:",
               "--python-version", "3.11", "--platform", "manylinux_2_28_x86_64",
               f"mediapipe=={MEDIAPIPE_VERSION}", "-d", tmp]  # fmt: skip
        print(f"[fetch_blazepose] downloading {WHEEL} (about 36 MB, not installed)", flush=True)
        subprocess.run(cmd, check=True)
        wheel = Path(tmp) / WHEEL
        if not wheel.is_file():
            raise SystemExit(f"[fetch_blazepose] pip did not produce {WHEEL}: {os.listdir(tmp)}")
        got = sha256(wheel)
        if got != WHEEL_SHA256:
            raise SystemExit(f"[fetch_blazepose] {WHEEL}: sha256 {got}, expected {WHEEL_SHA256}")
        dest.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(wheel) as z:
            for name, (member, digest) in MODELS.items():
                data = z.read(member)
                got = sha256(data)
                if got != digest:
                    raise SystemExit(f"[fetch_blazepose] {member}: sha256 {got}, expected {digest}")
                part = dest / (name + ".part")
                part.write_bytes(data)
                part.replace(dest / name)
                print(f"[fetch_blazepose] wrote {dest / name} ({len(data)} bytes, sha256 {digest[:16]}...)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dest", type=Path, default=DEFAULT_DEST)
    parser.add_argument("--force", action="store_true", help="download even when the files are up to date")
    args = parser.parse_args(argv)
    if up_to_date(args.dest) and not args.force:
        print("[fetch_blazepose] BlazePose models up to date")
        return 0
    fetch(args.dest)
    if not up_to_date(args.dest):
        raise SystemExit("[fetch_blazepose] files still missing or wrong after the download")
    return 0


if __name__ == "__main__":
    sys.exit(main())
