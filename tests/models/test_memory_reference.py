"""Every registered memory against the autograd path and the published formulation (tests parametrised over
:func:`~t4m.models.memory.list_memories`: a new registration is tested without editing a list).

The autograd path (``scan(..., autograd=True)``, :mod:`t4m.models.memory.autograd`) steps every direction's
rule through its modules (``nn.GRUCell``, ``nn.LSTMCell``, ``nn.Linear``, a ``cell`` memory's cell) on the
observed rows, differentiated by autograd: the reference of the hand-written kernels. The published
formulation (:mod:`t4m.models.memory.published`, timed by ``benchmarks/bench_memory.py``) reads the features
through upsampled maps and the frames' inlier pixels, and writes the rows with boolean masks.

The cases are float64, where the kernels and autograd differ only by the order of their sums (and the CPU
kernels' tanh as 2 sigmoid(2x) - 1): 1e-10 relative leaves a margin of about six orders of magnitude over
rounding, while a wrong or missing gradient term is off by O(1).
"""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from t4m.compat.maxh import pixels_to_published_indices
from t4m.models.decoder import MapDecoder
from t4m.models.memory import build_memory, list_memories
from t4m.models.memory.base import AllocentricMemory
from t4m.models.memory.published import published_memory
from t4m.models.memory.sampling import gather_observed
from t4m.models.memory.scan import scan

TABLE5 = ("gru", "gru_conv", "gru_2cells", "bigru_concat", "bigru_gmlp_concat", "bigru_gmlp_conv")
PUBLISHED = (*TABLE5, "bigru_2cells_conv", "bam", "lstm", "replace")
"""The memories of the paper and the published code."""

TOLERANCE = {"rtol": 1e-10, "atol": 1e-12}


def autograd_memory(
    memory: AllocentricMemory,
    features: Tensor,
    indices: Tensor,
    image_size: tuple[int, int],
    map_size: tuple[int, int],
) -> Tensor:
    """``memory(features, indices, image_size, map_size)`` with every direction on the autograd path."""
    observed = gather_observed(features, indices, image_size)
    directions = memory.directions()
    states = scan(directions, observed, indices.shape[0] * indices.shape[2], autograd=True)
    return memory.finish(directions, states, indices.shape[0], map_size)


def make_inputs(batch=2, steps=4, channels=5, feat=(7, 9), image=(26, 34), map_size=(5, 6), p=0.4, seed=0):
    """Random float64 features (B, T, C, h, w) and winners (B, T, Hm * Wm) with some empty frames."""
    gen = torch.Generator().manual_seed(seed)
    features = torch.randn(batch, steps, channels, *feat, generator=gen, dtype=torch.float64)
    cells = map_size[0] * map_size[1]
    pixels = torch.randint(0, image[0] * image[1], (batch, steps, cells), generator=gen)
    pixels[..., 0] = image[0] * image[1] - 1
    observed = torch.rand(batch, steps, cells, generator=gen) < p
    indices = torch.where(observed, pixels, torch.full_like(pixels, -1))
    indices[0, 1] = -1  # a frame that sees nothing
    indices[:, :, 1] = -1  # a cell nobody sees
    return features, indices, image, map_size


def randomised(name: str, seed: int = 0, hidden_size: int = 8, **cfg) -> AllocentricMemory:
    """A float64 memory with parameters ~ N(0, 0.5^2) (larger than the init: a sensitive comparison)."""
    torch.manual_seed(seed)
    memory = build_memory(name, in_channels=5, hidden_size=hidden_size, **cfg).double()
    with torch.no_grad():
        for param in memory.parameters():
            param.normal_(0.0, 0.5)
    return memory


def grads(output: Tensor, memory: nn.Module, features: Tensor, weights: Tensor) -> list[Tensor]:
    params = [features, *memory.parameters()]
    return list(torch.autograd.grad((output * weights).sum(), params))


def rel(a: Tensor, b: Tensor) -> float:
    return float(((a - b).norm() / b.norm().clamp(min=1e-300)).detach())


def test_every_variant_is_registered():
    assert set(PUBLISHED) | {"cell"} <= set(list_memories())


