"""Human3.6M as prepared for the published implementation: the labels file and the image layout.

Facts of the format (docs/REFERENCE_FORMATS.md); this module writes and reads it so that files
made by ``lt-synth`` and files users prepared for the published code are interchangeable.

Labels file (``human36m-multiview-labels-GTbboxes.npy``): a pickled dict (``np.save`` of a dict,
read with ``np.load(..., allow_pickle=True).item()``) with

- ``subject_names``: list of str, e.g. ``["S1", "S5", "S6", "S7", "S8", "S9", "S11"]``;
- ``camera_names``: list of str, e.g. ``["54138969", "55011271", "58860488", "60457274"]``;
- ``action_names``: list of str, the trial names ``"<Action>-<1|2>"`` used as folder names;
- ``cameras``: structured array ``(subjects, cameras)`` of ``CAMERA_DTYPE``: ``R`` (3, 3),
  ``t`` (3, 1), ``K`` (3, 3), ``dist`` (5,) = k1 k2 p1 p2 k3, float32; ``x_cam = R X + t``,
  world in millimetres;
- ``table``: structured array, one row per multi-view frame, of ``table_dtype(len(camera_names))``:
  ``subject_idx`` int8, ``action_idx`` int8, ``frame_idx`` int16, ``keypoints`` (17, 3) float32
  world mm, ``bbox_by_camera_tlbr`` (cameras, 4) int16 as (top, left, bottom, right) in pixels of
  the undistorted image; a box of all zeros means the view is missing.

Images: ``<root>/<subject>/<action>/imageSequence[-undistorted]/<camera>/img_%06d.jpg`` with file
number ``frame_idx + 1``. The undistorted folder holds images undistorted with the same K.

Loading runs ``pickle``: only open labels files you trust.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ..skeleton import NUM_JOINTS

__all__ = [
    "CAMERA_DTYPE",
    "DAMAGED_ACTIONS",
    "H36M_ACTION_NAMES",
    "H36M_ACTIONS",
    "H36M_SUBJECT_NAMES",
    "LABELS_FILENAME",
    "LABELS_KEYS",
    "LabelsFileError",
    "LabelsFileNotFoundError",
    "TABLE_DTYPE",
    "bbox_missing",
    "build_labels",
    "camera_record",
    "image_path",
    "is_damaged",
    "load_labels",
    "save_labels",
    "table_dtype",
    "validate_labels",
]

LABELS_FILENAME = "human36m-multiview-labels-GTbboxes.npy"
LABELS_KEYS = ("subject_names", "camera_names", "action_names", "cameras", "table")
H36M_SUBJECT_NAMES = ("S1", "S5", "S6", "S7", "S8", "S9", "S11")

CAMERA_DTYPE = np.dtype(
    [
        ("R", np.float32, (3, 3)),
        ("t", np.float32, (3, 1)),
        ("K", np.float32, (3, 3)),
        ("dist", np.float32, (5,)),
    ]
)


def table_dtype(num_cameras: int = 4, num_joints: int = NUM_JOINTS) -> np.dtype:
    """The dtype of the labels table for ``num_cameras`` views of ``num_joints`` joints."""
    for name, value in (("num_cameras", num_cameras), ("num_joints", num_joints)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return np.dtype(
        [
            ("subject_idx", np.int8),
            ("action_idx", np.int8),
            ("frame_idx", np.int16),
            ("keypoints", np.float32, (int(num_joints), 3)),
            ("bbox_by_camera_tlbr", np.int16, (int(num_cameras), 4)),
        ]
    )


TABLE_DTYPE = table_dtype()

# The 15 Human3.6M scenarios as spelt in the prepared folders. Order: the labels file's
# action_names list starts "Directions-1, Directions-2" and holds two trials of each action
# (REFERENCE_FORMATS.md); the rest of the published order is not recorded there, so this tuple
# uses the alphabetical order of the scenarios. Every labels file carries its own list and every
# reader here uses that list, never this constant, to decode ``action_idx``.
H36M_ACTIONS = (
    "Directions",
    "Discussion",
    "Eating",
    "Greeting",
    "Phoning",
    "Photo",
    "Posing",
    "Purchases",
    "Sitting",
    "SittingDown",
    "Smoking",
    "Waiting",
    "WalkDog",
    "Walking",
    "WalkTogether",
)
H36M_ACTION_NAMES = tuple(f"{action}-{trial}" for action in H36M_ACTIONS for trial in (1, 2))

# Trials whose ground truth is broken in Human3.6M; excluded from the absolute-MPJPE protocol.
DAMAGED_ACTIONS = {"S9": ("Greeting-2", "SittingDown-2", "Waiting-1")}

_INT8_MAX = np.iinfo(np.int8).max
_INT16 = np.iinfo(np.int16)


class LabelsFileError(ValueError):
    """A labels file (or dict) is missing, unreadable or does not follow the format."""


class LabelsFileNotFoundError(LabelsFileError, FileNotFoundError):
    """The labels file does not exist."""


def is_damaged(subject: str, action: str) -> bool:
    """Whether ``action`` of ``subject`` is one of the trials with damaged ground truth."""
    return action in DAMAGED_ACTIONS.get(subject, ())


def bbox_missing(bbox_tlbr: np.ndarray) -> np.ndarray:
    """(..., 4) boxes -> (...,) bool, True where the box is all zeros (view missing)."""
    return ~np.any(np.asarray(bbox_tlbr) != 0, axis=-1)


def image_path(
    root, subject: str, action: str, camera: str, frame_idx: int, *, undistorted: bool = False
) -> Path:
    """Path of one image: ``<root>/<subject>/<action>/imageSequence[-undistorted]/<camera>/img_%06d.jpg``.

    The file number is ``frame_idx + 1`` (the prepared frames are numbered from 1).
    """
    frame_idx = int(frame_idx)
    if frame_idx < 0:
        raise ValueError(f"frame_idx must be >= 0, got {frame_idx}")
    folder = "imageSequence-undistorted" if undistorted else "imageSequence"
    return (
        Path(os.fspath(root))
        / str(subject)
        / str(action)
        / folder
        / str(camera)
        / f"img_{frame_idx + 1:06d}.jpg"
    )


def camera_record(camera) -> np.ndarray:
    """One ``CAMERA_DTYPE`` record of a ``Camera`` (mm, no distortion or 5-coefficient plumb_bob)."""
    # Imported here: the format itself needs numpy only, ``lt_core.camera`` brings torch.
    from ..camera import Camera

    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a Camera, got {type(camera).__name__}")
    if camera.unit != "mm":
        # The format's world is millimetres; converting silently here would leave the table's
        # keypoints in another unit than the cameras.
        raise ValueError(
            f"camera {camera.name!r} is in {camera.unit!r}: the labels format is in mm, "
            "pass camera.with_unit('mm') and keypoints in mm"
        )
    if camera.distortion_model == "none":
        dist = np.zeros(5)
    elif camera.distortion_model == "plumb_bob":
        dist = camera.dist
    else:
        raise ValueError(
            f"camera {camera.name!r} has distortion model {camera.distortion_model!r}: the labels "
            "format stores only plumb_bob (k1 k2 p1 p2 k3)"
        )
    record = np.zeros((), dtype=CAMERA_DTYPE)
    record["R"] = camera.R
    record["t"] = camera.t.reshape(3, 1)
    record["K"] = camera.K
    record["dist"] = dist
    return record


def _names(value, key: str, source: str) -> list[str]:
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise LabelsFileError(f"{source}: {key} must be a list of names, got {type(value).__name__}")
    names = [str(v) for v in value]
    if not names:
        raise LabelsFileError(f"{source}: {key} is empty")
    if len(set(names)) != len(names):
        raise LabelsFileError(f"{source}: {key} has duplicate names: {names}")
    return names


def _check_fields(arr, expected: Mapping[str, tuple[str, tuple | None]], key: str, source: str) -> None:
    """Structured array ``arr`` has every field with the given dtype kind(s) and shape (None: any)."""
    if not isinstance(arr, np.ndarray) or arr.dtype.names is None:
        raise LabelsFileError(
            f"{source}: {key} must be a structured numpy array with fields {list(expected)}, "
            f"got {type(arr).__name__} {getattr(arr, 'dtype', '')}"
        )
    for field, (kinds, shape) in expected.items():
        if field not in arr.dtype.names:
            raise LabelsFileError(f"{source}: {key} is missing field {field!r} (has {list(arr.dtype.names)})")
        sub = arr.dtype.fields[field][0]
        if sub.base.kind not in kinds:
            raise LabelsFileError(
                f"{source}: {key}[{field!r}] must have a {'float' if kinds == 'f' else 'integer'} "
                f"dtype, got {sub.base}"
            )
        if shape is not None and sub.shape != shape:
            raise LabelsFileError(
                f"{source}: {key}[{field!r}] must have shape {shape} per entry, got {sub.shape}"
            )


def validate_labels(labels, source: str = "labels") -> dict:
    """Check a labels dict against the format; return it with the names as lists of str.

    Raises ``LabelsFileError`` naming ``source`` and the first problem found: a missing key, a
    field with the wrong dtype or shape, an index out of range, a malformed box.
    """
    if not isinstance(labels, Mapping):
        raise LabelsFileError(f"{source}: expected a dict of labels, got {type(labels).__name__}")
    missing = [k for k in LABELS_KEYS if k not in labels]
    if missing:
        raise LabelsFileError(f"{source}: missing key(s) {missing} (a labels dict has {list(LABELS_KEYS)})")
    subjects = _names(labels["subject_names"], "subject_names", source)
    cameras_names = _names(labels["camera_names"], "camera_names", source)
    actions = _names(labels["action_names"], "action_names", source)
    if len(subjects) > _INT8_MAX + 1 or len(actions) > _INT8_MAX + 1:
        raise LabelsFileError(f"{source}: at most {_INT8_MAX + 1} subjects and actions fit the int8 indices")

    cameras = labels["cameras"]
    _check_fields(
        cameras,
        {"R": ("f", (3, 3)), "t": ("f", (3, 1)), "K": ("f", (3, 3)), "dist": ("f", (5,))},
        "cameras",
        source,
    )
    if cameras.shape != (len(subjects), len(cameras_names)):
        raise LabelsFileError(
            f"{source}: cameras must have shape (subjects, cameras) = "
            f"({len(subjects)}, {len(cameras_names)}), got {cameras.shape}"
        )
    for field in ("R", "t", "K", "dist"):
        if not np.all(np.isfinite(cameras[field])):
            raise LabelsFileError(f"{source}: cameras[{field!r}] contains NaN or inf")

    table = labels["table"]
    _check_fields(table, {"keypoints": ("f", None)}, "table", source)
    # The joint count is the file's own (17 for Human3.6M); the camera count must match camera_names.
    kp_shape = table.dtype.fields["keypoints"][0].shape
    if len(kp_shape) != 2 or kp_shape[1] != 3 or kp_shape[0] < 1:
        raise LabelsFileError(
            f"{source}: table['keypoints'] must have shape (joints, 3) per row, got {kp_shape}"
        )
    _check_fields(
        table,
        {
            "subject_idx": ("iu", ()),
            "action_idx": ("iu", ()),
            "frame_idx": ("iu", ()),
            "keypoints": ("f", kp_shape),
            "bbox_by_camera_tlbr": ("iu", (len(cameras_names), 4)),
        },
        "table",
        source,
    )
    if table.ndim != 1:
        raise LabelsFileError(
            f"{source}: table must be one-dimensional (one row per frame), got shape {table.shape}"
        )
    for field, count, names in (
        ("subject_idx", len(subjects), "subject_names"),
        ("action_idx", len(actions), "action_names"),
    ):
        idx = table[field].astype(np.int64)
        bad = np.flatnonzero((idx < 0) | (idx >= count))
        if bad.size:
            raise LabelsFileError(
                f"{source}: table row {bad[0]}: {field} = {idx[bad[0]]} is out of range for the "
                f"{count} {names}"
            )
    frames = table["frame_idx"].astype(np.int64)
    bad = np.flatnonzero(frames < 0)
    if bad.size:
        raise LabelsFileError(f"{source}: table row {bad[0]}: frame_idx = {frames[bad[0]]} is negative")
    boxes = table["bbox_by_camera_tlbr"].astype(np.int64)
    present = ~bbox_missing(boxes)
    malformed = present & ((boxes[..., 2] <= boxes[..., 0]) | (boxes[..., 3] <= boxes[..., 1]))
    if malformed.any():
        row, cam = np.argwhere(malformed)[0]
        raise LabelsFileError(
            f"{source}: table row {row}, camera {cameras_names[cam]}: bbox (top, left, bottom, "
            f"right) = {boxes[row, cam].tolist()} needs bottom > top and right > left "
            "(all zeros marks a missing view)"
        )
    out = dict(labels)
    out.update(subject_names=subjects, camera_names=cameras_names, action_names=actions)
    return out


def _camera_array(cameras, subjects: list[str], camera_names: list[str]) -> np.ndarray:
    if isinstance(cameras, np.ndarray):
        if cameras.dtype.names is None:
            raise ValueError("cameras must be a structured array of CAMERA_DTYPE or a mapping of Cameras")
        missing = [f for f in CAMERA_DTYPE.names if f not in cameras.dtype.names]
        if missing:
            raise ValueError(f"cameras is missing field(s) {missing}")
        if cameras.shape != (len(subjects), len(camera_names)):
            raise ValueError(
                f"cameras must have shape (subjects, cameras) = ({len(subjects)}, {len(camera_names)}), "
                f"got {cameras.shape}"
            )
        out = np.zeros(cameras.shape, dtype=CAMERA_DTYPE)
        for field in CAMERA_DTYPE.names:
            out[field] = np.asarray(cameras[field]).reshape(out[field].shape)
        return out
    if not isinstance(cameras, Mapping):
        raise ValueError(
            f"cameras must be {{subject: {{camera: Camera}}}} or a structured array, got "
            f"{type(cameras).__name__}"
        )
    out = np.zeros((len(subjects), len(camera_names)), dtype=CAMERA_DTYPE)
    for i, subject in enumerate(subjects):
        if subject not in cameras:
            raise ValueError(f"cameras has no entry for subject {subject!r}")
        per_camera = cameras[subject]
        for j, name in enumerate(camera_names):
            if name not in per_camera:
                raise ValueError(f"cameras[{subject!r}] has no camera {name!r}")
            out[i, j] = camera_record(per_camera[name])
    return out


def build_labels(subject_names, camera_names, action_names, cameras, table: np.ndarray) -> dict:
    """A labels dict in the format, validated.

    Args:
        subject_names, camera_names, action_names: sequences of names (the indices of ``table``
            refer to them).
        cameras: ``{subject: {camera_name: Camera}}`` (mm, no or plumb_bob distortion) or a
            structured array (subjects, cameras) with the fields of ``CAMERA_DTYPE``.
        table: structured array with the fields of ``table_dtype(len(camera_names))``; it is cast
            to exactly that dtype (values that do not fit int8 / int16 raise).

    Returns:
        ``{"subject_names", "camera_names", "action_names", "cameras", "table"}``.
    """
    subjects = _names(subject_names, "subject_names", "build_labels")
    cams = _names(camera_names, "camera_names", "build_labels")
    actions = _names(action_names, "action_names", "build_labels")
    cam_array = _camera_array(cameras, subjects, cams)
    if not isinstance(table, np.ndarray) or table.dtype.names is None or "keypoints" not in table.dtype.names:
        raise ValueError("table must be a structured array with the fields of table_dtype(num_cameras)")
    kp_shape = table.dtype.fields["keypoints"][0].shape
    if len(kp_shape) != 2 or kp_shape[1] != 3:
        raise ValueError(f"table['keypoints'] must be (J, 3) per row, got {kp_shape}")
    dtype = table_dtype(len(cams), kp_shape[0])
    missing = [f for f in dtype.names if f not in table.dtype.names]
    if missing:
        raise ValueError(f"table is missing field(s) {missing}")
    table = np.asarray(table).reshape(-1)
    for field, info in (
        ("subject_idx", np.iinfo(np.int8)),
        ("action_idx", np.iinfo(np.int8)),
        ("frame_idx", _INT16),
        ("bbox_by_camera_tlbr", _INT16),
    ):
        values = np.asarray(table[field])
        if values.size and (values.min() < info.min or values.max() > info.max):
            raise ValueError(
                f"table[{field!r}] has values outside {info.dtype} ({values.min()}..{values.max()})"
            )
    out_table = np.zeros(table.shape, dtype=dtype)
    for field in dtype.names:
        src = np.asarray(table[field])
        if field == "bbox_by_camera_tlbr" and src.shape[1:] != (len(cams), 4):
            raise ValueError(
                f"table['bbox_by_camera_tlbr'] must be ({len(cams)}, 4) per row, got {src.shape[1:]}"
            )
        out_table[field] = src
    labels = {
        "subject_names": subjects,
        "camera_names": cams,
        "action_names": actions,
        "cameras": cam_array,
        "table": out_table,
    }
    try:
        return validate_labels(labels, "build_labels")
    except LabelsFileError as exc:
        raise ValueError(str(exc)) from None


def save_labels(labels, path, *, overwrite: bool = False) -> Path:
    """Validate ``labels`` and write them with ``np.save`` (a pickled dict) to exactly ``path``.

    Refuses to replace an existing file unless ``overwrite`` (a labels file is expensive to
    regenerate and easy to clobber by a repeated command). Returns the path written.
    """
    path = Path(os.fspath(path))
    labels = validate_labels(labels, str(path))
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path}: file exists; pass overwrite=True to replace it")
    path.parent.mkdir(parents=True, exist_ok=True)
    # Through a file object: np.save on a name appends ".npy" when missing, the caller's path must hold.
    with open(path, "wb") as f:
        np.save(f, labels, allow_pickle=True)
    return path


def load_labels(path) -> dict:
    """Read and validate a labels file; errors (``LabelsFileError``) name the file and the problem.

    Uses ``allow_pickle=True``, which the format requires: only open files you trust.
    """
    path = Path(os.fspath(path))
    source = str(path)
    if not path.exists():
        raise LabelsFileNotFoundError(f"{source}: labels file not found")
    if not path.is_file():
        raise LabelsFileError(f"{source}: is not a file")
    try:
        loaded = np.load(path, allow_pickle=True)
    except Exception as exc:  # numpy raises ValueError, OSError, UnpicklingError, EOFError ...
        raise LabelsFileError(
            f"{source}: cannot read as a .npy labels file: {type(exc).__name__}: {exc}"
        ) from None
    if isinstance(loaded, np.ndarray) and loaded.dtype == object and loaded.shape == ():
        loaded = loaded.item()
    if not isinstance(loaded, Mapping):
        what = (
            f"array {loaded.dtype} {loaded.shape}"
            if isinstance(loaded, np.ndarray)
            else type(loaded).__name__
        )
        raise LabelsFileError(f"{source}: expected a pickled dict of labels, got {what}")
    return validate_labels(loaded, source)
