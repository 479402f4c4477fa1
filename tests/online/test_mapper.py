"""OnlineMapper: frame by frame equals the offline model, in memory that does not grow with the frames."""

from __future__ import annotations

import resource
from pathlib import Path

import pytest
import torch

from t4m.models.memory import scan as scan_module
from t4m.models.trans4map import Trans4Map, build_trans4map
from t4m.online import OnlineMapper
from t4m.online import mapper as mapper_module
from tests.models.test_trans4map import MAP, RESOLUTION, make_frames

STEPS = 5


def _model(memory: str, **kwargs: object) -> Trans4Map:
    torch.manual_seed(0)
    return build_trans4map("mit_b0", memory, map_size=MAP, resolution=RESOLUTION, **kwargs).eval()


def _run(mapper: OnlineMapper, frames: dict[str, torch.Tensor], steps: range, depth: bool = True) -> None:
    for t in steps:
        mapper.step(
            frames["rgb"][:, t],
            frames["depth"][:, t] if depth else None,
            frames["pose"][:, t],
            frames["intrinsics"],
        )


@pytest.mark.parametrize(
    ("memory", "kwargs"),
    [("gru", {}), ("bam", {}), ("bam", {"projector": "soft", "depth_head": "conv"}), ("bigru_gmlp_conv", {})],
)
def test_frame_by_frame_equals_the_offline_model(memory: str, kwargs: dict) -> None:
    """Causal memories exactly; bidirectional ones while the window covers every frame (soft projection and
    a depth head included). map() after every step decodes only what changed, to the same scores."""
    model = _model(memory, **kwargs)
    frames = make_frames(2, STEPS, seed=3)
    with torch.no_grad():
        offline = model(**frames)
    mapper = OnlineMapper(model, window=STEPS)
    mapper.reset(MAP, frames["world_shift"])
    for t in range(STEPS):
        _run(mapper, frames, range(t, t + 1), depth="depth_head" not in kwargs)
        partial = mapper.map()
    with torch.no_grad():
        torch.testing.assert_close(partial.logits, model.decoder(mapper.memory()), rtol=1e-5, atol=1e-5)
    online = mapper.map()
    torch.testing.assert_close(online.logits, offline.logits, rtol=1e-5, atol=1e-5)
    assert torch.equal(online.observed, offline.observed)
    assert torch.equal(online.labels, offline.logits.argmax(dim=1))
    assert mapper.steps == STEPS


def test_a_short_window_is_the_offline_backward_over_the_last_frames() -> None:
    """With a window of w frames BAM's backward direction reads only the last w; its forward one all."""
    model = _model("bam")
    frames = make_frames(1, STEPS, seed=5)
    mapper = OnlineMapper(model, window=2)
    mapper.reset(MAP, frames["world_shift"][0])
    _run(mapper, frames, range(STEPS))
    with torch.no_grad():
        whole = model(**frames).logits
    assert not torch.allclose(mapper.map().logits, whole, atol=1e-4)
    # the same memory with the backward GRU's weights zeroed reads no frames backwards: equal to offline
    with torch.no_grad():
        for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
            getattr(model.memory.rnn_r, name).zero_()
        mapper.reset(MAP, frames["world_shift"][0])
        _run(mapper, frames, range(STEPS))
        torch.testing.assert_close(mapper.map().logits, model(**frames).logits, rtol=1e-5, atol=1e-5)


def moving_frames(steps: int) -> tuple[dict[str, torch.Tensor], tuple[int, int], torch.Tensor]:
    """make_frames' camera carried 2.5 m sideways a frame, the (40, 200) map (x in [-2.5, 7.5] m) and its
    world shift: some cells of each frame lie beyond the next frame's box and the decoder's reach."""
    frames = make_frames(1, steps, seed=6)
    frames["pose"][0, :, 0, 3] += 2.5 * torch.arange(steps, dtype=torch.float32)  # world x of the camera
    return frames, (40, 200), torch.tensor([-2.5, 0.0, -2.0])