@pytest.mark.parametrize("name", list_memories())
def test_fast_path_matches_autograd_path(name):
    memory = randomised(name)
    features, indices, image_size, map_size = make_inputs(seed=3)
    features.requires_grad_(True)
    fast = memory(features, indices, image_size, map_size)
    reference = autograd_memory(memory, features, indices, image_size, map_size)
    assert fast.shape == (2, memory.out_channels, *map_size)
    torch.testing.assert_close(fast, reference, **TOLERANCE)
    weights = torch.randn_like(reference)
    got, expected = grads(fast, memory, features, weights), grads(reference, memory, features, weights)
    assert all(g.abs().sum() > 0 for g in expected[:2])  # the features and the first parameter are reached
    for name_, g, e in zip(["features", *dict(memory.named_parameters())], got, expected, strict=True):
        torch.testing.assert_close(g, e, **TOLERANCE, msg=lambda m, n=name_: f"{n}: {m}")


@pytest.mark.parametrize("name", list_memories())
@pytest.mark.parametrize("segment_steps", [None, 2])
def test_checkpoint_matches_fast_path(name, segment_steps):
    memory = randomised(name, seed=1)
    ckpt = randomised(name, seed=1, checkpoint=True, segment_steps=segment_steps)
    features, indices, image_size, map_size = make_inputs(seed=4)
    features.requires_grad_(True)
    out = memory(features, indices, image_size, map_size)
    out_ckpt = ckpt(features, indices, image_size, map_size)
    torch.testing.assert_close(out_ckpt, out, rtol=1e-12, atol=1e-12)
    weights = torch.randn_like(out)
    for got, expected in zip(
        grads(out_ckpt, ckpt, features, weights), grads(out, memory, features, weights), strict=True
    ):
        torch.testing.assert_close(got, expected, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize(
    ("name", "out_channels", "params"),
    [
        ("gru", 256, {"rnn"}),
        ("gru_conv", 256, {"rnn", "fuse"}),
        ("gru_2cells", 256, {"rnn", "rnn2"}),
        ("bigru_concat", 512, {"rnn", "rnn_r"}),
        ("bigru_gmlp_concat", 512, {"rnn", "rnn_r", "gmlp"}),
        ("bigru_gmlp_conv", 256, {"rnn", "rnn_r", "gmlp", "fuse"}),
        ("bigru_2cells_conv", 256, {"rnn", "rnn2", "rnn_r", "rnn_r2", "fuse"}),
        ("bam", 256, {"rnn", "rnn_r", "fuse"}),
        ("lstm", 256, {"rnn"}),
        ("replace", 256, {"linlayer"}),
    ],
)
def test_structure_and_published_initialisation(name, out_channels, params):
    memory = build_memory(name, in_channels=64, hidden_size=256)
    assert memory.out_channels == out_channels
    assert {key.split(".")[0] for key in memory.state_dict()} == params
    for module in memory.modules():
        if isinstance(module, nn.RNNCellBase):
            for param in (module.weight_ih, module.weight_hh, module.bias_ih):
                assert 0.009 < param.abs().max() <= 0.01
            assert torch.count_nonzero(module.bias_hh) == 0
    decoder = MapDecoder(memory.out_channels)
    features, indices, image_size, map_size = make_inputs(batch=1, steps=2, channels=64, seed=2)
    out = decoder(memory(features.float(), indices, image_size, map_size))
    assert out.shape == (1, 13, 5, 6)


def test_gmlp_starts_as_identity_gate():
    memory = build_memory("bigru_gmlp_concat", in_channels=5, hidden_size=6).double()
    sgu = memory.gmlp.sgu
    assert torch.count_nonzero(sgu.spatial_weight) == 0 and float(sgu.spatial_bias.detach()) == 1.0
    z = torch.randn(1, 4, 3, 24, dtype=torch.float64)
    torch.testing.assert_close(sgu(z), z[..., :12])


def test_gmlp_mixes_tokens_locally_only():
    memory = randomised("bigru_gmlp_conv", hidden_size=6)
    block = memory.gmlp
    x = torch.randn(1, 12, 20, 20, dtype=torch.float64, requires_grad=True)
    y = block(x)
    (grad,) = torch.autograd.grad(y[0, :, 10, 10].sum(), x)
    reach = grad.abs().sum(dim=(0, 1)) > 0
    rows, cols = torch.nonzero(reach, as_tuple=True)
    assert reach.sum() > 1  # neighbours contribute
    assert (rows - 10).abs().max() <= 3 and (cols - 10).abs().max() <= 3  # within the 7x7 window


def test_gmlp_gate_is_one_kernel_convolved_over_every_channel():
    sgu = randomised("bigru_gmlp_conv", hidden_size=6).gmlp.sgu
    z = torch.randn(2, 9, 8, 24, dtype=torch.float64)
    u, v = z.chunk(2, dim=-1)
    v = sgu.norm(v)
    kernel = sgu.spatial_weight.view(1, 1, *sgu.spatial_weight.shape)
    planes = [F.conv2d(v[..., c][:, None], kernel, sgu.spatial_bias, padding=3) for c in range(12)]
    torch.testing.assert_close(sgu(z), u * torch.cat(planes, dim=1).permute(0, 2, 3, 1))


def test_replace_keeps_latest_observation():
    memory = randomised("replace")
    features, indices, image_size, map_size = make_inputs(seed=6)
    out = memory(features, indices, image_size, map_size)  # (B, H, Hm, Wm)
    b, cell = 1, int(torch.nonzero(indices[1, :, :].ge(0).sum(0) >= 2)[0])
    last = int(torch.nonzero(indices[b, :, cell] >= 0)[-1])
    full = F.interpolate(features[b, last][None], size=image_size, mode="bilinear", align_corners=True)
    x = full.flatten(2)[0, :, indices[b, last, cell]]
    expected = memory.linlayer(x)
    torch.testing.assert_close(out[b].flatten(1)[:, cell], expected)
    assert torch.all(out[:, :, 0, 1] == 0)  # cell 1 is never observed


def test_unknown_memory_lists_every_valid_name():
    with pytest.raises(ValueError, match="unknown memory 'gru3'") as info:
        build_memory("gru3")
    for name in list_memories():
        assert name in str(info.value)


# ------------------------------------------------------------------------------ published formulation


def published_layout(indices: Tensor, image_size: tuple[int, int], seed: int) -> tuple[Tensor, Tensor]:
    """Random inlier masks (B, T, H, W) holding every winner, and the winners' ranks among the inliers."""
    gen = torch.Generator().manual_seed(seed)
    batch, steps = indices.shape[:2]
    inliers = torch.rand(batch, steps, *image_size, generator=gen) < 0.5
    inliers.view(batch, steps, -1).scatter_(2, indices.clamp(min=0), True)
    return pixels_to_published_indices(indices, ~inliers), inliers


@pytest.mark.parametrize("name", list_memories())
def test_published_formulation_matches_fast_path(name):
    memory = randomised(name, seed=2)
    features, indices, image_size, map_size = make_inputs(seed=9)
    proj_indices, inliers = published_layout(indices, image_size, seed=9)
    features.requires_grad_(True)
    fast = memory(features, indices, image_size, map_size)
    published = published_memory(memory, features, proj_indices, inliers, map_size)
    assert rel(fast, published) < 1e-10
    weights = torch.randn_like(fast)
    for got, expected in zip(
        grads(fast, memory, features, weights), grads(published, memory, features, weights), strict=True
    ):
        assert rel(got, expected) < 1e-10


def test_published_state_dict_loads_into_bam_and_matches_published_formulation():
    hidden, channels, image, side = 8, 5, (26, 34), 6
    gen = torch.Generator().manual_seed(8)
    reference = {
        **build_memory("bam", in_channels=channels, hidden_size=hidden).state_dict(),
        **{f"decoder.{k}": v for k, v in MapDecoder(hidden).state_dict().items()},
    }
    state = {}
    for key, value in reference.items():
        if key.endswith("num_batches_tracked"):
            state[key] = value
        elif key.endswith("running_var"):
            state[key] = 0.5 + torch.rand(value.shape, generator=gen, dtype=torch.float64)
        else:
            state[key] = 0.5 * torch.randn(value.shape, generator=gen, dtype=torch.float64)
    assert {k.split(".")[0] for k in state} == {"rnn", "rnn_r", "fuse", "decoder"}
    features, indices, _, _ = make_inputs(
        batch=1, steps=4, channels=channels, image=image, map_size=(side, side)
    )
    proj_indices, inliers = published_layout(indices, image, seed=8)
    memory = build_memory("bam", in_channels=channels, hidden_size=hidden).double()
    memory.load_state_dict({k: v for k, v in state.items() if not k.startswith("decoder.")})
    decoder = MapDecoder(memory.out_channels).double().eval()
    decoder.load_state_dict({k[8:]: v for k, v in state.items() if k.startswith("decoder.")})
    with torch.no_grad():
        got = decoder(memory(features, indices, image, (side, side)))
        expected = decoder(published_memory(memory, features, proj_indices, inliers, (side, side)))
    assert rel(got, expected) < 1e-10
