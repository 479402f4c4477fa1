"""Tests of t4m.models.trans4map: the composed model with the real encoder and projection, tiny settings."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from t4m.constants import IMAGENET_MEAN
from t4m.geometry import habitat_to_camera_to_world, project_to_map, smnet_intrinsics
from t4m.models.decoder import MapDecoder
from t4m.models.memory import build_memory
from t4m.models.trans4map import Trans4Map, Trans4MapOutput, build_trans4map

IMAGE = (32, 48)
MAP = (20, 20)
RESOLUTION = 0.05


def make_frames(batch: int, steps: int, seed: int = 0) -> dict[str, torch.Tensor]:
    """Random frames of a camera at 1.25 m turning on the spot, looking at surfaces 1-2 m away."""
    gen = torch.Generator().manual_seed(seed)
    yaw = torch.linspace(-0.3, 0.3, steps).expand(batch, steps) + 0.2 * torch.rand(batch, 1, generator=gen)
    rotations = torch.stack(
        (torch.zeros_like(yaw), torch.sin(yaw / 2), torch.zeros_like(yaw), torch.cos(yaw / 2)), dim=-1
    )
    positions = torch.tensor([0.0, 1.25, 0.0]).expand(batch, steps, 3)
    depth = 1.0 + torch.rand(batch, steps, *IMAGE, generator=gen)
    depth[:, :, :2] = 0.0  # some pixels without depth
    return {
        "rgb": torch.randint(0, 256, (batch, steps, 3, *IMAGE), generator=gen, dtype=torch.uint8),
        "depth": depth,
        "pose": habitat_to_camera_to_world(positions, rotations),
        "intrinsics": smnet_intrinsics(*IMAGE),
        # the camera looks down world -z: put it at the middle of the map's x range, 2 m behind row 0
        "world_shift": torch.tensor([-0.5, 0.0, -2.0]).expand(batch, 3).clone(),
    }


@pytest.fixture(scope="module")
def model() -> Trans4Map:
    torch.manual_seed(0)
    return build_trans4map("mit_b0", "bam", map_size=MAP, resolution=RESOLUTION).eval()


def first_conv(module: nn.Module) -> nn.Conv2d:
    return next(m for m in module.modules() if isinstance(m, nn.Conv2d) and m.in_channels == 3)


@pytest.mark.parametrize(("batch", "steps", "memory"), [(1, 2, "bam"), (2, 3, "bam"), (2, 2, "gru")])
def test_forward_backward_reaches_encoder(batch, steps, memory):
    torch.manual_seed(1)
    net = build_trans4map("mit_b0", memory, map_size=MAP, resolution=RESOLUTION)
    frames = make_frames(batch, steps)
    out = net(**frames)
    assert isinstance(out, Trans4MapOutput)
    assert out.logits.shape == (batch, 13, *MAP)
    assert out.observed.shape == (batch, *MAP) and out.observed.dtype == torch.bool
    assert out.observed.any() and not out.observed.all()
    target = torch.randint(0, 13, (batch, *MAP))
    loss = nn.functional.cross_entropy(out.logits.permute(0, 2, 3, 1)[out.observed], target[out.observed])
    loss.backward()
    grad = first_conv(net.encoder).weight.grad
    assert grad is not None and grad.abs().sum() > 0
    assert net.memory.rnn.weight_ih.grad.abs().sum() > 0


def test_precomputed_indices_match_online_projection(model):
    frames = make_frames(2, 3, seed=4)
    projection = project_to_map(
        frames["depth"], frames["intrinsics"], frames["pose"], frames["world_shift"], MAP, RESOLUTION
    )
    with torch.no_grad():
        online = model(**frames)
        offline = model(**frames, indices=projection.indices)
    torch.testing.assert_close(offline.logits, online.logits, rtol=0, atol=0)
    assert torch.equal(offline.observed, online.observed)
    assert torch.equal(online.observed, projection.observed)


def test_uint8_and_float_rgb_agree(model):
    frames = make_frames(1, 2, seed=2)
    with torch.no_grad():
        as_uint8 = model(**frames).logits
        frames["rgb"] = frames["rgb"].float()
        as_float = model(**frames).logits
    torch.testing.assert_close(as_uint8, as_float)


class RecordingEncoder(nn.Module):
    """Stride-4 conv encoder that keeps its last input (to check the normalisation and batching)."""

    def __init__(self) -> None:
        super().__init__()
        self.conv = nn.Conv2d(3, 64, 4, stride=4)
        self.seen: list[torch.Tensor] = []

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        self.seen.append(images)
        return self.conv(images)


def test_frames_are_normalised_and_encoded_in_one_batch():
    from t4m.geometry import MapProjector

    encoder = RecordingEncoder()
    net = Trans4Map(encoder, build_memory("gru"), MapDecoder(), MapProjector(MAP, RESOLUTION))
    frames = make_frames(2, 3)
    mean_colour = torch.tensor(IMAGENET_MEAN).view(1, 1, 3, 1, 1) * 255.0
    frames["rgb"] = mean_colour.expand(2, 3, 3, *IMAGE).clone()
    net(**frames)
    assert len(encoder.seen) == 1 and encoder.seen[0].shape == (6, 3, *IMAGE)
    torch.testing.assert_close(encoder.seen[0], torch.zeros(6, 3, *IMAGE))


def test_mit_b2_bam_parameter_count_matches_paper():
    with torch.device("meta"):
        net = build_trans4map("mit_b2", "bam", num_classes=13)
    count = sum(p.numel() for p in net.parameters())
    assert math.isclose(count, 27.5e6, rel_tol=0.04), count


def test_input_errors(model):
    frames = make_frames(2, 3)
    with pytest.raises(ValueError, match=r"rgb must have shape \(B, T, 3, H, W\)"):
        model(**{**frames, "rgb": frames["rgb"][:, 0]})
    with pytest.raises(ValueError, match="T mismatch") as info:
        model(**{**frames, "depth": frames["depth"][:, :2]})
    assert "depth" in str(info.value) and "rgb" in str(info.value)
    with pytest.raises(ValueError, match="B mismatch: pose"):
        model(**{**frames, "pose": frames["pose"][:1]})
    with pytest.raises(ValueError, match="image sizes disagree"):
        model(**{**frames, "depth": frames["depth"][..., :40]})
    with pytest.raises(ValueError, match="indices must have shape"):
        model(**frames, indices=torch.full((2, 3, 10), -1, dtype=torch.long))


def test_the_geometry_is_done_before_the_frames_are_encoded(model, monkeypatch):
    # its reads of values on the host (the entries' counts) then never wait for the encoder's queued work
    calls = []
    observe, encoder_forward = model.memory.observe, model.encoder.forward
    monkeypatch.setattr(model.memory, "observe", lambda *a: calls.append("observe") or observe(*a))
    monkeypatch.setattr(model.encoder, "forward", lambda *a: calls.append("encode") or encoder_forward(*a))
    frames = make_frames(1, 2)
    with torch.no_grad():
        out = model(**frames)
        geometry = (frames["depth"], frames["intrinsics"], frames["pose"], frames["world_shift"])
        indices = project_to_map(*geometry, MAP, RESOLUTION).indices
        expected = model.memory(model.encode(frames["rgb"]), indices, IMAGE, MAP)
    assert calls[:2] == ["observe", "encode"]
    assert torch.equal(out.logits, model.decoder(expected))


def test_a_training_step_runs_with_deterministic_algorithms_on_the_cpu():
    # trainer.deterministic=true keeps its meaning on the CPU (on CUDA it becomes "warn": the bilinear
    # upsampling's backward has no deterministic CUDA kernel)
    frames = make_frames(1, 2)
    grads = []
    before = torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(True)
    try:
        for _ in range(2):
            torch.manual_seed(0)
            net = build_trans4map("mit_b0", "bam", map_size=MAP, resolution=RESOLUTION)
            net(**frames).logits.square().mean().backward()
            grads.append(first_conv(net).weight.grad)
    finally:
        torch.use_deterministic_algorithms(before)
    assert torch.equal(*grads)
