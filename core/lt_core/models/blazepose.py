"""MediaPipe's BlazePose GHUM models (Apache-2.0, Google) as torch modules.

The ``.tflite`` files come from the ``mediapipe`` wheel (fetched and sha256-checked by
``tools/fetch_blazepose.py`` during ``make setup``; mediapipe is never installed or imported) and
are converted by :mod:`lt_core.models.tflite`. Both modules take RGB images **in [0, 1]**, NCHW,
any batch size, and return a dict keyed by the TFLite output tensor names (aliases below):

- :func:`load_pose_detector`: (B, 3, 224, 224). The graph wants [-1, 1] (its metadata:
  mean = std = 127.5 on 0..255 pixels); the module maps [0, 1] to it. ``Identity`` (B, 2254, 12):
  raw box / keypoint regressions per anchor; ``Identity_1`` (B, 2254, 1): score logits.
- :func:`load_pose_landmarker`: (B, 3, 256, 256) crops, fed as [0, 1] as MediaPipe's
  ``pose_landmark_by_roi`` graph does. ``Identity`` (B, 195): 39 landmarks x (x, y, z, visibility,
  presence) in crop pixels (visibility / presence are logits); ``Identity_1`` (B, 1): pose flag
  (a probability); ``Identity_2`` (B, 1, 256, 256): segmentation logits; ``Identity_3``
  (B, 39, 64, 64): heatmaps; ``Identity_4`` (B, 117): 39 world landmarks (x, y, z), metres.
  ``outputs=`` (aliases) builds only those: the 2D stage's ``TWO_D_STAGE_OUTPUTS`` leave out the
  segmentation decoder (full resolution, 40% of the model's time on CPU) and the world landmarks.

Anchors, decoding, NMS and crops are not here (see ``lt_core.pose2d``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import torch

from .tflite import TFLiteModule, file_sha256, load_tflite

__all__ = [
    "BLAZEPOSE_FILES",
    "DETECTOR_OUTPUTS",
    "LANDMARK_OUTPUTS",
    "TWO_D_STAGE_OUTPUTS",
    "MEDIAPIPE_VERSION",
    "blazepose_weights_path",
    "load_pose_detector",
    "load_pose_landmarker",
]

MEDIAPIPE_VERSION = "0.10.21"
# name -> (file name, sha256); must match tools/fetch_blazepose.py.
BLAZEPOSE_FILES = {
    "pose_detection": (
        "pose_detection.tflite",
        "9ba9dd3d42efaaba86b4ff0122b06f29c4122e756b329d89dca1e297fd8f866c",
    ),
    "pose_landmark_full": (
        "pose_landmark_full.tflite",
        "e9a5c5cb17f736fafd4c2ec1da3b3d331d6edbe8a0d32395855aeb2cdfd64b9f",
    ),
}
DETECTOR_OUTPUTS = {"regressors": "Identity", "scores": "Identity_1"}
LANDMARK_OUTPUTS = {
    "landmarks": "Identity",
    "pose_flag": "Identity_1",
    "segmentation": "Identity_2",
    "heatmaps": "Identity_3",
    "world_landmarks": "Identity_4",
}
# What the 2D stage reads (lt_core.models.blazepose_nets): joints, heatmaps, the pose flag.
TWO_D_STAGE_OUTPUTS = ("landmarks", "pose_flag", "heatmaps")
_DATA_DIR = Path(__file__).resolve().parent.parent / "data" / "blazepose"


def blazepose_weights_path(name: str, *, check_sha256: bool = False) -> Path:
    """Path of a BlazePose model file (``"pose_detection"`` or ``"pose_landmark_full"``).

    Looks in ``$LT_BLAZEPOSE_DIR`` if set, else ``lt_core/data/blazepose/``. Raises
    ``FileNotFoundError`` telling the user to run ``make setup`` when the file is absent, and
    ``ValueError`` on a checksum mismatch when ``check_sha256``.
    """
    if name not in BLAZEPOSE_FILES:
        raise KeyError(f"unknown BlazePose model {name!r}; known: {', '.join(BLAZEPOSE_FILES)}")
    file_name, digest = BLAZEPOSE_FILES[name]
    base = Path(os.environ.get("LT_BLAZEPOSE_DIR") or _DATA_DIR)
    path = base / file_name
    if not path.is_file():
        raise FileNotFoundError(
            f"BlazePose model {path} not found: run `make setup` (or `python tools/fetch_blazepose.py`), "
            f"which extracts it from the mediapipe=={MEDIAPIPE_VERSION} wheel"
        )
    if check_sha256 and (got := file_sha256(path)) != digest:
        raise ValueError(
            f"{path}: sha256 {got}, expected {digest}; rerun `python tools/fetch_blazepose.py --force`"
        )
    return path


def load_pose_detector(
    path: str | os.PathLike | None = None,
    *,
    memory_format: torch.memory_format = torch.channels_last,
    fuse: bool = True,
    onednn_graph: bool = True,
) -> TFLiteModule:
    """The BlazePose person detector: (B, 3, 224, 224) RGB in [0, 1] -> regressors and score logits.
    ``fuse``, ``onednn_graph``: see :func:`lt_core.models.tflite.build_tflite_module`."""
    return load_tflite(
        path or blazepose_weights_path("pose_detection"),
        input_scale=2.0,
        input_offset=-1.0,
        memory_format=memory_format,
        fuse=fuse,
        onednn_graph=onednn_graph,
    )


def load_pose_landmarker(
    path: str | os.PathLike | None = None,
    *,
    memory_format: torch.memory_format = torch.channels_last,
    fuse: bool = True,
    outputs: Sequence[str] | None = None,
    onednn_graph: bool = True,
) -> TFLiteModule:
    """BlazePose GHUM landmarks (full): (B, 3, 256, 256) RGB crops in [0, 1] -> the five outputs,
    or those of ``outputs`` (keys of ``LANDMARK_OUTPUTS``; the dict stays keyed by tensor name)."""
    path = path or blazepose_weights_path("pose_landmark_full")
    if outputs is not None:
        if isinstance(outputs, str) or not set(outputs) <= set(LANDMARK_OUTPUTS):
            raise ValueError(f"outputs {outputs!r} must be some of {list(LANDMARK_OUTPUTS)}")
        outputs = [LANDMARK_OUTPUTS[k] for k in outputs]
    return load_tflite(
        path, memory_format=memory_format, fuse=fuse, outputs=outputs, onednn_graph=onednn_graph
    )
