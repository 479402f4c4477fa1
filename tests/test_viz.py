"""Palette colouring, the prediction | ground truth | observed panel and the figure helpers."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from matplotlib.figure import Figure
from matplotlib.image import imread

from t4m.constants import NUM_CLASSES, PALETTE
from t4m.viz import (
    GAP_COLOR,
    OBSERVED_COLOR,
    UNOBSERVED_COLOR,
    colorize,
    map_panel,
    save_map_panel,
    show_frames,
)


def all_labels_map() -> torch.Tensor:
    """(2, 13) map holding every label once per row."""
    return torch.arange(NUM_CLASSES).repeat(2, 1)


def test_colorize_uses_the_palette():
    image = colorize(all_labels_map())
    assert image.shape == (2, NUM_CLASSES, 3) and image.dtype == np.uint8
    for label, color in enumerate(PALETTE):
        assert tuple(image[0, label]) == color
        assert tuple(image[1, label]) == color


def test_colorize_numpy_and_unobserved_grey():
    labels = all_labels_map().numpy().astype(np.int32)
    labels[1, 3] = -1  # junk on an unobserved cell is allowed
    observed = np.ones(labels.shape, dtype=bool)
    observed[1, :5] = False
    image = colorize(labels, observed)
    assert (image[1, :5] == UNOBSERVED_COLOR).all()
    assert tuple(image[1, 5]) == PALETTE[5]
    assert tuple(image[0, 0]) == PALETTE[0]


@pytest.mark.parametrize(
    ("label_map", "observed", "error", "message"),
    [
        (torch.zeros(2, 2), None, ValueError, "integer labels"),
        (torch.zeros(1, 2, 2, dtype=torch.long), None, ValueError, "2 dimensions"),
        (torch.full((2, 2), 13), None, ValueError, r"\[13, 13\].*\[0, 12\]"),
        (torch.zeros(2, 2, dtype=torch.long), torch.ones(2, 3, dtype=torch.bool), ValueError, "expected"),
        (torch.zeros(2, 2, dtype=torch.long), torch.ones(2, 2), ValueError, "bool mask"),
        ([[0]], None, TypeError, "torch.Tensor or numpy.ndarray"),
    ],
)
def test_colorize_bad_inputs(label_map, observed, error, message):
    with pytest.raises(error, match=message):
        colorize(label_map, observed)


def example_maps() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(0)
    target = torch.randint(0, NUM_CLASSES, (24, 32), generator=generator)
    pred = torch.randint(0, NUM_CLASSES, (24, 32), generator=generator)
    observed = torch.zeros(24, 32, dtype=torch.bool)
    observed[4:20, 6:28] = True
    return pred, target, observed


def test_map_panel_layout():
    pred, target, observed = example_maps()
    panel = map_panel(pred, target, observed, gap=3)
    assert panel.shape == (24, 3 * 32 + 2 * 3, 3) and panel.dtype == np.uint8
    np.testing.assert_array_equal(panel[:, :32], colorize(pred, observed))
    np.testing.assert_array_equal(panel[:, 35:67], colorize(target, observed))
    assert (panel[:, 32:35] == GAP_COLOR).all()
    mask_panel = panel[:, 70:]
    assert (mask_panel[observed.numpy()] == OBSERVED_COLOR).all()
    assert (mask_panel[~observed.numpy()] == UNOBSERVED_COLOR).all()


def test_map_panel_shape_mismatch():
    pred, target, observed = example_maps()
    with pytest.raises(ValueError, match="must have one shape"):
        map_panel(pred, target[:, :10], observed)


def test_save_map_panel_writes_a_png(tmp_path):
    pred, target, observed = example_maps()
    path = save_map_panel(tmp_path / "maps" / "epoch_1.png", pred, target, observed, title="scene 0")
    assert path.is_file() and path.stat().st_size > 5_000
    with path.open("rb") as file:
        assert file.read(8) == b"\x89PNG\r\n\x1a\n"
    image = imread(path)
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 300
    assert image[..., :3].std() > 0.05  # not a blank canvas
    # Palette colours of the maps appear in the written image (nearest-neighbour drawing keeps them exact).
    pixels = {tuple(p) for p in (image[..., :3] * 255).round().astype(int).reshape(-1, 3).tolist()}
    assert sum(color in pixels for color in PALETTE[1:]) >= 10


def test_show_frames_figure():
    steps, height, width = 3, 24, 32
    generator = torch.Generator().manual_seed(1)
    rgb = torch.randint(0, 256, (steps, 3, height, width), generator=generator, dtype=torch.uint8)
    depth = torch.rand(steps, height, width, generator=generator) * 5
    labels = torch.randint(0, NUM_CLASSES, (steps, height, width), generator=generator)
    figure = show_frames(rgb, depth, labels)
    assert isinstance(figure, Figure)
    image_axes = [ax for ax in figure.axes if ax.images and ax.get_label() != "<colorbar>"]
    assert len(image_axes) == steps * 3
    assert [ax.get_title() for ax in image_axes[:3]] == ["rgb", "depth (m)", "labels"]
    channels_last = show_frames(rgb.permute(0, 2, 3, 1).numpy(), depth.numpy(), labels.numpy())
    assert isinstance(channels_last, Figure)
    with pytest.raises(ValueError, match=r"share \(T, H, W\)"):
        show_frames(rgb, depth[:2], labels)
    with pytest.raises(ValueError, match="uint8"):
        show_frames(rgb.float(), depth, labels)
