"""The world's 360-degree panoramas (``tiny_pano``) and four narrow frames per waypoint (``tiny_narrow``):
range depth, the ground truth reproduced by the projected labels, and the narrow views' headings."""

from __future__ import annotations

import math

import hydra
import pytest
import torch

from t4m.geometry import MapProjector, equirect_angles
from t4m.models.baselines import SegGtProj
from t4m.world import (
    PRESETS,
    Crop,
    Trajectory,
    generate_split,
    get_preset,
    look_around,
    observed_mask,
    pose_from_yaw,
    projected_labels,
    render,
    scene_from_boxes,
)
from t4m.world.mp3d_like import write_mp3d_like
from tests.conftest import compose_config


@pytest.fixture(scope="module")
def pano_crops() -> list[Crop]:
    """Eight crops of the panorama preset (two scenes of the val split, seed 0)."""
    return list(generate_split("tiny_pano", "val", 8, seed=0))


def test_panorama_depth_is_the_range_along_the_ray() -> None:
    # a camera 1 m above a floor slab, 2 m in front of a wall (world +z), 3 m left of another (world +x)
    lo = torch.tensor([[-10.0, -0.1, -10.0], [-10.0, 0.0, 2.0], [3.0, 0.0, -10.0]])
    hi = torch.tensor([[10.0, 0.0, 10.0], [10.0, 5.0, 2.1], [3.1, 5.0, 10.0]])
    scene = scene_from_boxes(lo, hi, torch.tensor([0, 1, 2]))
    pose = pose_from_yaw(torch.tensor([[0.0, 1.0, 0.0]]), torch.tensor([0.0]))  # looking along +z
    height, width = 16, 32
    frames = render(scene, pose, torch.eye(3), height, width, camera="equirect")
    _, latitude = equirect_angles(height, width)
    # straight ahead (the columns and rows either side of the centre, at +-pi/32 of it): the wall
    # 2 m ahead; the camera's left is world +x (right = (-cos yaw, 0, sin yaw)): the wall 3 m away
    equator = frames.depth[0, 7:9]
    torch.testing.assert_close(equator[:, 15:17], torch.full((2, 2), 2 / math.cos(math.pi / 32) ** 2))
    torch.testing.assert_close(equator[:, 7:9], torch.full((2, 2), 3 / math.cos(math.pi / 32) ** 2))
    assert frames.label[0, 8, 16] == 1 and frames.label[0, 8, 8] == 2
    # the bottom row looks down: the floor at range 1 / sin(-lat)
    torch.testing.assert_close(frames.depth[0, -1], (1 / torch.sin(-latitude[-1])).expand(width))


def test_panorama_ground_truth_is_reproduced_by_the_projected_labels(pano_crops) -> None:
    """Seg GT -> Proj on panoramas, as tests/world/test_ground_truth.py does for the pinhole world."""
    spec = get_preset("tiny_pano")
    correct = total = 0
    for crop in pano_crops:
        assert tuple(crop.rgb.shape) == (4, 64, 128, 3)
        args = (crop.depth, crop.pose, crop.intrinsics, crop.world_shift, spec.map_size, spec.resolution)
        projected, observed = projected_labels(crop.label, *args, camera="equirect")
        assert torch.equal(observed, crop.observed)
        assert torch.equal(observed, observed_mask(*args, camera="equirect"))
        correct += int((projected[observed] == crop.semmap[observed]).sum())
        total += int(observed.sum())
    accuracy = correct / total
    print(f"Seg GT -> Proj accuracy on {len(pano_crops)} panorama crops: {accuracy:.4f} over {total} cells")
    assert accuracy >= 0.90
    # a panorama sees all around: more cells than a pinhole frame's field of view would give
    assert total / len(pano_crops) > 1000


