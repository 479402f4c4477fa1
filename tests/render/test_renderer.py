"""The Embree renderer against the torch ray caster, on procedural scenes exported as mesh files."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
import trimesh
from PIL import Image

from t4m.constants import FIREPLACE
from t4m.render import MeshRenderer, load_house
from t4m.render.mesh import MeshScene, SemanticMesh, load_appearance
from t4m.render.renderer import shade
from t4m.render.replica import load_replica
from t4m.world import render
from t4m.world.materials import TEXTURES
from t4m.world.raycast import cast_frames
from tests.render.conftest import HEIGHT, INTRINSICS, WIDTH


def _compare(out, ref) -> None:
    both = (out.depth > 0) & (ref.depth > 0)
    assert both.float().mean() > 0.95
    close = (out.depth - ref.depth).abs()[both] < 1e-3
    assert close.float().mean() >= 0.999
    assert (out.label == ref.label).float().mean() >= 0.995


@pytest.mark.parametrize("one_cast", [True, False])
def test_depth_and_labels_match_the_ray_caster(mp3d_export, one_cast: bool) -> None:
    root, exported = mp3d_export
    house = load_house(root, "synth0000")
    assert house.face_object is not None  # the export's two meshes are the same triangles
    for level, scene in enumerate(exported):
        mesh_scene = house.scene(level)
        if not one_cast:  # cast against the semantic mesh, as for Habitat's real files
            mesh_scene = dataclasses.replace(mesh_scene, face_object=None)
        out = MeshRenderer(mesh_scene, workers=2).render(scene.tour, INTRINSICS, HEIGHT, WIDTH)
        _compare(out, render(scene.scene, scene.tour, INTRINSICS, HEIGHT, WIDTH))
        assert set(out.label.unique().tolist()) > {0}


def test_untextured_faces_render_their_colour_and_workers_agree(mp3d_export) -> None:
    root, exported = mp3d_export
    scene = exported[0]
    house = load_house(root, "synth0000")
    parallel = MeshRenderer(house.scene(0), workers=2).render(scene.tour, INTRINSICS, HEIGHT, WIDTH)
    serial = MeshRenderer(house.scene(0), workers=1).render(scene.tour, INTRINSICS, HEIGHT, WIDTH)
    assert all(torch.equal(a, b) for a, b in zip(parallel, serial, strict=True))
    box = cast_frames(scene.scene.lo, scene.scene.hi, scene.tour, INTRINSICS, HEIGHT, WIDTH)[2].box
    box = box.view(len(scene.tour), HEIGHT, WIDTH)
    safe = box.clamp_min(0)
    plain = (box >= 0) & (scene.scene.kind[safe] == TEXTURES.index("plain"))
    same_box = parallel.object_id == torch.from_numpy(scene.box_object)[safe]
    # objects of several boxes may mix colours: keep pixels whose object is this one box
    single = torch.from_numpy(np.bincount(scene.box_object)[scene.box_object] == 1)[safe]
    check = plain & same_box & single
    assert check.float().mean() > 0.2
    expected = (scene.scene.colour_a[safe] * 255.0).round().to(torch.uint8)
    assert torch.equal(parallel.rgb[check], expected[check])


def test_bilinear_texel_lookup(tmp_path) -> None:
    # one square facing a camera: 2 x 2 texture, uv (0, 0) bottom-left .. (1, 1) top-right
    vertices = np.array([[-1, -1, 2], [1, -1, 2], [1, 1, 2], [-1, 1, 2]], float)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    texture = np.array([[[0, 0, 0], [200, 0, 0]], [[0, 100, 0], [0, 0, 40]]], np.uint8)  # rows top..bottom
    material = trimesh.visual.material.PBRMaterial(baseColorTexture=Image.fromarray(texture))
    mesh = trimesh.Trimesh(vertices, faces, visual=trimesh.visual.TextureVisuals(uv=uv, material=material))
    path = tmp_path / "quad.glb"
    mesh.export(path)
    appearance = load_appearance(path, rotate=False)
    # the centre of the texture (uv 0.5, 0.5) averages its four texels
    face = np.array([0]), np.array([0.0]), np.array([0.5])  # corner weights (0.5, 0, 0.5): uv (0.5, 0.5)
    assert shade(appearance, *face).tolist() == [[50, 25, 10]]
    # a texel centre (uv 0.25, 0.75: top-left texel) returns the texel
    centre = np.array([0]), np.array([0.25]), np.array([0.5])  # uv = 0.25*(1,0) + 0.5*(1,1) = (0.75, 0.5)
    expected = 0.5 * (texture[0, 1] + texture[1, 1].astype(float))  # x at the right column, y between rows
    assert shade(appearance, *centre).tolist() == [np.rint(expected).tolist()]
    semantic = SemanticMesh(appearance.vertices, appearance.faces, np.zeros(2, np.int64))
    scene = MeshScene("quad", appearance, semantic, np.array([3]), np.zeros(2, np.int64))
    camera = torch.tensor([[2.0, 0, 1], [0, 2.0, 1], [0, 0, 1]])
    out = MeshRenderer(scene, workers=1).render(torch.eye(4)[None], camera, 2, 2)
    # the four pixels see the centres of the four texels; image y runs down, texture v up: rows swap
    assert out.rgb[0].tolist() == texture[::-1].tolist()
    # the ray caster's float32 intersection: 2.0 or one ulp off it, depending on the CPU (Zen 3: 1.9999999)
    torch.testing.assert_close(out.depth, torch.full((1, 2, 2), 2.0), rtol=2e-7, atol=0.0)
    assert out.label.unique().tolist() == [3]


def test_replica_scene_matches_the_ray_caster(replica_export) -> None:
    root, exported = replica_export
    scene = exported[0]
    mesh_scene = load_replica(root, scene.env)
    out = MeshRenderer(mesh_scene, workers=1).render(scene.tour, INTRINSICS, HEIGHT, WIDTH)
    ref = render(scene.scene, scene.tour, INTRINSICS, HEIGHT, WIDTH)
    ref = ref._replace(label=torch.where(ref.label == FIREPLACE, 0, ref.label))  # not in SMNet's mapping
    _compare(out, ref)


def test_bad_inputs_say_what_is_wrong(mp3d_export) -> None:
    root, _ = mp3d_export
    renderer = MeshRenderer(load_house(root, "synth0000").scene(0), workers=1)
    with pytest.raises(ValueError, match=r"\(T, 4, 4\)"):
        renderer.render(torch.eye(4), INTRINSICS, 4, 4)
    with pytest.raises(ValueError, match="finite"):
        renderer.render(torch.full((1, 4, 4), float("nan")), INTRINSICS, 4, 4)
    with pytest.raises(ValueError, match="height"):
        renderer.render(torch.eye(4)[None], INTRINSICS, 0, 4)


def test_image_edges_off_the_tile_grid(mp3d_export) -> None:
    # 4 x 4 pixel tiles are traced as packets: an image whose sides are not multiples of 4 sees the same rays
    root, exported = mp3d_export
    renderer = MeshRenderer(load_house(root, "synth0000").scene(0), workers=2)
    tour = exported[0].tour[:2]
    small = renderer.render(tour, INTRINSICS, 13, 18)
    large = renderer.render(tour, INTRINSICS, 16, 20)
    for a, b in zip(small, large, strict=True):
        assert torch.equal(a, b[:, :13, :18])


def test_distance_matches_embreex_single_rays(mp3d_export) -> None:
    # the packet binding (t4m.render.embree) against embreex's own one-ray-at-a-time tracing of the mesh
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    root, exported = mp3d_export
    appearance = load_house(root, "synth0000").appearance
    rng = np.random.default_rng(0)
    origins = exported[0].tour[:, :3, 3].numpy().repeat(50, axis=0).astype(np.float32)
    directions = rng.normal(size=origins.shape).astype(np.float32)
    directions[:5] = (0.0, 1.0, 0.0)  # up, some out through open tops: misses
    origins[:5] = (0.0, 100.0, 0.0)
    reference = rtcore_scene.EmbreeScene()
    TriangleMesh(reference, appearance.vertices, appearance.faces)
    hit = reference.run(origins, directions, output=1)
    expected = np.where(hit["primID"] >= 0, hit["tfar"], np.inf)
    scene = MeshScene(
        "mesh", appearance, SemanticMesh(appearance.vertices, appearance.faces, np.zeros(0)), np.zeros(0)
    )
    got = MeshRenderer(scene, workers=2).distance(origins, directions)
    assert np.isinf(got[:5]).all() and np.isfinite(got[5:]).mean() > 0.9
    np.testing.assert_allclose(got, expected, rtol=1e-6)


def test_missing_embree_library_says_how_to_install(monkeypatch) -> None:
    import ctypes.util

    from t4m.render import embree

    monkeypatch.setattr(embree, "_library", None)
    monkeypatch.setattr(embree, "_candidates", lambda: [])
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    with pytest.raises(embree.EmbreeError, match="pip install embreex"):
        embree.library()
