"""The two-stage pipelines' modules: top-down fusion (winner, vote), label projection, the segmenters."""

from __future__ import annotations

import math

import pytest
import torch

from t4m.geometry import MapProjector, smnet_intrinsics
from t4m.models.baselines import (
    ProjSeg,
    SegGtProj,
    Segmenter,
    SegProj,
    TopDownFusion,
)
from t4m.models.encoder import build_encoder

# Two frames of 1 x 3 pixels looking along world -z (a rotation of pi about x turns the camera's y-down into
# the world's y-up); every hit lands in the one cell of a 1 x 1 map of 1 m cells, at the camera's height.
LOOK_DOWN_Z = torch.tensor([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
INTRINSICS = torch.tensor([[10.0, 0.0, 1.5], [0.0, 10.0, 0.5], [0.0, 0.0, 1.0]])


def _pose(height: float) -> torch.Tensor:
    pose = torch.eye(4)
    pose[:3, :3] = LOOK_DOWN_Z
    pose[:3, 3] = torch.tensor([0.0, height, 0.3])
    return pose


def disagreeing_frames() -> dict[str, torch.Tensor]:
    """Frame 0 (camera 0.2 m high) sees the cell with three pixels of label 3; frame 1 (0.8 m high) with one
    pixel of label 7, which is therefore the highest point of the cell."""
    depth = torch.tensor([[[[0.3, 0.3, 0.3]], [[0.0, 0.3, 0.0]]]])  # (1, 2, 1, 3) metres
    semantic = torch.tensor([[[[3, 3, 3]], [[0, 7, 0]]]])
    pose = torch.stack([_pose(0.2), _pose(0.8)])[None]
    rgb = torch.zeros(1, 2, 3, 1, 3, dtype=torch.uint8)
    rgb[0, 0] = 50
    rgb[0, 1, :, 0, 1] = torch.tensor([200, 100, 10], dtype=torch.uint8)
    return {"rgb": rgb, "depth": depth, "pose": pose, "semantic": semantic}


def _cell_label(fusion: str, frames: dict[str, torch.Tensor]) -> int:
    projection = SegGtProj(MapProjector((1, 1), 1.0), fusion=fusion)
    out = projection(frames, INTRINSICS, torch.tensor([[-0.5, 0.0, -0.5]]))
    assert bool(out.observed.all())
    return int(out.logits.argmax(1)[0, 0, 0])


def test_vote_differs_from_winner_when_two_frames_disagree() -> None:
    frames = disagreeing_frames()
    assert _cell_label("winner", frames) == 7  # the highest point's label
    assert _cell_label("vote", frames) == 3  # three points say 3, one says 7


def test_vote_ties_go_to_the_winner() -> None:
    frames = disagreeing_frames()
    frames["depth"][0, 0, 0, :2] = 0.0  # one point of label 3 left against one of label 7
    assert _cell_label("vote", frames) == 7


def test_unknown_fusion_names_the_options() -> None:
    with pytest.raises(ValueError, match="winner"):
        SegGtProj(MapProjector((1, 1), 1.0), fusion="mean")


def test_label_projection_needs_semantic_frames() -> None:
    frames = disagreeing_frames()
    del frames["semantic"]
    with pytest.raises(ValueError, match="'semantic'"):
        _cell_label("winner", frames)


def test_top_down_image_takes_the_highest_point() -> None:
    frames = disagreeing_frames()
    fused = TopDownFusion((1, 1), 1.0, 0.5)
    rgb_and_camera_y = ProjSeg(Segmenter(build_encoder("mit_b0")), MapProjector((1, 1), 1.0))
    values, _ = rgb_and_camera_y.pixel_values(frames)
    fused.add(values, frames["depth"], INTRINSICS, frames["pose"], torch.tensor([[-0.5, 0.0, -0.5]]))
    image, height = rgb_and_camera_y.top_down(fused)
    assert image[0, :, 0, 0].tolist() == [200.0, 100.0, 10.0]
    # the winner lies at the camera's height: 1.25 m above the floor
    assert math.isclose(float(height[0, 0, 0]), 1.25, abs_tol=1e-5)
    assert math.isclose(float(fused.height[0, 0, 0]), 0.8, abs_tol=1e-5)


def _scene(batch: int = 1, frames: int = 4) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(0)
    height, width = 24, 32
    pose = torch.eye(4).repeat(batch, frames, 1, 1)
    pose[..., :3, :3] = LOOK_DOWN_Z
    pose[..., 0, 3] = torch.linspace(-0.3, 0.3, frames)
    pose[..., 1, 3] = 1.25
    frames_ = {
        "rgb": torch.randint(
            0, 256, (batch, frames, 3, height, width), dtype=torch.uint8, generator=generator
        ),
        "depth": 0.5 + 2.0 * torch.rand(batch, frames, height, width, generator=generator),
        "pose": pose,
        "semantic": torch.randint(0, 13, (batch, frames, height, width), generator=generator),
    }
    return frames_, smnet_intrinsics(height, width), torch.tensor([[-1.5, 0.0, -3.0]]).repeat(batch, 1)


@pytest.mark.parametrize("fusion", ["winner", "vote"])
def test_streamed_tour_equals_one_pass(fusion: str) -> None:
    frames, intrinsics, shift = _scene()
    projection = SegGtProj(MapProjector((30, 30), 0.1), fusion=fusion)
    whole = projection(frames, intrinsics, shift)
    chunks = [{key: value[:, k : k + 2] for key, value in frames.items()} for k in (0, 2)]
    streamed = projection.infer_tour(chunks, (30, 30), intrinsics, shift)
    assert torch.equal(whole.logits, streamed.logits) and torch.equal(whole.observed, streamed.observed)
    assert 100 < int(whole.observed.sum()) < 900


def test_segmenters_predict_at_input_size_and_stream() -> None:
    torch.manual_seed(0)
    frames, intrinsics, shift = _scene()
    projector = MapProjector((30, 30), 0.1)
    segmenter = Segmenter(build_encoder("mit_b0"))
    assert segmenter(frames["rgb"]).shape == (1, 4, 13, 24, 32)
    seg_proj = SegProj(segmenter, SegGtProj(projector)).eval()
    proj_seg = ProjSeg(Segmenter(build_encoder("mit_b0", modality="rgbd")), projector).eval()
    chunks = [{key: value[:, k : k + 2] for key, value in frames.items()} for k in (0, 2)]
    for pipeline in (seg_proj, proj_seg):
        with torch.no_grad():
            whole = pipeline(frames, intrinsics, shift)
        streamed = pipeline.infer_tour(chunks, (30, 30), intrinsics, shift)
        assert whole.logits.shape == (1, 13, 30, 30)
        assert torch.allclose(whole.logits, streamed.logits, atol=1e-5)


def test_labels_outside_the_label_set_are_refused() -> None:
    frames = disagreeing_frames()
    frames["semantic"][0, 0, 0, 0] = 13
    for fusion in ("winner", "vote"):
        with pytest.raises(ValueError, match=r"\[0, 13\)"):
            _cell_label(fusion, frames)
