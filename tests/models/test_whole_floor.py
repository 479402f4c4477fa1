"""Whole-tour streaming inference equals the all-in-memory path (memory level and full Trans4Map)."""

from __future__ import annotations

import pytest
import torch

from t4m.geometry import MapProjector, project_to_map
from t4m.models.memory import build_memory, list_memories
from t4m.models.memory.stream import MemoryChunk, stream_memory
from t4m.models.trans4map import Trans4Map, build_trans4map
from tests.models.test_memory_reference import make_inputs, randomised
from tests.models.test_trans4map import make_frames


class CountingChunks:
    """A lazy chunk sequence that records which chunks were read, in order."""

    def __init__(self, chunks):
        self.chunks = chunks
        self.reads: list[int] = []

    def __len__(self) -> int:
        return len(self.chunks)

    def __getitem__(self, k):
        self.reads.append(k)
        return self.chunks[k]


def split(tensor: torch.Tensor, sizes: list[int]) -> list[torch.Tensor]:
    return list(tensor.split(sizes, dim=1))


@pytest.mark.parametrize("name", list_memories())
def test_stream_memory_equals_all_in_memory(name):
    memory = randomised(name, seed=2).eval()
    features, indices, image, map_size = make_inputs(steps=7, map_size=(4, 9), seed=9)
    sizes = [3, 1, 3]
    chunks = CountingChunks(
        [
            MemoryChunk.from_indices(f, i, image, map_size)
            for f, i in zip(split(features, sizes), split(indices, sizes), strict=True)
        ]
    )
    with torch.no_grad():
        expected = memory(features, indices, image, map_size)
    got = stream_memory(memory, chunks, map_size)
    torch.testing.assert_close(got.memory, expected, rtol=1e-10, atol=1e-12)
    assert torch.equal(got.observed, (indices >= 0).any(dim=1).view(2, *map_size))
    backward = any(d.reverse for d in memory.directions())
    assert chunks.reads == ([0, 1, 2, 2, 1, 0] if backward else [0, 1, 2])


def test_stream_memory_rejects_empty_tours_and_wrong_maps():
    memory = build_memory("bam", in_channels=5, hidden_size=6)
    with pytest.raises(ValueError, match="at least one chunk"):
        stream_memory(memory, [], (4, 9))
    features, indices, image, _ = make_inputs(steps=2, map_size=(4, 9))
    with pytest.raises(ValueError, match="map_size"):
        MemoryChunk.from_indices(features.float(), indices, image, (5, 9))
    chunk = MemoryChunk.from_indices(features.float(), indices, image, (4, 9))
    with pytest.raises(ValueError, match=r"a map of \(4, 9\) cells, not the tour's \(5, 9\)"):
        stream_memory(memory, [chunk], (5, 9))


@pytest.mark.parametrize(("memory", "modality"), [("gru", "rgb"), ("bam", "rgb"), ("bam", "rgbd")])
def test_infer_tour_equals_forward(memory, modality):
    torch.manual_seed(0)
    map_size = (30, 18)  # not the projector's training crop size: any map works
    model = build_trans4map("mit_b0", memory, map_size=(20, 20), resolution=0.05, modality=modality).eval()
    frames = make_frames(1, 5, seed=3)
    sizes = [2, 2, 1]
    chunks = [
        {"rgb": rgb, "depth": depth, "pose": pose}
        for rgb, depth, pose in zip(
            split(frames["rgb"], sizes),
            split(frames["depth"], sizes),
            split(frames["pose"], sizes),
            strict=True,
        )
    ]
    got = model.infer_tour(chunks, map_size, frames["intrinsics"], frames["world_shift"])
    projection = project_to_map(
        frames["depth"], frames["intrinsics"], frames["pose"], frames["world_shift"], map_size, 0.05
    )
    same_weights = Trans4Map(model.encoder, model.memory, model.decoder, MapProjector(map_size, 0.05)).eval()
    with torch.no_grad():
        expected = same_weights(**frames, indices=projection.indices)
    assert got.logits.shape == (1, 13, *map_size)
    torch.testing.assert_close(got.logits, expected.logits, rtol=1e-4, atol=1e-5)
    assert torch.equal(got.observed, projection.observed) and got.observed.any()
    # precomputed winners stream the same way
    with_indices = [
        {"rgb": rgb, "indices": idx, "depth": depth}  # depth: only RGB-D encoders read it
        for rgb, idx, depth in zip(
            split(frames["rgb"], sizes),
            split(projection.indices, sizes),
            split(frames["depth"], sizes),
            strict=True,
        )
    ]
    again = model.infer_tour(with_indices, map_size)
    torch.testing.assert_close(again.logits, got.logits, rtol=0, atol=0)


def test_infer_tour_explains_missing_inputs():
    model = build_trans4map("mit_b0", "gru", map_size=(20, 20), resolution=0.05).eval()
    frames = make_frames(1, 2)
    with pytest.raises(ValueError, match="intrinsics and world_shift"):
        model.infer_tour([{"rgb": frames["rgb"], "depth": frames["depth"], "pose": frames["pose"]}], (20, 20))
    with pytest.raises(ValueError, match="needs 'indices' or 'depth' and 'pose'"):
        model.infer_tour([{"rgb": frames["rgb"]}], (20, 20))
    with pytest.raises(ValueError, match="at least one chunk"):
        model.infer_tour([], (20, 20))
    rgbd = build_trans4map("mit_b0", "gru", map_size=(20, 20), resolution=0.05, modality="rgbd").eval()
    indices = torch.full((1, 2, 400), -1, dtype=torch.long)
    with pytest.raises(ValueError, match=r"no 'depth'.*RGB-D"):
        rgbd.infer_tour([{"rgb": frames["rgb"], "indices": indices}], (20, 20))
