"""Geometry: intrinsics, Habitat poses, unprojection (pinhole and equirectangular), map cells, max-height
winners, the soft projection and pose refinement.

Everything is batched over (B, T), device- and dtype-agnostic; conventions in docs/conventions.md and
:mod:`t4m.geometry.projection`.
"""

from t4m.geometry.checks import (
    check_depth,
    check_dim_match,
    check_intrinsics,
    check_map_size,
    check_number,
    check_positive,
    check_rigid_pose,
    check_shape,
    check_tensor,
)
from t4m.geometry.equirect import (
    CAMERA_MODELS,
    CameraModel,
    DepthKind,
    camera_points_to_equirect,
    check_camera,
    equirect_angles,
    equirect_directions,
    equirect_rays,
    equirect_to_camera_points,
)
from t4m.geometry.intrinsics import SMNET_VFOV, intrinsics_from_fov, smnet_intrinsics
from t4m.geometry.pose_refinement import PoseRefinement, reference_map, refine_poses
from t4m.geometry.poses import camera_to_world_to_habitat, habitat_to_camera_to_world
from t4m.geometry.projection import (
    MapProjection,
    MapProjector,
    camera_to_world,
    depth_to_camera_points,
    depth_to_world_points,
    project_to_map,
    top_down_labels,
    top_down_winners,
    world_to_cells,
)
from t4m.geometry.soft_projection import (
    SOFT_RULE,
    SOFT_TAU,
    SOFT_THRESHOLD,
    SequenceSplat,
    SoftMapProjection,
    SoftProjector,
    SoftRule,
    SoftSplat,
    cells_to_dense,
    soft_project_to_map,
    soft_splat,
    soft_splat_sequences,
    splat_features,
)

__all__ = [
    "CAMERA_MODELS",
    "SMNET_VFOV",
    "SOFT_RULE",
    "SOFT_TAU",
    "SOFT_THRESHOLD",
    "CameraModel",
    "DepthKind",
    "MapProjection",
    "MapProjector",
    "PoseRefinement",
    "SequenceSplat",
    "SoftMapProjection",
    "SoftProjector",
    "SoftRule",
    "SoftSplat",
    "camera_points_to_equirect",
    "camera_to_world",
    "camera_to_world_to_habitat",
    "cells_to_dense",
    "check_camera",
    "check_depth",
    "check_dim_match",
    "check_intrinsics",
    "check_map_size",
    "check_number",
    "check_positive",
    "check_rigid_pose",
    "check_shape",
    "check_tensor",
    "depth_to_camera_points",
    "depth_to_world_points",
    "equirect_angles",
    "equirect_directions",
    "equirect_rays",
    "equirect_to_camera_points",
    "habitat_to_camera_to_world",
    "intrinsics_from_fov",
    "project_to_map",
    "reference_map",
    "refine_poses",
    "smnet_intrinsics",
    "soft_project_to_map",
    "soft_splat",
    "soft_splat_sequences",
    "splat_features",
    "top_down_labels",
    "top_down_winners",
    "world_to_cells",
]
