"""The ``cell`` memory: any cell class through the scan with autograd, checked against the GRU kernels, the
published formulation and Hydra's configs; its errors on cells it cannot run."""

from __future__ import annotations

import re
from pathlib import Path

import hydra
import pytest
import torch
from torch import Tensor, nn

from t4m.models.memory import build_memory
from t4m.models.memory.cell import CellMemory
from t4m.models.memory.published import published_memory
from t4m.models.memory.sampling import gather_observed
from t4m.models.memory.scan import scan
from t4m.models.memory.stream import MemoryChunk, stream_memory
from tests.conftest import REPO, compose_config
from tests.models.test_memory_reference import TOLERANCE, grads, make_inputs, published_layout, randomised


class LeakyCell(nn.Module):
    """A cell from outside t4m: h' = (1 - a) h + a tanh(W x + U h), a = sigmoid(alpha) per channel."""

    def __init__(self, input_size: int, hidden_size: int) -> None:
        super().__init__()
        self.input = nn.Linear(input_size, hidden_size)
        self.recurrent = nn.Linear(hidden_size, hidden_size, bias=False)
        self.alpha = nn.Parameter(torch.zeros(hidden_size))

    def forward(self, x: Tensor, h: Tensor) -> Tensor:
        a = torch.sigmoid(self.alpha)
        return h + a * (torch.tanh(self.input(x) + self.recurrent(h)) - h)


class TwoStateCell(nn.Module):
    """Built right, but returns (h, c) like an LSTM cell."""

    def __init__(self, input_size: int, hidden_size: int) -> None:
        super().__init__()
        self.linear = nn.Linear(input_size, hidden_size)

    def forward(self, x: Tensor, h: Tensor) -> tuple[Tensor, Tensor]:
        return self.linear(x), h


class WideCell(TwoStateCell):
    """Returns one column too many."""

    def forward(self, x: Tensor, h: Tensor) -> Tensor:
        return torch.cat((self.linear(x), h[:, :1]), dim=1)


LEAKY = f"{__name__}.LeakyCell"


def assert_same_outputs_and_grads(fast: nn.Module, reference: nn.Module, seed: int) -> None:
    """``fast`` and ``reference`` (same parameters, in the same order) give the same memory and gradients."""
    features, indices, image_size, map_size = make_inputs(seed=seed)
    features.requires_grad_(True)
    got = fast(features, indices, image_size, map_size)
    expected = reference(features, indices, image_size, map_size)
    torch.testing.assert_close(got, expected, **TOLERANCE)
    weights = torch.randn_like(expected)
    for g, e in zip(
        grads(got, fast, features, weights), grads(expected, reference, features, weights), strict=True
    ):
        torch.testing.assert_close(g, e, **TOLERANCE)


@pytest.mark.parametrize(("kernel", "bidirectional"), [("gru", False), ("bam", True)])
def test_gru_cell_runs_what_the_gru_kernels_do(kernel, bidirectional):
    memory = randomised(kernel, seed=5)
    cell = build_memory("cell", in_channels=5, hidden_size=8, bidirectional=bidirectional).double()
    cell.load_state_dict(memory.state_dict())  # the same parameter names: rnn, rnn_r, fuse
    assert_same_outputs_and_grads(cell, memory, seed=5)


@pytest.mark.parametrize("cell_class", [LEAKY, LeakyCell, "torch.nn.RNNCell"])
@pytest.mark.parametrize("bidirectional", [False, True])
def test_any_cell_matches_the_published_formulation(cell_class, bidirectional):
    memory = randomised("cell", seed=6, cell_class=cell_class, bidirectional=bidirectional)
    assert isinstance(memory.rnn, LeakyCell if cell_class != "torch.nn.RNNCell" else nn.RNNCell)
    assert memory.out_channels == 8 and (memory.fuse is not None) == bidirectional
    features, indices, image_size, map_size = make_inputs(seed=6)
    proj_indices, inliers = published_layout(indices, image_size, seed=6)
    features.requires_grad_(True)
    fast = memory(features, indices, image_size, map_size)
    published = published_memory(memory, features, proj_indices, inliers, map_size)
    torch.testing.assert_close(fast, published, **TOLERANCE)
    weights = torch.randn_like(fast)
    for g, e in zip(
        grads(fast, memory, features, weights), grads(published, memory, features, weights), strict=True
    ):
        assert e.abs().sum() > 0
        torch.testing.assert_close(g, e, **TOLERANCE)


