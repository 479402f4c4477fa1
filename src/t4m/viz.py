"""Coloured semantic maps (SMNet palette) and figure helpers for maps and egocentric frames.

Figures are built with matplotlib's object API (``matplotlib.figure.Figure``), never through pyplot's global
state, so saving a PNG uses the Agg canvas and works headless without changing the user's backend; in a
notebook the returned Figure displays inline.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from t4m.constants import CLASS_NAMES, PALETTE

PALETTE_ARRAY: np.ndarray = np.asarray(PALETTE, dtype=np.uint8)
"""(13, 3) uint8 SMNet palette, RGB per label index."""
UNOBSERVED_COLOR: tuple[int, int, int] = (64, 64, 64)
"""Dark grey drawn on cells no frame observed (void itself is black)."""
OBSERVED_COLOR: tuple[int, int, int] = (255, 255, 255)
"""White: observed cells in the observed-mask panel."""
GAP_COLOR: tuple[int, int, int] = (255, 255, 255)
"""Colour of the gaps between panels."""

ArrayLike = np.ndarray | torch.Tensor


def _to_numpy(value: ArrayLike, name: str) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        return value.detach().cpu().numpy()
    if isinstance(value, np.ndarray):
        return value
    raise TypeError(f"{name} must be a torch.Tensor or numpy.ndarray, got {type(value).__name__}.")


def _labels(value: ArrayLike, name: str, ndim: int) -> np.ndarray:
    array = _to_numpy(value, name)
    if array.dtype == np.bool_ or not np.issubdtype(array.dtype, np.integer):
        raise ValueError(f"{name} must hold integer labels, got dtype {array.dtype}; take logits.argmax(1).")
    if array.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimensions, got shape {array.shape}.")
    return array


def _mask(value: ArrayLike, name: str, shape: tuple[int, ...]) -> np.ndarray:
    array = _to_numpy(value, name)
    if array.dtype != np.bool_:
        raise ValueError(f"{name} must be a bool mask, got dtype {array.dtype}.")
    if array.shape != shape:
        raise ValueError(f"{name} has shape {array.shape}, expected {shape} like the label map.")
    return array


def colorize(label_map: ArrayLike, observed: ArrayLike | None = None) -> np.ndarray:
    """Colour a label map with the SMNet palette.

    Args:
        label_map: (Hm, Wm) integer labels in [0, 13) (tensor or array); only observed cells must be in range.
        observed: optional (Hm, Wm) bool; cells where it is False are drawn :data:`UNOBSERVED_COLOR`.

    Returns:
        (Hm, Wm, 3) uint8 RGB image.
    """
    labels = _labels(label_map, "label_map", 2)
    mask = (
        np.ones(labels.shape, dtype=bool) if observed is None else _mask(observed, "observed", labels.shape)
    )
    shown = labels[mask]
    if shown.size and (shown.min() < 0 or shown.max() >= len(PALETTE_ARRAY)):
        raise ValueError(
            f"label_map holds labels in [{shown.min()}, {shown.max()}] on shown cells; "
            f"they must lie in [0, {len(PALETTE_ARRAY) - 1}]."
        )
    image = np.empty((*labels.shape, 3), dtype=np.uint8)
    image[mask] = PALETTE_ARRAY[shown]
    image[~mask] = UNOBSERVED_COLOR
    return image


def _mask_image(observed: np.ndarray) -> np.ndarray:
    return np.where(observed[..., None], np.uint8(OBSERVED_COLOR), np.uint8(UNOBSERVED_COLOR)).astype(
        np.uint8
    )


def _panels(pred: ArrayLike, target: ArrayLike, observed: ArrayLike) -> list[np.ndarray]:
    pred_labels = _labels(pred, "pred", 2)
    target_labels = _labels(target, "target", 2)
    if target_labels.shape != pred_labels.shape:
        raise ValueError(f"pred {pred_labels.shape} and target {target_labels.shape} must have one shape.")
    mask = _mask(observed, "observed", pred_labels.shape)
    return [colorize(pred_labels, mask), colorize(target_labels, mask), _mask_image(mask)]


def map_panel(pred: ArrayLike, target: ArrayLike, observed: ArrayLike, gap: int = 4) -> np.ndarray:
    """Side-by-side image: prediction | ground truth | observed mask.

    Args:
        pred: (Hm, Wm) integer predicted labels.
        target: (Hm, Wm) integer ground-truth labels.
        observed: (Hm, Wm) bool; unobserved cells are dark grey in the first two panels, observed cells white
            in the third.
        gap: columns of :data:`GAP_COLOR` between panels.

    Returns:
        (Hm, 3 * Wm + 2 * gap, 3) uint8 RGB image.
    """
    if gap < 0:
        raise ValueError(f"gap must be >= 0 columns, got {gap}.")
    panels = _panels(pred, target, observed)
    spacer = np.empty((panels[0].shape[0], gap, 3), dtype=np.uint8)
    spacer[:] = GAP_COLOR
    return np.concatenate([panels[0], spacer, panels[1], spacer, panels[2]], axis=1)


def legend_handles(class_names: Sequence[str] = CLASS_NAMES) -> list[Patch]:
    """Matplotlib legend patches: one per class in palette colour, then "unobserved"."""
    if len(class_names) != len(PALETTE_ARRAY):
        raise ValueError(
            f"class_names has {len(class_names)} names, the palette {len(PALETTE_ARRAY)} colours."
        )
    colors = [*PALETTE_ARRAY.tolist(), list(UNOBSERVED_COLOR)]
    names = [*class_names, "unobserved"]
    return [
        Patch(facecolor=np.asarray(c) / 255.0, edgecolor="black", label=n)
        for c, n in zip(colors, names, strict=True)
    ]


def map_figure(pred: ArrayLike, target: ArrayLike, observed: ArrayLike, title: str | None = None) -> Figure:
    """Figure with the panels "prediction", "ground truth", "observed" and a legend of the 13 class colours.

    Args: as :func:`map_panel`; ``title`` is the figure's suptitle.
    """
    panels = _panels(pred, target, observed)
    height, width = panels[0].shape[:2]
    panel_inches = 3.0
    legend_inches = 0.24 * (len(PALETTE_ARRAY) + 1)  # the legend's rows, also beside wide (floor) maps
    figure = Figure(
        figsize=(3 * panel_inches + 2.2, max(panel_inches * height / width + 0.9, legend_inches)),
        layout="constrained",
    )
    axes = figure.subplots(1, 3)
    for ax, image, name in zip(axes, panels, ("prediction", "ground truth", "observed"), strict=True):
        ax.imshow(image, interpolation="nearest")
        ax.set_title(name)
        ax.set_axis_off()
    figure.legend(handles=legend_handles(), loc="outside right center", fontsize="small", frameon=False)
    if title is not None:
        figure.suptitle(title)
    return figure


def save_map_panel(
    path: str | Path,
    pred: ArrayLike,
    target: ArrayLike,
    observed: ArrayLike,
    title: str | None = None,
    dpi: float = 100,
) -> Path:
    """Write :func:`map_figure` as a PNG (Agg canvas) to ``path``; parent folders are created.

    Args: as :func:`map_figure`; ``dpi``: pixels per inch (each panel is 3 inches wide).

    Returns:
        The path written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure = map_figure(pred, target, observed, title=title)
    figure.savefig(path, format="png", dpi=dpi)
    return path


