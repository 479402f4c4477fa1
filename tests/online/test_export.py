"""Exported mappers: ONNX Runtime running the exported graphs frame by frame equals OnlineMapper, and
t4m-export writes them from a checkpoint."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from t4m.geometry import MapProjector
from t4m.layout import read_frames
from t4m.models.trans4map import build_trans4map
from t4m.online import OnlineMapper
from t4m.online.export import export_mapper
from t4m.training.callbacks import CONFIG_KEY
from tests.conftest import REPO, run_python
from tests.models.test_trans4map import IMAGE, MAP, RESOLUTION, make_frames
from tests.online.test_mapper import moving_frames
from tests.test_load_model import save_run

STEPS = 4


def _example():
    """examples/run_exported_mapper.py, the runtime without t4m."""
    spec = importlib.util.spec_from_file_location(
        "run_exported_mapper", REPO / "examples/run_exported_mapper.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


VARIANTS = {
    "gru": {"memory": "gru"},
    "bam": {"memory": "bam"},
    "gru-equirect": {"memory": "gru", "camera": "equirect"},
    "bam-soft-predicted-depth": {"memory": "bam", "projector": "soft", "depth_head": "conv"},
}
"""Exported models: memory, camera (equirect: the frames' depth is range), projection and depth source."""


@pytest.mark.parametrize("variant", VARIANTS)
def test_onnx_runtime_equals_the_online_mapper(variant: str, tmp_path: Path) -> None:
    options = dict(VARIANTS[variant])
    camera = options.pop("camera", "pinhole")
    torch.manual_seed(0)
    model = build_trans4map("mit_b0", map_size=MAP, resolution=RESOLUTION, **options).eval()
    if camera != "pinhole":
        model.projector = MapProjector(MAP, RESOLUTION, camera=camera)
    predicted = model.depth_head is not None
    if predicted:  # random weights about a depth of 1.5 m, where the map lies (make_frames' 1-2 m)
        torch.nn.init.constant_(model.depth_head.net[-1].bias, math.log(1.5 / 8.5))
    export_mapper(model, tmp_path, IMAGE, MAP, "onnx", window=STEPS)
    assert json.loads((tmp_path / "mapper.json").read_text())["depth"] == (
        "predicted" if predicted else "sensor"
    )
    frames = make_frames(1, STEPS, seed=6)
    mapper = OnlineMapper(model, window=STEPS)
    mapper.reset(MAP, frames["world_shift"])
    exported = _example().ExportedMapper(tmp_path)
    exported.reset(frames["world_shift"][0].numpy())
    for t in range(STEPS):
        depth = None if predicted else frames["depth"][0, t]
        args = (frames["rgb"][0, t], depth, frames["pose"][0, t], frames["intrinsics"])
        mapper.step(*args)
        exported.step(*(None if a is None else a.numpy() for a in args))
        if t >= STEPS - 2:  # the whole map decoded, then the part the last frame changed
            logits, observed = exported.map()
            expected = mapper.map()
            torch.testing.assert_close(torch.from_numpy(logits), expected.logits, rtol=1e-4, atol=1e-4)
            assert torch.equal(torch.from_numpy(observed), expected.observed) and expected.observed.any()


def test_a_frame_leaving_the_window_is_decoded_again(tmp_path: Path) -> None:
    """BAM with a two-frame window, the camera moving on: each map() of the runtime runs the backward
    direction again on the cells of the frames entering and leaving the window, and decodes them again,
    like OnlineMapper."""
    frames, size, shift = moving_frames(4)
    torch.manual_seed(0)
    model = build_trans4map("mit_b0", "bam", map_size=size, resolution=RESOLUTION).eval()
    export_mapper(model, tmp_path, IMAGE, size, "onnx", window=2)
    mapper = OnlineMapper(model, window=2)
    mapper.reset(size, shift)
    exported = _example().ExportedMapper(tmp_path)
    exported.reset(shift.numpy())
    for t in range(4):
        args = (frames["rgb"][0, t], frames["depth"][0, t], frames["pose"][0, t], frames["intrinsics"])
        mapper.step(*args)
        exported.step(*(a.numpy() for a in args))
        logits, _ = exported.map()
        torch.testing.assert_close(torch.from_numpy(logits), mapper.map().logits, rtol=1e-5, atol=1e-5)


def test_the_decoder_graph_decodes_any_box_within_its_reach(tmp_path: Path) -> None:
    """The exported decoder takes states of any box of cells; its logits farther than ``reach`` cells from
    the box's edges equal the whole map's (what the example's partial decode keeps)."""
    torch.manual_seed(0)
    model = build_trans4map("mit_b0", "gru", map_size=MAP, resolution=RESOLUTION).eval()
    export_mapper(model, tmp_path, IMAGE, MAP, "onnx")
    exported = _example().ExportedMapper(tmp_path)
    exported.reset(np.zeros(3, np.float32))
    states = {
        n: np.random.default_rng(1).normal(size=s.shape).astype(np.float32)
        for n, s in exported._zeros(exported.manifest["states"]).items()
    }
    reach = exported.manifest["reach"]
    assert reach == model.decoder.receptive_radius
    whole = exported._decode(states, (0, MAP[0], 0, MAP[1]))
    top, bottom, left, right = 1, 18, 2, 17
    box = exported._decode(states, (top, bottom, left, right))
    assert box.shape[-2:] == (bottom - top, right - left)
    inner = box[..., reach : bottom - top - reach, reach : right - left - reach]
    expected = whole[..., top + reach : bottom - reach, left + reach : right - reach]
    np.testing.assert_allclose(inner, expected, rtol=1e-5, atol=1e-5)


def test_camera_to_world_of_the_example_is_t4m_s() -> None:
    from t4m.geometry import habitat_to_camera_to_world

    position, quaternion = torch.tensor([0.3, 1.2, -2.0]), torch.tensor([0.1, 0.7, -0.2, 0.6])
    expected = habitat_to_camera_to_world(position.double(), quaternion.double())
    got = _example().camera_to_world(position.numpy(), quaternion.numpy())
    torch.testing.assert_close(torch.from_numpy(got), expected)


def test_t4m_export_writes_the_graphs_of_a_checkpoint(tmp_path: Path) -> None:
    from t4m.cli.export import main

    ckpt, _ = save_run(tmp_path / "run", ["model/memory=gru"], map_size=MAP)
    main([str(ckpt), str(tmp_path / "out"), "--format", "torch-export", "--image-size", *map(str, IMAGE)])
    manifest = json.loads((tmp_path / "out" / "mapper.json").read_text())
    assert manifest["map_size"] == list(MAP) and manifest["image_size"] == list(IMAGE)
    assert sorted(manifest["graphs"]) == ["decoder", "encoder", "step"]  # gru: no backward direction
    encoder = torch.export.load(tmp_path / "out" / manifest["graphs"]["encoder"]["file"]).module()
    rgb = make_frames(1, 1)["rgb"][:, 0]
    model = __import__("t4m").load_model(ckpt)
    with torch.no_grad():
        torch.testing.assert_close(encoder(rgb), model.encode(rgb[:, None])[:, 0], rtol=1e-5, atol=1e-5)


def test_the_backward_update_graph_takes_any_number_of_cells(tmp_path: Path) -> None:
    """``update_backward`` (a torch.export program here) runs the backward GRU on the N cells a kept frame
    observes, whatever N: what the memory's backward rule computes."""
    torch.manual_seed(0)
    model = build_trans4map("mit_b0", "bam", map_size=MAP, resolution=RESOLUTION).eval()
    manifest = json.loads(export_mapper(model, tmp_path, IMAGE, MAP, "torch-export").read_text())
    graph = manifest["graphs"]["update_backward"]
    assert graph["inputs"] == ["cell_features", "state_1_0"] and graph["outputs"] == ["new_state_1_0"]
    update = torch.export.load(tmp_path / graph["file"]).module()
    rule = model.memory.directions()[1].rule
    for cells in (1, 3, MAP[0] * MAP[1]):
        x, h = torch.randn(cells, model.memory.in_channels), torch.randn(cells, model.memory.hidden_size)
        with torch.no_grad():
            (got,) = update(x, h)
            torch.testing.assert_close(got, rule.step(x, [h])[0], rtol=1e-5, atol=1e-5)


def test_t4m_export_takes_the_run_s_frame_size() -> None:
    from t4m.cli.export import run_image_size

    assert run_image_size({CONFIG_KEY: {"data": {"preset": "tiny_pano"}}}) == (64, 128)
    assert run_image_size({CONFIG_KEY: {"data": {"root": "data/mp3d"}}}) == (480, 640)  # SMNet's frames


def test_the_example_maps_a_recorded_crop_without_t4m(tiny_world: Path, tmp_path: Path) -> None:
    """t4m-export --format onnx of a checkpoint, then examples/run_exported_mapper.py on a tiny-world crop
    (its labels agree with the torch model's on the observed cells)."""
    from t4m.cli.export import main

    ckpt, _ = save_run(tmp_path / "run", map_size=(100, 100))
    main([str(ckpt), str(tmp_path / "out"), "--window", "4"])  # the run's frames: the tiny world's 96 x 128
    crop = next((tiny_world / "smnet_training_data").glob("*.h5"))
    done = run_python(
        [
            str(REPO / "examples/run_exported_mapper.py"),
            str(tmp_path / "out"),
            str(crop),
            "--out",
            str(tmp_path / "labels.npy"),
        ]
    )
    assert "frames/s" in done.stdout
    labels = torch.from_numpy(np.load(tmp_path / "labels.npy"))
    with h5py.File(crop, "r") as file:
        frames = read_frames(file)
        intrinsics = torch.from_numpy(file["intrinsics"][()])
        shift = torch.from_numpy(file["map_world_shift"][()]).float()
    with torch.no_grad():
        out = __import__("t4m").load_model(ckpt)(
            frames["rgb"][None], frames["depth"][None], frames["pose"][None], intrinsics, shift[None]
        )
    expected = torch.where(out.observed[0], out.logits[0].argmax(0), -1)
    assert (labels == expected).float().mean() > 0.99
