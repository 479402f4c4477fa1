"""The mesh export of the procedural world: Matterport3D's and Replica's Habitat formats."""

from __future__ import annotations

import json

import numpy as np
import torch
import trimesh

from t4m.constants import CAMERA_HEIGHT
from t4m.geometry import habitat_to_camera_to_world
from t4m.world.export import LEVEL_RISE, tessellate


def test_matterport_files(mp3d_export) -> None:
    root, exported = mp3d_export
    folder = root / "synth0000"
    glb = trimesh.load(folder / "synth0000.glb")
    kinds = {mesh.visual.kind for mesh in glb.geometry.values()}
    assert kinds == {"texture", "vertex"}  # baked atlas pages and vertex-coloured plain faces
    faces = sum(len(m.faces) for m in glb.geometry.values())
    ply = trimesh.load(folder / "synth0000_semantic.ply", process=False)
    object_id = ply.metadata["_ply_raw"]["face"]["data"]["object_id"]
    assert len(ply.faces) == faces and len(object_id) == faces
    assert set(np.unique(object_id)) == set(np.concatenate([e.box_object for e in exported]).tolist())
    # z-up files: the file's z is Habitat's y
    z = ply.vertices[:, 2]
    assert z.min() < 0.0 and z.max() > LEVEL_RISE
    lines = (folder / "synth0000.house").read_text().splitlines()
    assert lines[0] == "ASCII 1.1" and sum(line.startswith("L ") for line in lines) == 2
    assert sum(line.startswith("O ") for line in lines) == int(object_id.max()) + 1
    splits = json.loads((root / "envs_splits.json").read_text())
    assert splits["train_envs"] == ["synth0000_0", "synth0000_1"] and splits["test_envs"] == []


def test_tours_are_habitat_agent_states(mp3d_export) -> None:
    root, exported = mp3d_export
    paths = json.loads((root / "paths.json").read_text())
    for level, scene in enumerate(exported):
        entry = paths[scene.env]
        positions = torch.tensor(entry["positions"], dtype=torch.float64)
        assert torch.allclose(positions[:, 1], torch.full_like(positions[:, 1], level * LEVEL_RISE))
        assert len(entry["actions"]) == len(positions) - 1 and set(entry["actions"]) <= {1, 2, 3}
        sensor = positions + torch.tensor([0.0, CAMERA_HEIGHT, 0.0], dtype=torch.float64)
        pose = habitat_to_camera_to_world(sensor, torch.tensor(entry["orientations"], dtype=torch.float64))
        torch.testing.assert_close(pose.float(), scene.tour, atol=1e-5, rtol=0)
    dims = json.loads((root / "houses_dim.json").read_text())
    assert set(dims) == {e.env for e in exported} and all(len(d["sizes"]) == 3 for d in dims.values())


def test_replica_files(replica_export) -> None:
    root, exported = replica_export
    scene = exported[0]
    mesh = trimesh.load(root / scene.env / "mesh.ply", process=False)
    raw = mesh.metadata["_ply_raw"]["face"]["data"]["vertex_indices"]
    assert raw["f1"].shape[1] == 4 and mesh.visual.kind == "vertex"  # quads with vertex colours
    info = json.loads((root / scene.env / "habitat" / "info_semantic.json").read_text())
    assert len(info["objects"]) == int(scene.box_object.max()) + 1
    assert {o["class_name"] for o in info["objects"]} >= {"wall", "floor"}


def _areas(mesh) -> np.ndarray:
    corners = mesh.vertices[mesh.faces].astype(np.float64)
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    return 0.5 * np.linalg.norm(normal, axis=1)


def test_tessellation_splits_faces_and_keeps_the_boxes(scenes) -> None:
    scene = scenes[0]
    coarse, fine = tessellate(scene), tessellate(scene, max_edge=0.2)
    assert len(fine.faces) > 4 * len(coarse.faces)
    np.testing.assert_allclose(_areas(fine).sum(), _areas(coarse).sum(), rtol=1e-4)
    for mesh in (coarse, fine):
        corners = mesh.vertices[mesh.faces]  # (F, 3, 3)
        lo, hi = scene.lo.numpy()[mesh.face_box], scene.hi.numpy()[mesh.face_box]
        assert (corners >= lo[:, None] - 1e-5).all() and (corners <= hi[:, None] + 1e-5).all()
        # counter-clockwise seen from outside: the normal points away from the box centre
        normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        assert (np.einsum("fi,fi->f", normal, corners.mean(1) - (lo + hi) / 2) > 0).all()