def test_a_frame_leaving_the_window_is_decoded_again(monkeypatch: pytest.MonkeyPatch) -> None:
    """BAM with a two-frame window on a camera moving sideways: each map() runs the backward direction
    again only on the cells of the frames entering and leaving the window, and decodes them again, to the
    scores of a fresh mapper's whole map (random weights: those cells' scores move by about 1e-4)."""
    frames, size, shift = moving_frames(4)
    torch.manual_seed(0)
    model = build_trans4map("mit_b0", "bam", map_size=size, resolution=RESOLUTION).eval()
    scanned_rows = []

    def recording_scan(directions, observed, num_rows, *args, **kwargs):
        if any(d.reverse for d in directions):
            scanned_rows.append(num_rows)
        return scan_module.scan(directions, observed, num_rows, *args, **kwargs)

    monkeypatch.setattr(mapper_module, "scan", recording_scan)
    mapper = OnlineMapper(model, window=2)
    mapper.reset(size, shift)
    for t in range(4):
        _run(mapper, frames, range(t, t + 1))
        fresh = OnlineMapper(model, window=2)  # its backward states over every cell, its whole map decoded
        fresh.load_state_dict(mapper.state_dict())
        torch.testing.assert_close(mapper.map().logits, fresh.map().logits, rtol=1e-5, atol=1e-5)
    incremental = scanned_rows[0::2]  # the mapper's scans, between the fresh ones' whole-map scans
    assert incremental[0] == size[0] * size[1] and scanned_rows[1::2] == [size[0] * size[1]] * 4
    assert 0 < max(incremental[1:]) < size[0] * size[1] / 2, incremental


def test_held_memory_does_not_grow_with_the_frames() -> None:
    """100 steps of a tiny BAM model: the held tensors stop growing once the window is full, and so does
    the process's peak memory."""
    model = _model("bam")
    frames = make_frames(1, 4, seed=1)
    mapper = OnlineMapper(model, window=3)
    mapper.reset(MAP, frames["world_shift"])
    held = []
    for k in range(100):
        _run(mapper, frames, range(k % 4, k % 4 + 1))
        held.append(mapper.held_bytes())
        if k == 20:
            peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    assert max(held[3:]) <= held[3] * 1.05  # the entries' sizes vary a little with what a frame sees
    grown_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - peak
    assert grown_kib < 20 * 1024, f"peak memory grew {grown_kib} KiB over 80 steps"
    assert mapper.map().logits.shape == (1, 13, *MAP)


def test_a_grown_map_keeps_its_cells() -> None:
    """Growing the map mid-tour (GRU): the old cells keep their memory, and the tour's end matches a mapper
    that had the large map from the start, on the cells of the small map."""
    model = _model("gru")
    frames = make_frames(1, STEPS, seed=2)
    big, offset = (30, 26), (6, 4)
    shift_big = frames["world_shift"] - torch.tensor([offset[1] * RESOLUTION, 0.0, offset[0] * RESOLUTION])
    grown = OnlineMapper(model)
    grown.reset(MAP, frames["world_shift"])
    _run(grown, frames, range(2))
    before = grown.memory()
    seen = grown.map().observed
    grown.grow(big, offset)
    window = (
        slice(None),
        slice(None),
        slice(offset[0], offset[0] + MAP[0]),
        slice(offset[1], offset[1] + MAP[1]),
    )
    torch.testing.assert_close(grown.memory()[window], before, rtol=0, atol=0)
    assert torch.equal(grown.map().observed[window[0], window[2], window[3]], seen)
    torch.testing.assert_close(grown.world_shift, shift_big)
    _run(grown, frames, range(2, STEPS))
    large = OnlineMapper(model)
    large.reset(big, shift_big)
    _run(large, frames, range(STEPS))
    torch.testing.assert_close(grown.memory()[window], large.memory()[window], rtol=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match="must fit inside"):
        grown.grow(MAP)


def test_the_first_map_decodes_only_around_the_seen_cells() -> None:
    """On a large map a frame sees little of, the first map() decodes the box of the seen cells (with the
    decoder's reach) and takes the rest from a small blank map: the scores of a whole-map decode, edges
    included. After the map grows (the kept frame then sees cells beyond the old map), likewise."""
    frames, size, shift = moving_frames(1)
    torch.manual_seed(0)
    model = build_trans4map("mit_b0", "bam", map_size=size, resolution=RESOLUTION).eval()
    decoded: list[tuple[int, int]] = []
    model.decoder.register_forward_hook(
        lambda module, inputs, output: decoded.append(tuple(output.shape[-2:]))
    )
    mapper = OnlineMapper(model, window=2)
    mapper.reset(size, shift)
    _run(mapper, frames, range(1))
    for grown in (None, (60, 230)):
        if grown is not None:
            mapper.grow(grown, (10, 20))
        decoded.clear()
        logits = mapper.map().logits
        (blank, seen), height, width = decoded, *mapper.map_size
        assert max(blank) < 20 and seen[0] < height and seen[1] < 0.6 * width, decoded
        with torch.no_grad():
            torch.testing.assert_close(logits, model.decoder(mapper.memory()), rtol=1e-5, atol=1e-5)


