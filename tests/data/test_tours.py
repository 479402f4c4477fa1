"""WholeFloorTours: the whole-floor tour reader on small files written here with h5py."""

from __future__ import annotations

import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from t4m.constants import HABITAT_MAX_DEPTH
from t4m.data.reference import floor_map
from t4m.data.smnet import DatasetFormatError
from t4m.data.tours import TourChunks, WholeFloorTours, tour_files
from t4m.geometry import habitat_to_camera_to_world, project_to_map, smnet_intrinsics

IMAGE = (32, 48)
FLOOR = (60, 50)  # (H, W) cells
RESOLUTION = 0.05


def write_floor_fixture(
    root: Path,
    envs: tuple[str, ...] = ("scene0_0",),
    frames: int = 5,
    floor: tuple[int, int] = FLOOR,
    resolution: float = RESOLUTION,
    seed: int = 0,
    intrinsics: bool = False,
    info: bool = True,
) -> Path:
    """A minimal whole-floor dataset: per env a tour, its floor ground truth and observed mask.

    The camera stands 1.25 m high at the middle of the floor, turning on the spot and looking at surfaces
    0.5-1.2 m away; the ground truth is blocks of labels 0..12 and the observed mask the tour's projection.
    """
    gen = torch.Generator().manual_seed(seed)
    height, width = floor
    shift = [-width * resolution / 2, 0.0, -height * resolution / 2]
    geometry = {}
    for n, env in enumerate(envs):
        files = tour_files(root, env)
        for path in files.values():
            path.parent.mkdir(parents=True, exist_ok=True)
        yaw = torch.linspace(-1.0, 1.0, frames, dtype=torch.float64) + n
        rotations = torch.stack(
            (torch.zeros_like(yaw), torch.sin(yaw / 2), torch.zeros_like(yaw), torch.cos(yaw / 2)), dim=-1
        )
        positions = torch.tensor([0.0, 1.25, 0.0], dtype=torch.float64).expand(frames, 3)
        depth = 0.5 + 0.7 * torch.rand(frames, *IMAGE, generator=gen)
        depth[:, :3] = 0.0
        rgb = torch.randint(0, 256, (frames, *IMAGE, 3), generator=gen, dtype=torch.uint8)
        k = smnet_intrinsics(*IMAGE)
        with h5py.File(files["tour"], "w") as f:
            f["rgb"] = rgb.numpy()
            f["depth"] = (depth / HABITAT_MAX_DEPTH).numpy().astype(np.float32)
            f["sensor_positions"] = positions.numpy().astype(np.float32)
            f["sensor_rotations"] = rotations.numpy().astype(np.float32)
            if intrinsics:
                k = k * 1.1
                k[2, 2] = 1.0
                f["intrinsics"] = k.numpy()
        # the observed mask is what the frames, as the reader returns them, project onto
        with h5py.File(files["tour"], "r") as f:
            depth_m = torch.from_numpy(np.asarray(f["depth"]) * HABITAT_MAX_DEPTH)
            pose = habitat_to_camera_to_world(
                torch.from_numpy(np.asarray(f["sensor_positions"], dtype=np.float64)),
                torch.from_numpy(np.asarray(f["sensor_rotations"], dtype=np.float64)),
            ).float()
        projection = project_to_map(depth_m[None], k, pose[None], torch.tensor([shift]), floor, resolution)
        blocks = torch.randint(0, 13, (math.ceil(height / 6), math.ceil(width / 6)), generator=gen)
        labels = blocks.repeat_interleave(6, 0).repeat_interleave(6, 1)[:height, :width]
        with h5py.File(files["semmap"], "w") as f:
            f["map_semantic"] = labels.numpy().astype(np.int32)
        with h5py.File(files["observed"], "w") as f:
            f["observed_map"] = projection.observed[0].numpy()
        geometry[env] = {"dim": [width, 0, height], "map_world_shift": shift, "y_min_value": 0.0}
    if info:
        (root / "semmap_GT_info.json").write_text(json.dumps(geometry))
    return root


