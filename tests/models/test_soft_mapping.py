"""The soft projection inside the model: every memory reads it through one interface, its hard limit is the
max-height model, gradients reach depth, pose and a depth head, and whole tours stream."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from t4m.geometry import SoftRule, project_to_map, soft_splat_sequences
from t4m.models.depth import build_depth_head, list_depth_heads
from t4m.models.memory import list_memories
from t4m.models.trans4map import build_trans4map
from tests.geometry.test_soft_projection import _scene
from tests.models.test_memory_reference import randomised
from tests.models.test_trans4map import MAP, RESOLUTION, make_frames

SCENE_MAP = (40, 48)
HARD = SoftRule(0.05, tau=0.0, weights="nearest", pixels="image")


def set_initial_depth(model: nn.Module, metres: float) -> None:
    """Start the model's depth head at ``metres`` everywhere (the last layer's bias)."""
    head = model.depth_head
    nn.init.constant_(head.net[-1].bias, math.log(metres / (head.max_depth - metres)))


def scene_features(seed: int = 0):
    depth, intrinsics, pose, shift = _scene(seed=seed, dtype=torch.float64)
    gen = torch.Generator().manual_seed(seed)
    features = torch.randn(*depth.shape[:2], 5, 9, 11, generator=gen, dtype=torch.float64)
    return features, depth, intrinsics, pose, shift


@pytest.mark.parametrize("name", list_memories())
def test_every_memory_reads_the_hard_soft_splat_as_the_max_height_winners(name: str) -> None:
    features, depth, intrinsics, pose, shift = scene_features()
    memory = randomised(name, seed=3)
    indices = project_to_map(depth, intrinsics, pose, shift, SCENE_MAP, HARD.resolution).indices
    expected = memory(features, indices, tuple(depth.shape[2:]), SCENE_MAP)
    splat = soft_splat_sequences(depth, intrinsics, pose, shift, SCENE_MAP, HARD, features.shape[-2:])
    got = memory.accumulate(features, memory.plan(splat, SCENE_MAP))
    torch.testing.assert_close(got, expected, rtol=1e-9, atol=1e-10)


@pytest.mark.parametrize("name", list_memories())
def test_gradients_reach_depth_and_pose_through_every_memory(name: str) -> None:
    features, depth, intrinsics, pose, shift = scene_features(seed=1)
    memory = randomised(name, seed=4)
    depth, pose = depth.requires_grad_(True), pose.clone().requires_grad_(True)
    rule = SoftRule(0.05, tau=0.05)
    splat = soft_splat_sequences(depth, intrinsics, pose, shift, SCENE_MAP, rule, features.shape[-2:])
    memory.accumulate(features.requires_grad_(True), memory.plan(splat, SCENE_MAP)).square().sum().backward()
    for grad in (features.grad, depth.grad, pose.grad):
        assert grad is not None and bool(torch.isfinite(grad).all()) and bool((grad != 0).any())


def test_hard_soft_model_equals_the_max_height_model() -> None:
    torch.manual_seed(0)
    maxh = build_trans4map("mit_b0", "bam", map_size=MAP, resolution=RESOLUTION).eval()
    soft = build_trans4map(
        "mit_b0", "bam", map_size=MAP, resolution=RESOLUTION, projector="soft",
        soft_kwargs={"tau": 0.0, "weights": "nearest", "pixels": "image"},
    ).eval()  # fmt: skip
    soft.load_state_dict(maxh.state_dict())
    frames = make_frames(2, 3)
    with torch.no_grad():
        expected, got = maxh(**frames), soft(**frames)
    assert torch.equal(got.observed, expected.observed)
    torch.testing.assert_close(got.logits, expected.logits, rtol=1e-4, atol=1e-5)


def test_the_map_loss_reaches_depth_pose_and_the_depth_head() -> None:
    torch.manual_seed(1)
    frames = make_frames(1, 2)
    frames["depth"].requires_grad_(True)
    frames["pose"] = frames["pose"].clone().requires_grad_(True)
    sensor = build_trans4map("mit_b0", "gru", map_size=MAP, resolution=RESOLUTION, projector="soft")
    out = sensor(**frames)
    assert out.depth is None
    out.logits[:, 0][out.observed].sum().backward()
    for grad in (frames["depth"].grad, frames["pose"].grad):
        assert grad is not None and bool((grad != 0).any())

    predicted = build_trans4map(
        "mit_b0", "gru", map_size=MAP, resolution=RESOLUTION, projector="soft", depth_head="conv"
    )
    set_initial_depth(predicted, 1.5)  # the frames' surfaces: 1-2 m away
    out = predicted(**frames)
    assert out.depth.shape == frames["depth"].shape and bool((out.depth > 0).all())
    out.logits[:, 0][out.observed].sum().backward()  # the map loss alone, no depth loss
    head = predicted.depth_head.net[0].weight.grad
    assert head is not None and bool((head != 0).any())


def test_predicted_depth_ignores_the_given_depth() -> None:
    torch.manual_seed(2)
    model = build_trans4map(
        "mit_b0", "gru", map_size=MAP, resolution=RESOLUTION, projector="soft", depth_head="conv"
    ).eval()
    set_initial_depth(model, 1.5)
    frames = make_frames(1, 2)
    with torch.no_grad():
        first = model(**frames)
        frames["depth"] = torch.zeros_like(frames["depth"])
        again = model(**frames)
    assert first.observed.any()
    torch.testing.assert_close(again.logits, first.logits, rtol=0, atol=0)


@pytest.mark.parametrize("head", [None, "conv"])
def test_streamed_soft_tour_equals_the_whole_tour(head: str | None) -> None:
    torch.manual_seed(3)
    model = build_trans4map(
        "mit_b0", "bam", map_size=MAP, resolution=RESOLUTION, projector="soft", depth_head=head
    ).eval()
    if head:
        set_initial_depth(model, 1.5)
    frames = make_frames(1, 4)
    with torch.no_grad():
        expected = model(**frames)
    keys = ("rgb", "pose") if head else ("rgb", "depth", "pose")
    chunks = [{k: frames[k][:, part] for k in keys} for part in (slice(0, 3), slice(3, None))]
    got = model.infer_tour(chunks, MAP, frames["intrinsics"], frames["world_shift"])
    assert got.observed.any()
    assert torch.equal(got.observed, expected.observed)
    torch.testing.assert_close(got.logits, expected.logits, rtol=1e-4, atol=1e-5)


def test_soft_projection_needs_a_memory_of_entries_and_predicted_depth_an_rgb_encoder() -> None:
    with pytest.raises(ValueError, match="soft"):
        build_trans4map("mit_b0", "bam", map_size=MAP, projector="cubic")
    with pytest.raises(ValueError, match="modality='rgbd'"):
        build_trans4map("mit_b0", "bam", map_size=MAP, modality="rgbd", depth_head="conv")


@pytest.mark.parametrize("name", list_depth_heads())
def test_depth_heads(name: str) -> None:
    head = build_depth_head(name, in_channels=8, max_depth=6.0)
    features = torch.randn(3, 8, 5, 7, requires_grad=True)
    depth = head(features, (17, 25))
    assert depth.shape == (3, 17, 25) and bool((depth > 0).all()) and bool((depth < 6.0).all())
    depth.sum().backward()
    assert features.grad is not None and all(p.grad is not None for p in head.parameters())
    with pytest.raises(ValueError, match="features must have shape"):
        head(torch.zeros(3, 4, 5, 7), (17, 25))


def test_depth_heads_start_at_an_indoor_distance() -> None:
    head = build_depth_head("linear", in_channels=4)
    nn.init.zeros_(head.net.weight)
    torch.testing.assert_close(head(torch.randn(1, 4, 3, 3), (5, 5)), torch.full((1, 5, 5), 2.5))
    with pytest.raises(ValueError, match="unknown depth head 'mlp'; valid names: conv, linear"):
        build_depth_head("mlp", in_channels=4)