def test_autograd_keeps_only_the_observed_rows_per_step():
    memory = build_memory("cell", in_channels=5, hidden_size=8, cell_class="torch.nn.GRUCell")
    steps, map_size = 6, (40, 40)
    features = torch.randn(1, steps, 5, 4, 4, requires_grad=True)
    indices = torch.full((1, steps, 1600), -1)
    indices[0, :, torch.randperm(1600)[:30]] = torch.randint(0, 256, (steps, 30))  # 30 rows per step
    sizes = []
    with torch.autograd.graph.saved_tensors_hooks(lambda t: sizes.append(t.numel()) or t, lambda t: t):
        memory(features, indices, (16, 16), map_size).sum().backward()
    assert len(sizes) > steps and max(sizes) < 1600  # nothing of map size (1600 rows x 8) is kept


def test_streamed_tour_equals_the_whole_tour():
    memory = randomised("cell", seed=7, cell_class=LEAKY, bidirectional=True)
    features, indices, image_size, map_size = make_inputs(steps=4, seed=7)
    chunks = [
        MemoryChunk.from_indices(features[:, part], indices[:, part], image_size, map_size)
        for part in (slice(0, 2), slice(2, None))
    ]
    with torch.no_grad():
        expected = memory(features, indices, image_size, map_size)
    got = stream_memory(memory, chunks, map_size).memory
    torch.testing.assert_close(got, expected, **TOLERANCE)


def test_low_precision_products_keep_float32_states():
    memory = build_memory("cell", in_channels=5, hidden_size=8, cell_class=LEAKY)
    features, indices, image_size, _ = make_inputs(seed=8)
    observed = gather_observed(features.float(), indices, image_size)
    rows = indices.shape[0] * indices.shape[2]
    exact, low = (scan(memory.directions(), observed, rows, products=p)[0][0] for p in (None, torch.bfloat16))
    assert low.dtype == torch.float32 and not torch.equal(low, exact)  # the products ran in bfloat16
    torch.testing.assert_close(low, exact, rtol=0.0, atol=0.05)  # bf16 keeps 8 bits of mantissa


def test_a_cell_from_outside_trains_through_the_config(tmp_path: Path):
    overrides = [
        "model/memory=cell",
        f"model.memory.cell_class={LEAKY}",
        "model.memory.bidirectional=true",
        "model.memory.in_channels=5",
        "model.memory.hidden_size=8",
        f"paths.output_dir={tmp_path}",
        f"paths.data_dir={tmp_path}",
    ]
    cfg = compose_config("train", overrides)
    memory = hydra.utils.instantiate(cfg.model.memory)
    assert isinstance(memory, CellMemory) and isinstance(memory.rnn_r, LeakyCell)
    features, indices, image_size, map_size = make_inputs(seed=9)
    features, target = features.float(), torch.randn(2, 8, *map_size)
    optimizer = torch.optim.Adam(memory.parameters(), lr=0.05)
    losses = []
    for _ in range(15):
        loss = (memory(features, indices, image_size, map_size) - target).square().mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.8 * losses[0]


@pytest.mark.parametrize(
    ("cell_class", "message"),
    [
        ("torch.nn.NoSuchCell", "'torch.nn' has no attribute 'NoSuchCell'"),
        ("no_such_package.cells.Cell", "no module 'no_such_package' can be imported"),
        ("GRUCell", r"must be a class's import path 'module.Class'"),
        ("collections.OrderedDict", "must be a torch.nn.Module subclass"),
        ("torch.nn.Conv2d", r"must be built as cell_class\(input_size, hidden_size\).*kernel_size"),
        ("torch.nn.Linear", r"must be called as cell\(x, h\) -> h"),
        ("torch.nn.LSTMCell", "is the lstm memory"),
        (f"{__name__}.TwoStateCell", r"must return the new state h.*got a tuple"),
        (f"{__name__}.WideCell", r"must return the new state h.*got shape \(2, 9\)"),
    ],
)
def test_cells_it_cannot_run_are_named_with_the_reason(cell_class, message):
    with pytest.raises(ValueError, match=message):
        build_memory("cell", in_channels=5, hidden_size=8, cell_class=cell_class)


def test_the_readme_example_builds_a_cell_memory():
    readme = (REPO / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", readme, flags=re.S)
    (code,) = [block for block in blocks if 'build_memory("cell"' in block]
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)
    memory = scope["memory"]
    assert isinstance(memory, CellMemory) and isinstance(memory.rnn_r, scope["LeakyCell"])
    features, indices, image_size, map_size = make_inputs(channels=64, seed=10)
    assert memory(features.float(), indices, image_size, map_size).shape == (2, 256, *map_size)
