"""Replica scenes from Habitat's release: ``{scene}/mesh.ply`` (vertex colours), ``habitat/mesh_semantic.ply``
(faces with ``object_id``) and ``habitat/info_semantic.json`` (``objects`` with ``id`` and ``class_name``).

A Replica scene is one level holding all its objects; labels follow SMNet's Replica mapping
(:data:`REPLICA_CLASS_TO_NAME`, then t4m's twelve labels). The meshes are z-up and get Habitat's rotation by
default (whether Replica's files need it is not settled: ``rotate=False`` keeps file coordinates).
Habitat rendered Replica from its PTex textures; t4m renders the vertex colours of ``mesh.ply`` (a
documented difference in rgb, none in depth or labels).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from t4m.render.matterport import label_of_name
from t4m.render.mesh import MeshFileError, MeshScene, load_appearance, load_semantic_ply, match_faces

__all__ = ["REPLICA_CLASS_TO_NAME", "load_replica", "read_replica_labels", "replica_files"]

REPLICA_CLASS_TO_NAME: dict[str, str] = {
    "chair": "chair",
    "cushion": "cushion",
    "table": "table",
    "indoor-plant": "plant",
    "pillow": "cushion",
    "plant-stand": "plant",
    "cabinet": "cabinet",
    "shelf": "shelving",
    "rack": "chest_of_drawers",
    "sofa": "sofa",
    "countertop": "counter",
    "sink": "sink",
    "base-cabinet": "cabinet",
    "wall-cabinet": "cabinet",
    "bed": "bed",
    "comforter": "bed",
    "desk": "table",
}
"""SMNet's mapping of Replica class names onto t4m's label names (every other class is void)."""


def replica_files(root: str | Path, scene: str) -> dict[str, Path]:
    """``mesh``, ``semantic`` and ``info`` paths of a Replica scene."""
    folder = Path(root) / scene
    return {
        "mesh": folder / "mesh.ply",
        "semantic": folder / "habitat" / "mesh_semantic.ply",
        "info": folder / "habitat" / "info_semantic.json",
    }


def read_replica_labels(path: str | Path, scene: str = "") -> np.ndarray:
    """``(M,)`` int64 t4m label of every object id of an ``info_semantic.json`` (0 for ids it does not list).

    Raises:
        MeshFileError: missing or malformed file.
    """
    path = Path(path)
    if not path.is_file():
        raise MeshFileError(f"scene {scene}: semantic info not found: {path}")
    try:
        objects = json.loads(path.read_text())["objects"]
        pairs = [(int(obj["id"]), str(obj.get("class_name", ""))) for obj in objects]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise MeshFileError(
            f"scene {scene}: {path} is not Replica's info_semantic.json "
            f"({{'objects': [{{'id', 'class_name'}}]}}): {type(err).__name__}: {err}"
        ) from err
    labels = np.zeros(max([i for i, _ in pairs], default=-1) + 1, dtype=np.int64)
    for index, name in pairs:
        if index >= 0:
            labels[index] = label_of_name(REPLICA_CLASS_TO_NAME.get(name, ""))
    return labels


def load_replica(root: str | Path, scene: str, rotate: bool = True) -> MeshScene:
    """Read Replica scene ``{root}/{scene}``.

    Args:
        root: folder of the Replica scenes.
        scene: scene name, e.g. ``room_0``.
        rotate: apply Habitat's z-up -> y-up rotation (the default; *uncertain* for Replica).

    Raises:
        MeshFileError: a missing or unreadable file (naming it and the scene).
    """
    files = replica_files(root, scene)
    labels = read_replica_labels(files["info"], scene)
    appearance = load_appearance(files["mesh"], scene, rotate=rotate)
    semantic = load_semantic_ply(files["semantic"], scene, rotate=rotate)
    return MeshScene(scene, appearance, semantic, labels, match_faces(appearance, semantic))
