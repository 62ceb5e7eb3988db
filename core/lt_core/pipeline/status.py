"""Per-view status of a synchronised set: one vocabulary for the pipeline, the node and the
diagnostics (the ROS layer maps it to ``lt_msgs/CameraContribution`` states and diagnostic levels
in one table)."""

from __future__ import annotations

import enum


class ViewStatus(enum.StrEnum):
    """What became of one camera's view in one set. The values are the names used in
    diagnostics, logs and the evaluation outputs (``ViewStatus.OK == "ok"``)."""

    OK = "ok"  # the view was used
    MISSING = "missing"  # no image in this set (camera stopped, or not synchronised)
    STALE = "stale"  # images arrive, but their stamps never fall into a set
    BAD_CALIBRATION = "bad_calibration"  # no or invalid calibration, or image size != calibration
    BAD_IMAGE = "bad_image"  # unknown encoding, truncated or corrupt data
    NO_PERSON = "no_person"  # the view was usable but no person was found in it
