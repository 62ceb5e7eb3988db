"""What :meth:`PosePipeline.process` returns for one synchronised set: the views' report once, then
every person found, each with its own pose, track id, per-view support and reasons.

One person is a list of one; nobody seen is an empty list (``reason`` says why). There is no
single-person result type: callers that want one skeleton take :attr:`PoseResult.primary`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..skeleton import JOINT_NAMES
from .status import ViewStatus

__all__ = ["PersonPose", "PoseResult"]


@dataclass(frozen=True)
class PersonPose:
    """One person's 3D pose in one set (N views, J joints). Arrays are numpy, world in the
    result's ``unit``.

    track_id: the person's track (``lt_core.pipeline.tracking``), stable over time, >= 1; 0 for a
        person none of whose joints was plausible (not tracked).
    track_confirmed: the track is born (seen in ``track_birth_frames`` consecutive sets).
    box_source: where the crops came from: "given" (the caller's boxes), "tracking" (the
        person's track reprojected) or "coarse" (found anew in whole frames).
    """

    keypoints_3d: np.ndarray  # (J, 3), NaN where invalid
    confidences: np.ndarray  # (J,) in [0, 1]
    valid: np.ndarray  # (J,) bool
    keypoints_2d: np.ndarray  # (N, J, 2) per input view, raw image pixels; NaN where not used
    view_used: np.ndarray  # (N,) bool: the views that carried this person
    reprojection_errors: np.ndarray  # (N,) mean pixels over valid joints; NaN if unused
    boxes: np.ndarray  # (N, 4) pinhole-plane boxes of its crops (left, top, right, bottom); NaN if none
    box_source: str
    track_id: int = 0
    track_confirmed: bool = False
    reason: str = ""  # why no joint is valid, when none is
    # Joints the plausibility rules made invalid, by reason (plausibility.REJECTION_REASONS).
    rejected: dict = field(default_factory=dict)

    @property
    def is_valid(self) -> bool:
        return bool(self.valid.any())

    @property
    def num_views_used(self) -> int:
        return int(self.view_used.sum())


@dataclass(frozen=True)
class PoseResult:
    """One set's people (see the module docstring).

    people: every person found, valid ones first by track id, then those the plausibility rules
        left without a valid joint (they are reported, not tracked).
    view_status: (N,) per input view, decided once for the set: ok (it carried at least one
        person), no_person (usable, nobody in it), missing, bad_calibration, bad_image.
    tracks_born / tracks_ended: track ids confirmed / ended at this set.
    detector_ran: the whole-frame person search ran in this set (its schedule:
        ``PipelineConfig.detect_interval``).
    tracking_reset: this set's stamp was not later than the previous set's, so every track ended
        before it (``PosePipeline.process``).
    """

    people: tuple[PersonPose, ...]
    view_status: list[ViewStatus]
    method: str
    model: str
    unit: str
    joint_names: tuple[str, ...] = JOINT_NAMES
    timings_ms: dict = field(default_factory=dict)
    reason: str = ""  # why nobody valid was found, when nobody was
    tracks_born: tuple[int, ...] = ()
    tracks_ended: tuple[int, ...] = ()
    detector_ran: bool = False
    refused_hints: int = 0  # people found through a track's crops but too far from it (tracking)
    tracking_reset: bool = False

    @property
    def valid_people(self) -> tuple[PersonPose, ...]:
        return tuple(p for p in self.people if p.is_valid)

    @property
    def is_valid(self) -> bool:
        """At least one person with a valid joint."""
        return bool(self.valid_people)

    @property
    def primary(self) -> PersonPose | None:
        """The person a single-skeleton consumer gets (the node's ``~/skeleton`` and ``~/poses``):
        the valid person tracked longest, i.e. of the lowest track id (ids grow with first
        sight), confirmed tracks before tentative ones; None when nobody valid is seen."""
        valid = self.valid_people
        if not valid:
            return None
        return min(valid, key=lambda p: (not p.track_confirmed, p.track_id))

    @property
    def view_used(self) -> np.ndarray:
        """(N,) bool: the views that carried at least one person."""
        return np.array([s == ViewStatus.OK for s in self.view_status], dtype=bool)