def test_tour_fields_and_lazy_chunks(tmp_path: Path) -> None:
    root = write_floor_fixture(tmp_path, envs=("a_0", "b_0"), frames=7)
    tours = WholeFloorTours(root, ["a_0", "b_0"], RESOLUTION, frames_per_chunk=3)
    assert len(tours) == 2 and [t.env for t in tours] == ["a_0", "b_0"]
    tour = tours[1]
    assert tour.map_size == FLOOR and tour.num_frames == 7 and tour.image_size == IMAGE
    torch.testing.assert_close(tour.world_shift, torch.tensor([-1.25, 0.0, -1.5]))
    assert tour.world_shift.dtype == torch.float32
    torch.testing.assert_close(tour.intrinsics, smnet_intrinsics(*IMAGE))
    chunks = tour.chunks()
    assert isinstance(chunks, TourChunks) and len(chunks) == 3
    assert len(tour.chunks(7)) == 1 and len(tour.chunks(2)) == 4
    sizes = [chunks[k]["rgb"].shape[1] for k in range(3)]
    assert sizes == [3, 3, 1]
    first = chunks[0]
    assert first["rgb"].shape == (1, 3, 3, *IMAGE) and first["rgb"].dtype == torch.uint8
    assert first["depth"].shape == (1, 3, *IMAGE) and first["depth"].dtype == torch.float32
    assert first["pose"].shape == (1, 3, 4, 4) and first["pose"].dtype == torch.float32
    with h5py.File(tour.files["tour"], "r") as f:
        expected_depth = np.asarray(f["depth"][6:7]) * HABITAT_MAX_DEPTH
        expected_rgb = np.asarray(f["rgb"][6:7]).transpose(0, 3, 1, 2)
    np.testing.assert_allclose(chunks[-1]["depth"][0].numpy(), expected_depth)
    np.testing.assert_array_equal(chunks[2]["rgb"][0].numpy(), expected_rgb)
    assert 0.4 < float(first["depth"].max()) < 1.3  # metres
    with pytest.raises(IndexError, match="3 chunks"):
        chunks[3]
    assert tour.semmap.shape == FLOOR and tour.semmap.dtype == torch.int64
    assert tour.observed.shape == FLOOR and tour.observed.dtype == torch.bool and tour.observed.any()


def test_chunks_are_read_only_when_indexed(tmp_path: Path) -> None:
    root = write_floor_fixture(tmp_path, frames=4)
    tour = WholeFloorTours(root, ["scene0_0"], RESOLUTION)[0]
    chunks = tour.chunks(2)
    with h5py.File(tour.files["tour"], "a") as f:  # changed after the chunks were made: read at indexing
        f["rgb"][3] = 7
    assert bool((chunks[1]["rgb"][0, 1] == 7).all())


def test_file_intrinsics_win_over_the_preset(tmp_path: Path) -> None:
    root = write_floor_fixture(tmp_path, intrinsics=True)
    tour = WholeFloorTours(root, ["scene0_0"], RESOLUTION)[0]
    torch.testing.assert_close(tour.intrinsics[0, 0], smnet_intrinsics(*IMAGE)[0, 0] * 1.1)


def test_floor_geometry_falls_back_to_the_package_copy(tmp_path: Path) -> None:
    env = "JF19kD82Mey_1"
    real = floor_map(env)
    write_floor_fixture(tmp_path, envs=(env,), frames=1, floor=(real.height, real.width), info=False)
    tour = WholeFloorTours(tmp_path, [env], 0.02)[0]
    assert tour.map_size == (569, 1094)
    torch.testing.assert_close(tour.world_shift, torch.tensor(real.world_shift, dtype=torch.float32))


def test_missing_files_are_listed_with_their_producer(tmp_path: Path) -> None:
    root = write_floor_fixture(tmp_path, envs=("a_0", "b_0"))
    tour_files(root, "a_0")["tour"].unlink()
    tour_files(root, "b_0")["observed"].unlink()
    with pytest.raises(FileNotFoundError, match="2 whole-floor files") as info:
        WholeFloorTours(root, ["a_0", "b_0"], RESOLUTION)
    text = str(info.value)
    assert "tours/a_0.h5" in text and "synth-mp3d" in text
    assert "observed_masks/b_0.h5" in text and "observed_map" in text


def test_map_size_disagreeing_with_the_floor_geometry(tmp_path: Path) -> None:
    root = write_floor_fixture(tmp_path)
    with h5py.File(tour_files(root, "scene0_0")["semmap"], "w") as f:
        f["map_semantic"] = np.zeros((FLOOR[0], FLOOR[1] + 1), dtype=np.int32)
    tours = WholeFloorTours(root, ["scene0_0"], RESOLUTION)
    with pytest.raises(DatasetFormatError, match=r"\(60, 51\).*\(H, W\) = \(60, 50\)"):
        tours[0]


def test_other_bad_inputs(tmp_path: Path) -> None:
    root = write_floor_fixture(tmp_path)
    with pytest.raises(DatasetFormatError, match=r"no floor geometry.*nope_0"):
        WholeFloorTours(root, ["scene0_0", "nope_0"], RESOLUTION)
    with pytest.raises(ValueError, match="scene list is empty"):
        WholeFloorTours(root, [], RESOLUTION)
    with pytest.raises(ValueError, match="frames_per_chunk"):
        WholeFloorTours(root, ["scene0_0"], RESOLUTION, frames_per_chunk=0)
    with pytest.raises(FileNotFoundError, match="Dataset folder not found"):
        WholeFloorTours(tmp_path / "absent", ["scene0_0"], RESOLUTION)
    with h5py.File(tour_files(root, "scene0_0")["tour"], "a") as f:
        del f["sensor_rotations"]
    with pytest.raises(DatasetFormatError, match=r"lacks.*sensor_rotations"):
        WholeFloorTours(root, ["scene0_0"], RESOLUTION)[0]
    (root / "semmap_GT_info.json").write_text('{"scene0_0": {"dim": [3]}}')
    with pytest.raises(ValueError, match=r"semmap_GT_info\.json layout"):
        WholeFloorTours(root, ["scene0_0"], RESOLUTION)