def test_narrow_views_turn_right_around_each_waypoint() -> None:
    pano, narrow = get_preset("tiny_pano"), get_preset("tiny_narrow")
    assert pano.waypoints == narrow.waypoints == 4 and narrow.views == 4
    assert (
        pano.height * pano.width * pano.views == narrow.height * narrow.width * narrow.views
    )  # equal pixels
    positions, yaw = torch.tensor([[1.0, 1.25, 2.0], [1.0, 1.25, 2.1]]), torch.tensor([0.3, -1.2])
    walk = Trajectory(positions=positions, yaw=yaw, pose=pose_from_yaw(positions, yaw))
    views = look_around(walk, 4)
    assert views.pose.shape == (8, 4, 4)
    torch.testing.assert_close(views.positions, walk.positions.repeat_interleave(4, dim=0))
    # view k looks where the waypoint's camera has longitude k * 90 degrees: its right (+x) for k = 1
    for waypoint in range(2):
        forward, right = walk.pose[waypoint, :3, 2], walk.pose[waypoint, :3, 0]
        looks = views.pose[4 * waypoint : 4 * waypoint + 4, :3, 2]
        torch.testing.assert_close(looks, torch.stack([forward, right, -forward, -right]))
    assert look_around(walk, 1) is walk


def test_pinhole_presets_describe_themselves_without_camera_keys() -> None:
    assert "camera" not in PRESETS["tiny"].to_dict() and "views" not in PRESETS["paper"].to_dict()
    assert (
        PRESETS["tiny_pano"].to_dict()["camera"] == "equirect"
        and PRESETS["tiny_narrow"].to_dict()["views"] == 4
    )
    with pytest.raises(ValueError, match="width must be 2 \\* height"):
        PRESETS["tiny_pano"].__class__(**{**vars(PRESETS["tiny_pano"]), "width": 100})
    with pytest.raises(ValueError, match="multiple of views"):
        PRESETS["tiny_narrow"].__class__(**{**vars(PRESETS["tiny_narrow"]), "num_frames": 6})


def test_data_synthetic_pano_sets_the_projectors_camera(tmp_path) -> None:
    for data, camera in (("synthetic_pano", "equirect"), ("synthetic_narrow", "pinhole")):
        for projector in ("maxh", "soft"):
            cfg = compose_config(
                "train", [f"data={data}", f"model/projector={projector}", f"paths.data_dir={tmp_path}"]
            )
            assert hydra.utils.instantiate(cfg.model.projector).camera == camera
        assert hydra.utils.instantiate(cfg.data).preset == f"tiny_{data.removeprefix('synthetic_')}"
    mismatch = compose_config(
        "train", ["data=synthetic_pano", "data.camera=pinhole", f"paths.data_dir={tmp_path}"]
    )
    with pytest.raises(Exception, match=r"renders equirect frames but data\.camera is 'pinhole'"):
        hydra.utils.instantiate(mismatch.data)


def test_seg_gt_proj_model_projects_panoramas(pano_crops) -> None:
    """``model=seg_gt_proj`` with the equirect projector gives the hand projection of the labels."""
    spec = get_preset("tiny_pano")
    crop = pano_crops[0]
    model = SegGtProj(MapProjector(spec.map_size, spec.resolution, camera="equirect"))
    frames = {"depth": crop.depth[None], "pose": crop.pose[None], "semantic": crop.label[None]}
    out = model(frames, crop.intrinsics, crop.world_shift[None].to(torch.float32))
    args = (crop.depth, crop.pose, crop.intrinsics, crop.world_shift, spec.map_size, spec.resolution)
    projected, observed = projected_labels(crop.label, *args, camera="equirect")
    assert torch.equal(out.observed[0], observed)
    assert torch.equal(out.logits[0].argmax(0)[observed], projected[observed])


def test_the_matterport3d_like_fixture_refuses_panorama_presets(tmp_path) -> None:
    with pytest.raises(ValueError, match="pinhole camera, one frame per waypoint"):
        write_mp3d_like(tmp_path, preset="tiny_pano")
    with pytest.raises(ValueError, match="'tiny_narrow' is not such a preset"):
        write_mp3d_like(tmp_path, preset="tiny_narrow")
