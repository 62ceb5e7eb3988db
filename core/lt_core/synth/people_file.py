"""The per-person ground truth of multi-person synthetic datasets (``people.npz``) and its loader.

The file is written by ``generate_dataset`` next to the labels file whenever ``num_people`` is
not the integer 1; its layout is documented in ``lt_core.synth.generate``. Rows are the rows of
the labels file (one per rendered frame, all sequences), people are the columns.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

__all__ = ["PEOPLE_FILENAME", "PeopleLabels", "load_people", "save_people"]

PEOPLE_FILENAME = "people.npz"
# pixel_person values besides the ids 1..P.
NOBODY = 0  # background, floor or an occluding object
NOT_SEEN = -1  # the joint projects outside the image, the camera is unused or the person absent


@dataclass(frozen=True)
class PeopleLabels:
    """Every person of every frame of a synthetic dataset (F rows, P people, C cameras, J = 17).

    Attributes:
        subject_names: (S,) the sequences ("S1", ...).
        camera_names: (C,) the labels file's cameras.
        subject_idx: (F,) int, the row's sequence (index into ``subject_names``).
        frame_idx: (F,) int, the frame's number (its image files; the labels file's ``frame_idx``).
        person_ids: (P,) int, 1..P: the identity of each column, the same person in every frame
            of a sequence (sequences have different people).
        present: (F, P) bool, the person is in the scene (sequences may have fewer than P).
        joints_mm: (F, P, J, 3) float32, world mm, the rendered pose (NaN where absent).
        motion_frames: (F, P) int, the frame of the motion the person plays (-1 where absent).
        visible_views: (F, P, C) bool, every joint inside the camera's image with a margin
            (``people.visible_views``; occlusion ignored), False for unused cameras.
        boxes_tlbr: (F, P, C, 4) int16, the person's own box in the undistorted image (the labels
            file's box semantics; other people and objects ignored), zeros where none.
        pixel_person: (F, P, C, J) int8, whose body the image shows at the pixel nearest to the
            joint's (distorted) projection: an id, 0 (``NOBODY``: background, floor or an object)
            or -1 (``NOT_SEEN``: outside the image, unused camera, absent person).
    """

    subject_names: tuple
    camera_names: tuple
    subject_idx: np.ndarray
    frame_idx: np.ndarray
    person_ids: np.ndarray
    present: np.ndarray
    joints_mm: np.ndarray
    motion_frames: np.ndarray
    visible_views: np.ndarray
    boxes_tlbr: np.ndarray
    pixel_person: np.ndarray

    @property
    def num_frames(self) -> int:
        return len(self.frame_idx)

    @property
    def num_people(self) -> int:
        return len(self.person_ids)

    @property
    def joints_visible(self) -> np.ndarray:
        """(F, P, C, J) bool: the image shows the person itself at the joint (not hidden by another
        person or an object, and inside the image)."""
        return self.pixel_person == self.person_ids[None, :, None, None]

    def rows(self, subject: str) -> np.ndarray:
        """Row indices of sequence ``subject``, in frame order."""
        return np.flatnonzero(self.subject_idx == self.subject_names.index(subject))


_NAME_FIELDS = ("subject_names", "camera_names")


def save_people(path, labels: PeopleLabels) -> Path:
    """Write ``labels`` as a deflated ``.npz`` (``np.load`` reads it) whose bytes depend on the
    arrays only (fixed member times, unlike ``np.savez``): the same dataset gives the same file."""
    path = Path(os.fspath(path))
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for field in fields(PeopleLabels):
            value = getattr(labels, field.name)
            array = np.asarray([str(v) for v in value]) if field.name in _NAME_FIELDS else np.asarray(value)
            info = zipfile.ZipInfo(f"{field.name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, array, allow_pickle=False)
    return path


def load_people(path) -> PeopleLabels:
    """The per-person ground truth of a multi-person dataset.

    Args:
        path: the dataset's folder or its ``people.npz``.
    Raises:
        FileNotFoundError: no people file (a dataset made with ``num_people=1``: its labels file
            is its ground truth).
    """
    path = Path(os.fspath(path))
    if path.is_dir():
        path = path / PEOPLE_FILENAME
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: no people file; datasets made with num_people=1 have their labels file only"
        )
    with np.load(path, allow_pickle=False) as data:
        values = {}
        for field in fields(PeopleLabels):
            array = data[field.name]
            values[field.name] = tuple(str(v) for v in array) if field.name in _NAME_FIELDS else array
    return PeopleLabels(**values)
