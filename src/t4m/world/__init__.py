"""The embedded, procedurally generated indoor world: t4m's default dataset, no download needed.

Scenes of furnished rooms made of axis-aligned boxes (:mod:`~t4m.world.scene`, :mod:`~t4m.world.furniture`)
with per-category colours and procedural textures (:mod:`~t4m.world.materials`), a vectorised torch ray
caster (:mod:`~t4m.world.raycast`), random-walk trajectories (:mod:`~t4m.world.trajectory`), ground-truth
top-down maps (:mod:`~t4m.world.ground_truth`), presets (:mod:`~t4m.world.presets`) and a writer of SMNet's
training-data layout (:mod:`~t4m.world.writer`), tied together by :func:`build_world_dataset`; a
Matterport3D-like fixture in the published layout (:mod:`~t4m.world.mp3d_like`) and an export of scenes as
Matterport3D's and Replica's mesh files (:mod:`~t4m.world.export`).
"""

from t4m.layout import read_semmaps
from t4m.world.build import (
    build_world_dataset,
    crop_names,
    dataset_is_complete,
    generate_crop,
    generate_split,
    scene_generator,
)
from t4m.world.ground_truth import crop_world_shift, observed_mask, projected_labels, topdown_labels
from t4m.world.presets import PRESETS, WorldPreset, get_preset
from t4m.world.raycast import Frames, render
from t4m.world.scene import Scene, SceneObject, generate_scene, scene_from_boxes
from t4m.world.trajectory import Trajectory, look_around, pose_from_yaw, random_walk
from t4m.world.writer import Crop, read_crop

__all__ = [
    "PRESETS",
    "Crop",
    "Frames",
    "Scene",
    "SceneObject",
    "Trajectory",
    "WorldPreset",
    "build_world_dataset",
    "crop_names",
    "crop_world_shift",
    "dataset_is_complete",
    "generate_crop",
    "generate_scene",
    "generate_split",
    "get_preset",
    "look_around",
    "observed_mask",
    "pose_from_yaw",
    "projected_labels",
    "random_walk",
    "read_crop",
    "read_semmaps",
    "render",
    "scene_from_boxes",
    "scene_generator",
    "topdown_labels",
]
