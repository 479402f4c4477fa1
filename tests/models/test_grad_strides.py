"""Gradients come back with their parameters' strides (DDP's buckets take them without copies)."""

from __future__ import annotations

import torch

from t4m.models.grad_strides import RestrideGradient, same_layout
from t4m.models.trans4map import build_trans4map


def test_restride_only_where_size_one_dimensions_differ():
    param = torch.zeros(8, 1, 3, 3)  # a depthwise conv weight, strides (9, 9, 3, 1)
    hook = RestrideGradient(param)
    grad = torch.randn(8, 1, 3, 3).as_strided((8, 1, 3, 3), (9, 1, 3, 1))  # what oneDNN returns
    assert grad.stride() != param.stride() and same_layout(grad, param.stride())
    out = hook(grad)
    assert out.stride() == param.stride() and out.data_ptr() == grad.data_ptr()
    torch.testing.assert_close(out, grad, rtol=0, atol=0)
    full = torch.zeros(4, 2, 3, 3)
    real = torch.randn(4, 2, 3, 3).contiguous(memory_format=torch.channels_last)  # a different layout
    assert RestrideGradient(full)(real) is real


def test_every_gradient_has_its_parameters_strides():
    torch.manual_seed(0)
    model = build_trans4map("mit_b0", "bam", (20, 20), 0.1)
    rgb = torch.randint(0, 256, (1, 2, 3, 32, 48), dtype=torch.uint8)
    depth = torch.full((1, 2, 32, 48), 1.5)
    pose = torch.eye(4).repeat(1, 2, 1, 1)
    pose[..., 1, 3] = 1.25
    out = model(
        rgb, depth, pose, torch.tensor([[40.0, 0, 24], [0, 40, 16], [0, 0, 1]]), torch.tensor([[-1.0, 0, -1]])
    )
    out.logits.square().mean().backward()
    for name, param in model.named_parameters():
        if param.grad is not None:
            assert param.grad.stride() == param.stride(), name