def test_save_and_load_go_on_where_the_mapper_was(tmp_path: Path) -> None:
    model = _model("bam")
    frames = make_frames(1, STEPS, seed=4)
    whole = OnlineMapper(model, window=STEPS)
    whole.reset(MAP, frames["world_shift"])
    _run(whole, frames, range(STEPS))
    first = OnlineMapper(model, window=STEPS)
    first.reset(MAP, frames["world_shift"])
    _run(first, frames, range(3))
    first.save(tmp_path / "mapper.pt")
    second = OnlineMapper(model, window=STEPS)
    second.load(tmp_path / "mapper.pt")
    _run(second, frames, range(3, STEPS))
    torch.testing.assert_close(second.map().logits, whole.map().logits, rtol=0, atol=0)
    assert second.steps == STEPS
    (tmp_path / "broken.pt").write_bytes(b"not a state")
    with pytest.raises(ValueError, match="not a readable OnlineMapper state"):
        second.load(tmp_path / "broken.pt")
    with pytest.raises(FileNotFoundError, match="no OnlineMapper state"):
        second.load(tmp_path / "missing.pt")
    other = OnlineMapper(build_trans4map("mit_b0", "gru", map_size=MAP, hidden_size=32))
    with pytest.raises(ValueError, match="load it into a mapper of the model that wrote it"):
        other.load(tmp_path / "mapper.pt")


def test_bad_input_says_what_is_wrong() -> None:
    model = _model("gru")
    frames = make_frames(2, 1)
    mapper = OnlineMapper(model)
    with pytest.raises(RuntimeError, match=r"call OnlineMapper\.reset"):
        mapper.map()
    mapper.reset(MAP, frames["world_shift"])
    with pytest.raises(ValueError, match="rgb has 1 agents"):
        mapper.step(frames["rgb"][0, 0], frames["depth"][0, 0], frames["pose"][0, 0], frames["intrinsics"])
    with pytest.raises(ValueError, match="depth must have shape"):
        mapper.step(
            frames["rgb"][:, 0], frames["depth"][:, 0, :4], frames["pose"][:, 0], frames["intrinsics"]
        )
    with pytest.raises(ValueError, match="window must be"):
        OnlineMapper(model, window=0)
    with pytest.raises(TypeError, match="wraps a t4m Trans4Map"):
        OnlineMapper(torch.nn.Linear(2, 2))
    with pytest.raises(ValueError, match="precision must be"):
        OnlineMapper(model, precision="fp16")


def test_a_partial_decode_covers_the_decoder_s_reach() -> None:
    """One frame seen after a full decode: only its box (and the decoder's reach) is decoded again, and the
    scores equal a whole-map decode (a crop missing the reach would differ at its edges)."""
    model = _model("gru")
    frames = make_frames(1, 2, seed=8)
    mapper = OnlineMapper(model)
    mapper.reset((40, 40), frames["world_shift"] - torch.tensor([0.5, 0.0, 0.5]))
    assert mapper._reach == model.decoder.receptive_radius == 6
    _run(mapper, frames, range(1))
    mapper.map()
    _run(mapper, frames, range(1, 2))
    with torch.no_grad():
        torch.testing.assert_close(mapper.map().logits, model.decoder(mapper.memory()), rtol=1e-5, atol=1e-5)


def test_bf16_maps_as_float32_does_within_bf16_precision(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where bf16 is native the mapper runs under autocast: scores close to float32's, map states float32
    (native is pretended here: where the CPU emulates bf16, MiT's depthwise convolutions take minutes, so a
    ResNet encodes)."""
    for module in (mapper_module, scan_module):
        monkeypatch.setattr(module, "bf16_supported", lambda device: True)
    torch.manual_seed(0)
    model = build_trans4map("resnet10t", "bam", map_size=MAP, resolution=RESOLUTION).eval()
    frames = make_frames(1, STEPS, seed=7)
    maps, states = {}, {}
    for precision in ("fp32", "bf16"):
        mapper = OnlineMapper(model, window=STEPS, precision=precision)
        mapper.reset(MAP, frames["world_shift"][0])
        _run(mapper, frames, range(STEPS))
        maps[precision], state = mapper.map(), mapper.state_dict()
        states[precision] = [s for group in state["states"] for s in group]
    assert all(s.dtype == torch.float32 for s in states["bf16"])
    pairs = ((maps["bf16"].logits, maps["fp32"].logits), (states["bf16"][0], states["fp32"][0]))
    for low, reference in pairs:
        assert low.dtype == torch.float32
        assert not torch.equal(low, reference)  # bf16 products did run
        assert float((low - reference).norm() / reference.norm()) < 2e-2
    assert torch.equal(maps["bf16"].observed, maps["fp32"].observed)


def test_bf16_without_native_support_maps_in_float32_and_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(mapper_module, "bf16_supported", lambda device: False)
    with pytest.warns(UserWarning, match="no native bf16 matrix products"):
        mapper = OnlineMapper(_model("gru"), precision="bf16")
    assert mapper.precision == "fp32"
