"""Tests of t4m.models.memory: registry, feature sampling and the GRU / BAM recurrences against oracles."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch import nn
from torch.utils._python_dispatch import TorchDispatchMode

from t4m.compat.maxh import pixels_to_published_indices
from t4m.models.decoder import MapDecoder
from t4m.models.memory import MEMORIES, build_memory, list_memories, register_memory
from t4m.models.memory import scan as scan_module
from t4m.models.memory.bam import BidirectionalMemory
from t4m.models.memory.base import AUTO_SAVED_GATES_FRACTION, saved_gates_bytes
from t4m.models.memory.gru import GRUMemory
from t4m.models.memory.published import published_memory
from t4m.models.memory.sampling import gather_observed, pixel_to_grid, sample_pixels
from t4m.models.memory.scan import default_segment_steps, scan
from t4m.models.memory.workspace import MIN_ROW_STEP, padded_rows


def random_indices(
    batch: int, steps: int, map_size: tuple[int, int], image_size: tuple[int, int], p: float, seed: int
) -> torch.Tensor:
    """(B, T, Hm * Wm) random winning pixels (observed with probability p, else -1), edge pixels included."""
    gen = torch.Generator().manual_seed(seed)
    cells = map_size[0] * map_size[1]
    pixels = torch.randint(0, image_size[0] * image_size[1], (batch, steps, cells), generator=gen)
    pixels[..., 0] = image_size[0] * image_size[1] - 1  # bottom-right pixel
    pixels[..., 1] = image_size[1] - 1  # top-right pixel
    pixels[..., 2] = 0
    observed = torch.rand(batch, steps, cells, generator=gen) < p
    observed[..., :3] = True
    return torch.where(observed, pixels, torch.full_like(pixels, -1))


def upsampled_read(features: torch.Tensor, indices: torch.Tensor, image_size: tuple[int, int]):
    """Oracle: upsample (B, T, C, h, w) to image size (align_corners=True), read at indices -> (B, T, M, C).

    Unobserved entries (-1) read pixel 0; callers mask them.
    """
    batch, steps, channels = features.shape[:3]
    full = F.interpolate(features.flatten(0, 1), size=image_size, mode="bilinear", align_corners=True)
    full = full.view(batch, steps, channels, -1).transpose(2, 3)  # (B, T, H*W, C)
    index = indices.clamp(min=0).unsqueeze(-1).expand(-1, -1, -1, channels)
    return torch.gather(full, 2, index)


def oracle_gru(cell: nn.GRUCell, reads: torch.Tensor, mask: torch.Tensor, order: list[int]) -> torch.Tensor:
    """Oracle recurrence: per step, a GRU over all cells, kept only where observed. Returns (B, M, hidden)."""
    batch, _, cells, channels = reads.shape
    state = reads.new_zeros(batch * cells, cell.hidden_size)
    for t in order:
        updated = cell(reads[:, t].reshape(-1, channels), state)
        state = torch.where(mask[:, t].reshape(-1, 1), updated, state)
    return state.view(batch, cells, -1)


def to_bchw(state: torch.Tensor, map_size: tuple[int, int]) -> torch.Tensor:
    return state.transpose(1, 2).reshape(state.shape[0], -1, *map_size)


def make_inputs(batch=2, steps=3, channels=5, feat=(9, 13), image=(34, 50), map_size=(6, 7), p=0.4, seed=0):
    gen = torch.Generator().manual_seed(seed)
    features = torch.randn(batch, steps, channels, *feat, generator=gen, dtype=torch.float64)
    indices = random_indices(batch, steps, map_size, image, p, seed + 1)
    indices[0, 1] = -1  # a frame that sees nothing
    return features, indices, image, map_size


# ----------------------------------------------------------------------------------------------- registry


def double_scan(name: str, seed: int, steps: int = 3):
    """A float64 memory with large random weights on :func:`make_inputs`: the memory, the gradients' leaves
    (features first, then the parameters) and ``run(zero_start=False, **scan_kwargs)``, the map states'
    (B, C, h, w) output of a scan (``zero_start``: explicit zero initial states instead of ``None``)."""
    features, indices, image_size, map_size = make_inputs(steps=steps, seed=seed)
    memory = build_memory(name, in_channels=5, hidden_size=8).double()
    for param in memory.parameters():
        nn.init.normal_(param, std=0.5)
    features.requires_grad_(True)
    rows = indices.shape[0] * indices.shape[2]

    def run(zero_start: bool = False, **scan_kwargs) -> torch.Tensor:
        observed = gather_observed(features, indices, image_size)
        directions = memory.directions()
        start = scan_module.zero_states(directions, rows, features) if zero_start else None
        states = scan(directions, observed, rows, start, **scan_kwargs)
        return memory.finish(directions, states, indices.shape[0], map_size)

    return memory, [features, *memory.parameters()], run


def test_registry_lists_gru_and_bam():
    assert {"gru", "bam"} <= set(list_memories())
    assert MEMORIES["gru"] is GRUMemory
    assert MEMORIES["bam"] is BidirectionalMemory
    assert isinstance(build_memory("bam", in_channels=8, hidden_size=16), BidirectionalMemory)


def test_unknown_memory_lists_valid_names():
    with pytest.raises(ValueError, match="nope") as info:
        build_memory("nope")
    assert "bam" in str(info.value) and "gru" in str(info.value)


def test_duplicate_registration_raises():
    with pytest.raises(ValueError, match="already registered"):
        register_memory("gru")(GRUMemory)


# ----------------------------------------------------------------------------------------------- sampling


def test_pixel_to_grid_corners():
    grid = pixel_to_grid(torch.tensor([0, 4, 15, 19]), (4, 5))
    expected = torch.tensor([[-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0], [1.0, 1.0]])
    torch.testing.assert_close(grid, expected)


@pytest.mark.parametrize(("feat", "image"), [((9, 13), (34, 50)), ((8, 12), (32, 48)), ((1, 5), (3, 17))])
def test_gather_observed_matches_upsampling_oracle(feat, image):
    features, indices, image_size, _ = make_inputs(feat=feat, image=image)
    observed = gather_observed(features, indices, image_size)
    reads = upsampled_read(features, indices, image_size)  # (B, T, M, C)
    t, b, cell = torch.nonzero(indices.transpose(0, 1) >= 0, as_tuple=True)
    expected = reads[b, t, cell]
    rel = (observed.values - expected).norm() / expected.norm()
    assert rel < 1e-6
    assert observed.counts == (indices >= 0).sum(dim=(0, 2)).tolist()
    torch.testing.assert_close(observed.cells, b * indices.shape[2] + cell)


def test_sample_pixels_matches_grid_sample():
    gen = torch.Generator().manual_seed(3)
    features = torch.randn(4, 6, 7, 11, generator=gen, dtype=torch.float64)
    frames = torch.randint(0, 4, (50,), generator=gen)
    pixels = torch.randint(0, 30 * 41, (50,), generator=gen)
    got = sample_pixels(features, frames, pixels, (30, 41))
    grid = pixel_to_grid(pixels, (30, 41), torch.float64).view(50, 1, 1, 2)
    expected = F.grid_sample(features[frames], grid, mode="bilinear", align_corners=True).view(50, 6)
    torch.testing.assert_close(got, expected, rtol=1e-10, atol=1e-12)


def test_sampling_gradients_match_oracle():
    features, indices, image_size, _ = make_inputs(batch=1, steps=2, feat=(5, 6), image=(17, 21))
    features.requires_grad_(True)
    weights = torch.randn(int((indices >= 0).sum()), features.shape[2], dtype=torch.float64)
    (gather_observed(features, indices, image_size).values * weights).sum().backward()
    got = features.grad.clone()
    features.grad = None
    t, b, cell = torch.nonzero(indices.transpose(0, 1) >= 0, as_tuple=True)
    (upsampled_read(features, indices, image_size)[b, t, cell] * weights).sum().backward()
    torch.testing.assert_close(got, features.grad)


def test_gather_observed_rejects_bad_inputs():
    features, indices, image_size, _ = make_inputs()
    with pytest.raises(ValueError, match="flat pixel indices"):
        gather_observed(features, indices.clamp(max=0) + 34 * 50, image_size)
    with pytest.raises(ValueError, match="must match features"):
        gather_observed(features, indices[:, :2], image_size)
    with pytest.raises(TypeError, match="int64"):
        gather_observed(features, indices.double(), image_size)
    with pytest.raises(ValueError, match=r"\(B, T, C, h, w\)"):
        gather_observed(features[0], indices, image_size)


# ----------------------------------------------------------------------------------------------- memories


@pytest.mark.parametrize("name", ["gru", "bam"])
def test_gru_cell_initialisation(name):
    memory = build_memory(name, in_channels=64, hidden_size=256)
    cells = [memory.rnn] + ([memory.rnn_r] if name == "bam" else [])
    for cell in cells:
        for param in (cell.weight_ih, cell.weight_hh, cell.bias_ih):
            assert param.abs().max() <= 0.01 and param.abs().max() > 0.009
        assert torch.count_nonzero(cell.bias_hh) == 0
    assert memory.out_channels == 256


def test_gru_memory_matches_oracle():
    features, indices, image_size, map_size = make_inputs()
    memory = GRUMemory(in_channels=5, hidden_size=8).double()
    for param in memory.parameters():  # larger weights than the init, so that the test is sensitive
        nn.init.normal_(param)
    got = memory(features, indices, image_size, map_size)
    reads = upsampled_read(features, indices, image_size)
    expected = to_bchw(oracle_gru(memory.rnn, reads, indices >= 0, [0, 1, 2]), map_size)
    assert got.shape == (2, 8, *map_size)
    torch.testing.assert_close(got, expected, rtol=1e-10, atol=1e-12)
    never = ~(indices >= 0).any(dim=1).view(2, *map_size)
    assert never.any() and torch.all(got.permute(0, 2, 3, 1)[never] == 0)


def test_bam_matches_oracle():
    features, indices, image_size, map_size = make_inputs(seed=5)
    memory = BidirectionalMemory(in_channels=5, hidden_size=8, out_channels=6).double()
    for param in memory.parameters():
        nn.init.normal_(param)
    got = memory(features, indices, image_size, map_size)
    reads = upsampled_read(features, indices, image_size)
    mask = indices >= 0
    forward = oracle_gru(memory.rnn, reads, mask, [0, 1, 2])
    backward = oracle_gru(memory.rnn_r, reads, mask, [2, 1, 0])
    both = to_bchw(torch.cat((forward, backward), dim=2), map_size)
    expected = F.conv2d(both, memory.fuse.weight, memory.fuse.bias)
    assert got.shape == (2, 6, *map_size)
    torch.testing.assert_close(got, expected, rtol=1e-10, atol=1e-12)


def test_bam_backward_direction_is_independent():
    features, indices, image_size, map_size = make_inputs(seed=7)
    memory = BidirectionalMemory(in_channels=5, hidden_size=8).double()
    assert memory.rnn.weight_ih.data_ptr() != memory.rnn_r.weight_ih.data_ptr()
    assert not torch.equal(memory.rnn.weight_ih, memory.rnn_r.weight_ih)
    out = memory(features, indices, image_size, map_size)
    out.square().sum().backward()
    assert memory.rnn_r.weight_ih.grad.abs().sum() > 0
    assert not torch.allclose(memory.rnn_r.weight_ih.grad, memory.rnn.weight_ih.grad)
    with torch.no_grad():
        memory.rnn_r.weight_ih.add_(0.05)
    assert not torch.allclose(memory(features, indices, image_size, map_size), out)


def test_bam_time_reversal_with_swapped_weights_mirrors_result():
    features, indices, image_size, map_size = make_inputs(seed=11)
    memory = BidirectionalMemory(in_channels=5, hidden_size=8, out_channels=4).double()
    for param in memory.parameters():
        nn.init.normal_(param)
    mirrored = BidirectionalMemory(in_channels=5, hidden_size=8, out_channels=4).double()
    with torch.no_grad():
        mirrored.rnn.load_state_dict(memory.rnn_r.state_dict())
        mirrored.rnn_r.load_state_dict(memory.rnn.state_dict())
        weight = memory.fuse.weight
        mirrored.fuse.weight.copy_(torch.cat((weight[:, 8:], weight[:, :8]), dim=1))
        mirrored.fuse.bias.copy_(memory.fuse.bias)
    expected = memory(features, indices, image_size, map_size)
    got = mirrored(features.flip(1), indices.flip(1), image_size, map_size)
    torch.testing.assert_close(got, expected, rtol=1e-10, atol=1e-12)
    # without swapping, reversing time changes the result: the two directions differ
    assert not torch.allclose(memory(features.flip(1), indices.flip(1), image_size, map_size), expected)


@pytest.mark.parametrize("name", ["gru", "bam"])
def test_memory_gradcheck(name):
    features, indices, image_size, map_size = make_inputs(
        batch=2, steps=2, channels=2, feat=(3, 4), image=(9, 13), map_size=(2, 3), p=0.6, seed=13
    )
    memory = build_memory(name, in_channels=2, hidden_size=3).double()
    for param in memory.parameters():
        nn.init.normal_(param)
    features.requires_grad_(True)
    assert torch.autograd.gradcheck(
        lambda f: memory(f, indices, image_size, map_size), (features,), fast_mode=True
    )


@pytest.mark.parametrize("name", ["gru", "bam"])
def test_memory_rejects_wrong_map_size(name):
    features, indices, image_size, _ = make_inputs()
    memory = build_memory(name, in_channels=5, hidden_size=8).double()
    with pytest.raises(ValueError, match="map_size"):
        memory(features, indices, image_size, (5, 5))


def test_default_segment_steps_balance_boundaries_and_rows():
    assert default_segment_steps([100] * 16, num_rows=100) == 4  # every cell observed: sqrt(T)
    assert default_segment_steps([25] * 20, num_rows=100) == 9  # a quarter observed: sqrt(4 T)
    assert default_segment_steps([1] * 5, num_rows=10_000) == 5  # at most T
    assert default_segment_steps([0, 0], num_rows=10) == 2  # empty frames


@pytest.mark.parametrize("name", ["bam", "lstm", "gru_2cells", "bigru_gmlp_conv"])
def test_mixed_precision_keeps_full_precision_states(name):
    torch.manual_seed(0)
    memory = build_memory(name, in_channels=5, hidden_size=8)
    features = torch.randn(2, 4, 5, 7, 9)
    indices = torch.randint(-1, 26 * 34, (2, 4, 30))
    reference = memory(features, indices, (26, 34), (5, 6))
    low = features.to(torch.bfloat16).requires_grad_()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = memory(low, indices, (26, 34), (5, 6))
    out.float().square().sum().backward()
    torch.testing.assert_close(out.float(), reference, rtol=0.05, atol=0.02)
    assert low.grad is not None and torch.isfinite(low.grad).all()


@pytest.mark.parametrize("name", ["bam", "gru_2cells", "lstm", "replace"])
def test_low_precision_products_follow_full_precision(name):
    # float32 products on float64 states take the mixed-precision code path with almost no rounding
    _, params, run = double_scan(name, seed=17)
    reference, low = run(products=None), run(products=torch.float32)
    weights = torch.randn_like(reference)
    expected = torch.autograd.grad((reference * weights).sum(), params)
    got = torch.autograd.grad((low * weights).sum(), params)
    assert low.dtype == torch.float64
    assert ((low - reference).norm() / reference.norm()) < 1e-5
    for g, e in zip(got, expected, strict=True):
        assert ((g - e).norm() / e.norm()) < 1e-5


@pytest.mark.parametrize("products", [None, torch.float32])
@pytest.mark.parametrize("name", ["bam", "gru_2cells", "lstm", "replace"])
def test_rows_of_the_zero_initial_state_skip_hidden_products(name, products):
    # initial=None lets the kernels skip the hidden-side products of first observations; given zero states
    # they run on every row: same states and gradients (float32 products: the bf16 code path's GEMM split)
    _, params, run = double_scan(name, seed=23, steps=4)
    skipping, reference = run(products=products), run(zero_start=True, products=products)
    weights = torch.randn_like(reference)
    got = torch.autograd.grad((skipping * weights).sum(), params)
    expected = torch.autograd.grad((reference * weights).sum(), params)
    tolerance = 1e-12 if products is None else 1e-6  # float32 products: the split GEMMs round differently
    assert ((skipping - reference).norm() / reference.norm()) < tolerance
    for g, e in zip(got, expected, strict=True):
        assert ((g - e).norm() / e.norm()) < tolerance


@pytest.mark.parametrize("products", [None, torch.float32])
@pytest.mark.parametrize("name", ["bam", "gru_2cells", "lstm", "replace"])
def test_saved_gates_give_the_recomputed_gradients_bit_for_bit(name, products, monkeypatch):
    # budgets for no step, every step and one step and a half; a retained graph's second backward, the first
    # having used the saved gates up, recomputes them (float32 products: the bf16 code path, whose backward
    # rebuilds its operand)
    memory, params, run = double_scan(name, seed=29, steps=4)
    counts, step_bytes = [], []
    saved_steps = scan_module._Plan.saved_steps

    def counted(plan, order, kernels, ws):
        step_bytes.append(ws.rows * kernels[-1].saved_columns() * params[0].element_size())
        counts.append(saved_steps(plan, order, kernels, ws))
        return counts[-1]

    monkeypatch.setattr(scan_module._Plan, "saved_steps", counted)
    reference = run(products=products, saved_gates_bytes=0)
    weights = torch.randn_like(reference)
    expected = torch.autograd.grad((reference * weights).sum(), params)
    for budget in (10**9, None):
        budget = int(1.5 * step_bytes[-1]) if budget is None else budget
        out = run(products=products, saved_gates_bytes=budget)
        assert torch.equal(out, reference)
        loss = (out * weights).sum()
        for _ in range(2):
            got = torch.autograd.grad(loss, params, retain_graph=True)
            assert all(torch.equal(g, e) for g, e in zip(got, expected, strict=True))
    steps = 4 * len(memory.directions())  # every frame is seen by one of the batch's episodes
    assert counts == ([0, 0, 0] if name == "replace" else [0, steps, 1])  # replace recomputes nothing


@pytest.mark.parametrize("name", ["bam", "gru_2cells", "bigru_gmlp_conv"])
def test_memories_take_a_saved_gates_budget(name):
    features, indices, image_size, map_size = make_inputs(seed=31)
    features.requires_grad_(True)
    results = []
    for mib in (0.0, 1.0):
        torch.manual_seed(0)
        memory = build_memory(name, in_channels=5, hidden_size=8, saved_gates_mib=mib).double()
        out = memory(features, indices, image_size, map_size)
        results.append((out, *torch.autograd.grad(out.square().sum(), [features, *memory.parameters()])))
    assert all(torch.equal(a, b) for a, b in zip(*results, strict=True))
    with pytest.raises(ValueError, match="saved_gates_mib"):
        build_memory(name, in_channels=5, hidden_size=8, saved_gates_mib=-1)


def test_auto_saved_gates_take_a_share_of_free_cuda_memory_and_none_on_the_cpu(monkeypatch):
    assert build_memory("bam", in_channels=5, hidden_size=8).saved_gates_mib == "auto"
    assert saved_gates_bytes("auto", torch.device("cpu")) == 0
    assert (
        saved_gates_bytes(1.5, torch.device("cuda")) == saved_gates_bytes(1.5, torch.device("cpu")) == 3 << 19
    )
    monkeypatch.setattr(torch.cuda, "mem_get_info", lambda device: (6 << 30, 80 << 30))
    monkeypatch.setattr(torch.cuda, "memory_reserved", lambda device: 3 << 30)
    monkeypatch.setattr(torch.cuda, "memory_allocated", lambda device: 1 << 30)
    assert saved_gates_bytes("auto", torch.device("cuda")) == int(AUTO_SAVED_GATES_FRACTION * (8 << 30))
    with pytest.raises(ValueError, match="'auto' or MiB"):
        build_memory("bam", in_channels=5, hidden_size=8, saved_gates_mib="all")


def test_padded_rows_bound_the_count_of_distinct_gemm_shapes():
    padded = [padded_rows(rows) for rows in range(1, 20_001)]
    assert padded_rows(0) == 0
    assert all(rows <= p < rows + max(MIN_ROW_STEP, rows / 8) for rows, p in enumerate(padded, start=1))
    assert padded == sorted(padded) and all(padded_rows(p) == p for p in padded)
    for octave in range(7, 14):  # at most 8 padded counts per power of two
        assert len({p for p in padded if 2**octave <= p < 2 ** (octave + 1)}) <= 8


class _GemmShapes(TorchDispatchMode):
    """Records the operand shapes of every bf16 matrix product run inside it."""

    def __init__(self) -> None:
        super().__init__()
        self.dims: set[int] = set()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if func.__name__.split(".")[0] in ("mm", "addmm"):
            for arg in args:
                if isinstance(arg, torch.Tensor) and arg.dtype == torch.bfloat16:
                    self.dims.update(arg.shape)
        return func(*args, **(kwargs or {}))


@pytest.mark.parametrize("name", ["bam", "gru_2cells", "lstm", "replace"])
def test_bf16_products_run_on_padded_row_counts(name):
    # oneDNN caches a primitive per GEMM shape: the steps' row counts (a few hundred, each step its own) come
    # padded, so every dimension of a bf16 product is a padded count (the column counts here: 16, 32, 64)
    features, indices, image_size, map_size = make_inputs(steps=4, map_size=(20, 30), seed=29)
    features = features.float().requires_grad_(True)
    memory = build_memory(name, in_channels=5, hidden_size=16)
    shapes = _GemmShapes()
    with shapes:
        observed = gather_observed(features, indices, image_size)
        directions = memory.directions()
        states = scan(directions, observed, indices.shape[0] * indices.shape[2], products=torch.bfloat16)
        memory.finish(directions, states, indices.shape[0], map_size).sum().backward()
    assert any(d > 128 for d in shapes.dims), sorted(shapes.dims)  # the rows ran through bf16 products
    assert all(padded_rows(d) == d for d in shapes.dims), sorted(shapes.dims)
    assert torch.isfinite(features.grad).all()


@pytest.mark.parametrize("name", ["gru", "lstm"])
def test_bf16_products_do_the_float32_products_work(name):
    # a step's bf16 product runs one GEMM per piece of the gates over just the operand blocks feeding it
    # (a GRU's n gate: input side from x, hidden side from h), so it does the float32 products' work; with
    # C + 1 = H = 64 (no column padding) only the padded rows add some (under 12.5 % + 16 rows a segment;
    # the stacked GEMM with zero blocks, t4m's earlier bf16 product, did 1.4x the float32 work here)
    from torch.utils.flop_counter import FlopCounterMode, mm_flop

    def in_place(self_shape, a_shape, b_shape, *args, **kwargs) -> int:  # float32 products: addmm_
        return mm_flop(a_shape, b_shape)

    features, indices, image_size, _ = make_inputs(batch=1, steps=4, channels=63, map_size=(64, 64), seed=37)
    features = features.float().requires_grad_(True)
    memory = build_memory(name, in_channels=63, hidden_size=64)
    flops = {}
    for products in (torch.float32, torch.bfloat16):
        counter = FlopCounterMode(display=False, custom_mapping={torch.ops.aten.addmm_: in_place})
        with counter:
            observed = gather_observed(features, indices, image_size)
            directions = memory.directions()
            states = scan(directions, observed, indices.shape[2], products=products)
            sum(s.sum() for group in states for s in group).backward()
        flops[products] = counter.get_total_flops()
    assert flops[torch.float32] <= flops[torch.bfloat16] < 1.1 * flops[torch.float32]


def test_first_observations_come_last_in_each_direction():
    cells = (torch.tensor([4, 1, 2]), torch.tensor([2, 3, 4]), torch.tensor([0, 3]))
    forward, backward = scan_module._step_rows(
        [scan_module.Direction(_Rule(), reverse=False), scan_module.Direction(_Rule(), reverse=True)],
        cells,
        num_rows=5,
        zero_initial=True,
    )
    assert [(s.rows.tolist(), s.kept) for s in forward] == [([4, 1, 2], 0), ([2, 4, 3], 2), ([3, 0], 1)]
    assert [(s.rows.tolist(), s.kept) for s in backward] == [([4, 2, 1], 2), ([3, 2, 4], 1), ([0, 3], 0)]
    for steps in (forward, backward):
        for step, frame in zip(steps, cells, strict=True):
            if step.take is not None:
                assert torch.equal(frame[step.take], step.rows) and torch.equal(step.rows[step.back], frame)
    lstm = scan_module.Direction(_Rule(skips=False), reverse=False)
    (kept,) = scan_module._step_rows([lstm], cells, num_rows=5, zero_initial=True)
    assert [s.kept for s in kept] == [3, 3, 2] and all(s.take is None for s in kept)


class _Rule:
    """Just what the plan reads of a rule."""

    def __init__(self, skips: bool = True) -> None:
        self.skips_zero_states = skips


def test_bf16_memory_and_decoder_logits_match_float32():
    # the benchmark's inputs at a small size: 64-channel features at 1/4 of the image, a quarter of the
    # cells seen per frame, hidden 256, BAM + decoder with the published initialisation
    torch.manual_seed(0)
    memory, decoder = build_memory("bam", in_channels=64, hidden_size=256), MapDecoder(256)
    gen = torch.Generator().manual_seed(0)
    features = torch.randn(1, 4, 64, 30, 40, generator=gen)
    pixels = torch.randint(0, 120 * 160, (1, 4, 40 * 40), generator=gen)
    indices = torch.where(torch.rand(1, 4, 40 * 40, generator=gen) < 0.25, pixels, -1)
    inliers = torch.rand(1, 4, 120, 160, generator=gen) < 0.3
    inliers.view(1, 4, -1).scatter_(2, indices.clamp(min=0), True)
    proj_indices = pixels_to_published_indices(indices, ~inliers)
    params = list(memory.parameters())

    def run(bf16: bool, published: bool = False):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            if published:
                out = published_memory(memory, features, proj_indices, inliers, (40, 40))
            else:
                out = memory(features, indices, (120, 160), (40, 40))
            logits = decoder(out).float()
        return logits, torch.autograd.grad(logits.square().mean(), params)

    def rel_error(a, b):
        return float(((a - b).norm() / b.norm()).detach())

    (reference, expected), (low, got) = run(False), run(True)
    assert rel_error(low, reference) < 2e-2
    # the hand-written bf16 backward is about as accurate as autograd through the published cells under
    # autocast (both about 0.1 relative: the bf16 decoder backward dominates)
    _, autocast_grads = run(True, published=True)
    for g, a, e in zip(got, autocast_grads, expected, strict=True):
        assert rel_error(g, e) < 1.5 * rel_error(a, e)


def test_bf16_autocast_without_native_bf16_keeps_float32_products(monkeypatch):
    monkeypatch.setattr(scan_module, "bf16_supported", lambda device: False)
    features, indices, image_size, _ = make_inputs(seed=21)
    memory = build_memory("bam", in_channels=5, hidden_size=8)
    observed = gather_observed(features.float(), indices, image_size)
    rows = indices.shape[0] * indices.shape[2]
    expected = scan(memory.directions(), observed, rows)
    bf16 = torch.autocast("cpu", dtype=torch.bfloat16)
    with pytest.warns(UserWarning, match="without native bfloat16"), bf16:
        got = scan(memory.directions(), observed, rows)
    for a, b in zip(got, expected, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


@pytest.mark.parametrize("checkpoint", [False, True])
def test_a_plan_found_before_the_features_gives_the_same_memory(checkpoint):
    features, indices, image_size, map_size = make_inputs(seed=41)
    features.requires_grad_(True)
    torch.manual_seed(0)
    memory = build_memory("bam", in_channels=5, hidden_size=8, checkpoint=checkpoint).double()
    results = []
    for plan in (None, memory.observe(indices, image_size, map_size)):
        out = memory(features, indices, image_size, map_size, plan=plan)
        results.append((out, *torch.autograd.grad(out.square().sum(), [features, *memory.parameters()])))
    assert all(torch.equal(a, b) for a, b in zip(*results, strict=True))


@pytest.mark.parametrize("name", ["gru", "lstm", "cell"])
def test_scan_in_place_updates_the_given_states(name: str) -> None:
    """``in_place`` gives the copying scan's states and writes them into the initial tensors (kernel and
    autograd paths); it refuses to run with gradients on."""
    torch.manual_seed(0)
    memory = build_memory(name, in_channels=8, hidden_size=16)
    directions = memory.directions()
    indices = torch.randint(-1, 24, (1, 3, 30))
    observed = gather_observed(torch.randn(1, 3, 8, 4, 6), indices, (4, 6))
    initial = [tuple(torch.randn(30, 16) for _ in range(d.rule.num_states)) for d in directions]
    with torch.no_grad():
        copied = scan(directions, observed, 30, initial)
        kept = [tuple(s.clone() for s in group) for group in initial]
        updated = scan(directions, observed, 30, kept, in_place=True)
    for new, old, same in zip(updated, copied, kept, strict=True):
        for a, b, c in zip(new, old, same, strict=True):
            torch.testing.assert_close(a, b)
            assert a.data_ptr() == c.data_ptr()
    with pytest.raises(ValueError, match="in_place"):
        scan(directions, observed, 30, initial, in_place=True)
