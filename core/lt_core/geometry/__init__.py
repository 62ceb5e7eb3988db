"""Batched, differentiable multi-view geometry on torch tensors.

- :mod:`.projection`: homogeneous coordinates, pinhole projection, pixel rescaling conventions.
- :mod:`.triangulation`: the paper's (confidence-)weighted DLT, reprojection errors, RANSAC + Huber.
- :mod:`.soft_argmax`: 2D / 3D soft-argmax.
- :mod:`.volume`: voxel grids, unprojection of features, view aggregation, nearest-voxel lookup,
  the fine per-joint cubes.
- :mod:`.association`: choosing one subject among several detected people across views.
"""

from lt_core.geometry.association import (
    SubjectSelection,
    associate_people,
    fix_left_right_swaps,
    match_readings_to_tracks,
    select_subject,
)
from lt_core.geometry.projection import (
    PIXEL_CONVENTIONS,
    from_homogeneous,
    heatmap_coords_to_image,
    pixel_rescale_matrix,
    project_points,
    to_homogeneous,
)
from lt_core.geometry.soft_argmax import soft_argmax_2d, soft_argmax_3d
from lt_core.geometry.triangulation import (
    DLT_SOLVERS,
    RansacTriangulation,
    Triangulation,
    reprojection_errors,
    triangulate_dlt,
    triangulate_ransac,
)
from lt_core.geometry.volume import (
    AGGREGATION_METHODS,
    SAMPLING_CONVENTIONS,
    JointCubeRefinement,
    aggregate_volumes,
    cube_coordinates,
    refine_in_joint_cubes,
    unproject_features,
    volume_values_at,
)

__all__ = [
    "associate_people",
    "match_readings_to_tracks",
    "SubjectSelection",
    "select_subject",
    "fix_left_right_swaps",
    "PIXEL_CONVENTIONS",
    "from_homogeneous",
    "heatmap_coords_to_image",
    "pixel_rescale_matrix",
    "project_points",
    "to_homogeneous",
    "soft_argmax_2d",
    "soft_argmax_3d",
    "DLT_SOLVERS",
    "RansacTriangulation",
    "Triangulation",
    "reprojection_errors",
    "triangulate_dlt",
    "triangulate_ransac",
    "AGGREGATION_METHODS",
    "SAMPLING_CONVENTIONS",
    "aggregate_volumes",
    "cube_coordinates",
    "unproject_features",
    "volume_values_at",
    "JointCubeRefinement",
    "refine_in_joint_cubes",
]
