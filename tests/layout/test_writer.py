"""The layout's atomic writers and the frame codec."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from t4m.files import atomic_path
from t4m.geometry import smnet_intrinsics
from t4m.layout import FramesWriter, file_intrinsics, read_frames, write_frames, write_json
from t4m.world import pose_from_yaw


def _frames(count: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(0)
    rgb = torch.randint(0, 256, (count, 6, 8, 3), generator=generator, dtype=torch.uint8)
    depth = 12.0 * torch.rand(count, 6, 8, generator=generator)
    positions = torch.rand(count, 3, generator=generator)
    pose = pose_from_yaw(positions, torch.linspace(-2.0, 2.0, count))
    return rgb, depth, pose


def test_atomic_path_renames_on_success_and_removes_on_error(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "file.json"
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("interrupted")
    assert not target.exists() and list(target.parent.iterdir()) == []
    write_json(target, {"a": 1})
    assert target.read_text() == '{\n "a": 1\n}\n' and len(list(target.parent.iterdir())) == 1


def test_frames_round_trip_and_chunked_writer(tmp_path: Path) -> None:
    rgb, depth, pose = _frames(5)
    labels = torch.randint(0, 13, (5, 6, 8))
    intrinsics = smnet_intrinsics(6, 8) * 1.5
    back = write_frames(tmp_path / "a.h5", rgb, depth, pose, intrinsics=intrinsics, semantic=labels)
    with FramesWriter(tmp_path / "b.h5", intrinsics=intrinsics, attrs={"note": "x"}) as writer:
        for part in (slice(0, 2), slice(2, 5)):
            writer.append(rgb[part], depth[part], pose[part], labels[part])
        assert not (tmp_path / "b.h5").exists()  # appears only once complete
    for name in ("a.h5", "b.h5"):
        with h5py.File(tmp_path / name, "r") as f:
            read = read_frames(f)
            np.testing.assert_array_equal(f["semantic"][()], labels.numpy())
            assert torch.equal(file_intrinsics(f, 6, 8), intrinsics)
        assert all(torch.equal(read[key], back[key]) for key in ("rgb", "depth", "pose"))
    assert torch.equal(back["rgb"], rgb.permute(0, 3, 1, 2))
    torch.testing.assert_close(back["depth"], depth.clamp(max=10.0))
    torch.testing.assert_close(back["pose"], pose, atol=1e-6, rtol=0)
    with pytest.raises(ValueError), FramesWriter(tmp_path / "c.h5") as writer:
        writer.append(rgb, depth, pose)
        raise ValueError("stop")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.h5", "b.h5"]