def _rgb_frames(rgb: ArrayLike) -> np.ndarray:
    frames = _to_numpy(rgb, "rgb")
    if frames.ndim != 4 or 3 not in (frames.shape[1], frames.shape[-1]):
        raise ValueError(f"rgb must have shape (T, 3, H, W) or (T, H, W, 3), got {frames.shape}.")
    if frames.shape[-1] != 3:
        frames = frames.transpose(0, 2, 3, 1)
    if frames.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8 in [0, 255], got dtype {frames.dtype}.")
    return frames


def show_frames(
    rgb: ArrayLike, depth: ArrayLike, labels: ArrayLike, max_depth: float | None = None
) -> Figure:
    """Figure of egocentric frames: T rows of (rgb | depth | labels).

    Args:
        rgb: (T, 3, H, W) or (T, H, W, 3) uint8.
        depth: (T, H, W) z-depth in metres (0 = no depth), drawn with a shared viridis scale.
        labels: (T, H, W) integer per-pixel labels in [0, 13), drawn with the SMNet palette.
        max_depth: top of the depth colour scale in metres; default the largest depth given.
    """
    frames = _rgb_frames(rgb)
    depths = _to_numpy(depth, "depth")
    label_frames = _labels(labels, "labels", 3)
    expected = frames.shape[:3]
    if depths.shape != expected or label_frames.shape != expected:
        raise ValueError(
            f"rgb, depth and labels must share (T, H, W): got {expected}, {depths.shape} "
            f"and {label_frames.shape}."
        )
    steps, height, width = expected
    if steps == 0:
        raise ValueError("show_frames needs at least one frame (T >= 1), got T = 0.")
    vmax = float(depths.max()) if max_depth is None else float(max_depth)
    figure = Figure(figsize=(3 * 2.5, steps * 2.5 * height / width + 0.6), layout="constrained")
    axes = figure.subplots(steps, 3, squeeze=False)
    for t in range(steps):
        axes[t, 0].imshow(frames[t])
        image = axes[t, 1].imshow(depths[t], cmap="viridis", vmin=0.0, vmax=max(vmax, 1e-6))
        axes[t, 2].imshow(colorize(label_frames[t]), interpolation="nearest")
        axes[t, 0].set_ylabel(f"t = {t}")
        for ax in axes[t]:
            ax.set_xticks([])
            ax.set_yticks([])
    for ax, name in zip(axes[0], ("rgb", "depth (m)", "labels"), strict=True):
        ax.set_title(name)
    figure.colorbar(image, ax=axes[:, 1].tolist(), shrink=0.8, label="metres")
    return figure
