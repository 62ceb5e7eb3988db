"""Motion data for the project: BVH motion capture files and the vendored CMU captures.

``bvh`` reads BVH files and computes global joint positions (forward kinematics); ``mocap`` turns
the CMU captures into grounded 17-joint Human3.6M motions in the z-up world, split into a training
and a held-out test capture. Both need numpy only.
"""

from .bvh import BvhError, BvhFileNotFoundError, BvhMotion, forward_kinematics, load_bvh
from .mocap import (
    BVH_TO_WORLD,
    CMU_TO_H36M,
    CMU_UNIT_M,
    MOTIONS,
    MotionClip,
    cmu_to_h36m,
    load_cmu_motion,
    motion_split,
    place_motion,
)

__all__ = [
    "BVH_TO_WORLD",
    "CMU_TO_H36M",
    "CMU_UNIT_M",
    "MOTIONS",
    "BvhError",
    "BvhFileNotFoundError",
    "BvhMotion",
    "MotionClip",
    "cmu_to_h36m",
    "forward_kinematics",
    "load_bvh",
    "load_cmu_motion",
    "motion_split",
    "place_motion",
]
