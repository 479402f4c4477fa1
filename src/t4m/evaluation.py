"""Whole-floor evaluation: map each scene's test tour in one stream, write the predictions, score them.

Protocol (docs/conventions.md, "Evaluation protocol"): per scene, the model streams the whole tour onto the
floor-size map (:meth:`Trans4Map.infer_tour <t4m.models.trans4map.Trans4Map.infer_tour>`, bounded memory);
the prediction is the argmax label of every cell. The metrics use the ground-truth observed mask:
:class:`~t4m.metrics.MapMetrics` (Acc, mRecall, mPrecision, mIoU, per class) over the observed cells and
:class:`~t4m.metrics.BoundaryF1` (mBF1) on maps whose unobserved cells are set to void, both summed over
all scenes before the ratios are taken; ``exclude_labels`` leave labels out of the means (Replica: 5).

Outputs in ``output_dir`` (the published prediction layout plus t4m's reports):

- ``semmap/{env}.h5``: ``semmap`` (H, W) uint8 predicted labels, ``observed_map`` (H, W) bool cells the
  tour's frames observe (the model's projection);
- ``semmap/{env}.png``: prediction | ground truth | observed, SMNet palette, on the ground-truth observed
  cells (:func:`t4m.viz.save_map_panel`);
- ``metrics.json``: flat ``{key: fraction}`` (:func:`flatten_floor_metrics`), read by ``t4m-tables``;
- ``metrics.md``: summary, per-class, boundary and per-scene tables
  (:func:`t4m.reporting.format_floor_markdown`);
- ``metrics.csv``: the per-class table and the means as fractions (:func:`t4m.reporting.format_metrics_csv`).

The model never reads files and the tour reader never builds models: this module joins the two; the tables
are written by :mod:`t4m.reporting`.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import h5py
import numpy as np
import torch
from rich.console import Console
from torch import Tensor, nn

from t4m.constants import CLASS_NAMES, NUM_CLASSES
from t4m.data.tours import FloorTour, WholeFloorTours
from t4m.files import atomic_path, atomic_write_text
from t4m.layout.schema import PREDICTION
from t4m.metrics import SCENE_KEYS, BoundaryF1, MapMetrics, flatten_metrics
from t4m.reporting import format_floor_markdown, format_metrics_csv, format_scores
from t4m.viz import save_map_panel

__all__ = [
    "PREDICTIONS_DIR",
    "FloorPrediction",
    "evaluate_tours",
    "flatten_floor_metrics",
    "floor_tours",
    "has_whole_floor",
    "predict_tour",
    "resolve_device",
    "write_floor_image",
    "write_metrics_csv",
    "write_prediction",
    "write_reports",
]

PREDICTIONS_DIR = "semmap"
"""Folder of ``output_dir`` holding the predicted ``{env}.h5`` maps (the published layout)."""
CSV_FILE = "metrics.csv"
"""Per-class metric table of an evaluation, beside ``metrics.json`` and ``metrics.md``."""


class FloorPrediction(NamedTuple):
    """The predicted whole-floor map of one tour, on the CPU.

    Attributes:
        semmap: (H, W) int64 argmax label of every cell.
        observed: (H, W) bool, cells some frame of the tour projects onto.
    """

    semmap: Tensor
    observed: Tensor


def resolve_device(name: str | torch.device | None = "auto") -> torch.device:
    """``"auto"`` / None -> ``cuda`` when available, else ``cpu``; other names as torch reads them.

    Raises:
        ValueError: a CUDA device is asked for but none is available.
    """
    if name is None or str(name) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device={name} asks for a GPU but torch sees none; use device=cpu or device=auto.")
    return device


def has_whole_floor(datamodule: Any) -> bool:
    """Whether a data module has whole-floor test tours: it exposes ``root``, ``resolution`` and
    ``split_envs(split)`` (``Matterport3DDataModule``, ``ReplicaDataModule``)."""
    return all(hasattr(datamodule, name) for name in ("root", "resolution")) and callable(
        getattr(datamodule, "split_envs", None)
    )


def floor_tours(datamodule: Any, split: str, chunk_frames: int) -> WholeFloorTours:
    """The whole-floor tours of ``split`` of a data module with :func:`has_whole_floor`."""
    if not has_whole_floor(datamodule):
        raise TypeError(
            f"{type(datamodule).__name__} has no whole-floor tours (needs root, resolution and "
            "split_envs(split)); crop data modules are evaluated crop by crop."
        )
    envs = list(datamodule.split_envs(split))
    return WholeFloorTours(datamodule.root, envs, datamodule.resolution, frames_per_chunk=int(chunk_frames))


def _mapper(model: nn.Module) -> nn.Module:
    """The module with ``infer_tour``: a Trans4Map, or the ``net`` of a Trans4MapTask."""
    if hasattr(model, "infer_tour"):
        return model
    net = getattr(model, "net", None)
    if net is not None and hasattr(net, "infer_tour"):
        return net
    raise TypeError(f"{type(model).__name__} has no infer_tour: pass a Trans4Map or a Trans4MapTask.")


def _model_device(model: nn.Module) -> torch.device:
    first = next(model.parameters(), None)
    return first.device if first is not None else torch.device("cpu")


class _ChunksOn(Sequence[dict[str, Tensor]]):
    """A lazy chunk sequence whose chunks are moved to ``device`` when indexed."""

    def __init__(self, chunks: Sequence[Mapping[str, Tensor]], device: torch.device) -> None:
        self.chunks = chunks
        self.device = device

    def __len__(self) -> int:
        return len(self.chunks)

    def __getitem__(self, k: int) -> dict[str, Tensor]:  # type: ignore[override]
        return {key: value.to(self.device, non_blocking=True) for key, value in self.chunks[k].items()}


def predict_tour(
    model: nn.Module,
    tour: FloorTour,
    chunk_frames: int | None = None,
    device: str | torch.device | None = None,
) -> FloorPrediction:
    """Stream ``tour`` through ``model.infer_tour`` onto its floor map and take the argmax.

    Args:
        model: a Trans4Map (or a Trans4MapTask), already in eval mode; its resolution must be the
            tours' (metres per cell).
        tour: one :class:`~t4m.data.tours.FloorTour` (chunks of rgb, depth in metres, poses).
        chunk_frames: frames per chunk (default: the tour's ``chunk_frames``); only one chunk is held at a
            time, so this bounds the encoder's memory.
        device: where to run (default: the model's device); chunks are moved there one by one.

    Returns:
        :class:`FloorPrediction` with (H, W) maps on the CPU, (H, W) = ``tour.map_size``.
    """
    mapper = _mapper(model)
    device = torch.device(device) if device is not None else _model_device(mapper)
    chunks = _ChunksOn(tour.chunks(chunk_frames), device)
    out = mapper.infer_tour(
        chunks, tour.map_size, tour.intrinsics.to(device), tour.world_shift[None].to(device)
    )
    return FloorPrediction(out.logits.argmax(1)[0].cpu(), out.observed[0].cpu())


def write_prediction(output_dir: str | Path, env: str, semmap: Tensor, observed: Tensor) -> Path:
    """Write ``{output_dir}/semmap/{env}.h5``: ``semmap`` (H, W) uint8 and ``observed_map`` (H, W) bool,
    atomically (a temporary file renamed into place once complete)."""
    if semmap.ndim != 2 or semmap.shape != observed.shape:
        raise ValueError(
            f"semmap and observed must be one (H, W) map each, got {tuple(semmap.shape)} and "
            f"{tuple(observed.shape)}."
        )
    labels = semmap.cpu().numpy()
    if labels.size and (labels.min() < 0 or labels.max() > np.iinfo(np.uint8).max):
        raise ValueError(f"labels of {env} lie in [{labels.min()}, {labels.max()}]; uint8 holds 0..255.")
    path = Path(output_dir) / PREDICTIONS_DIR / f"{env}.h5"
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        for field, value in zip(PREDICTION, (labels, observed.cpu().numpy()), strict=True):
            f.create_dataset(field.key, data=field.stored(value))
    return path


def write_floor_image(
    output_dir: str | Path, env: str, semmap: Tensor, target: Tensor, observed: Tensor
) -> Path:
    """Write ``{output_dir}/semmap/{env}.png``: prediction | ground truth | observed (SMNet palette) of a
    whole floor, (H, W) label maps and the (H, W) bool ground-truth observed mask, at about one pixel per
    cell or more."""
    dpi = min(max(100, math.ceil(semmap.shape[-1] / 2.5)), 400)  # 3-inch panels: Wm cells on >= Wm pixels
    return save_map_panel(
        Path(output_dir) / PREDICTIONS_DIR / f"{env}.png", semmap, target, observed, title=env, dpi=dpi
    )


def _check_resolution(mapper: nn.Module, tours: Sequence[FloorTour]) -> None:
    model_res = getattr(getattr(mapper, "projector", None), "resolution", None)
    data_res = getattr(tours, "resolution", None)
    if model_res is not None and data_res is not None and not math.isclose(model_res, data_res, rel_tol=1e-6):
        raise ValueError(
            f"the model maps at {model_res} m per cell but the floor maps of the tours are at {data_res} m "
            "(data.resolution); evaluate on data at the resolution the model was trained with."
        )


def _check_output_dir(output_dir: Path, tours: Sequence[FloorTour]) -> None:
    root = getattr(tours, "root", None)
    if root is not None and Path(root).resolve() == output_dir.resolve():
        raise ValueError(
            f"output_dir {output_dir} is the dataset folder: the predictions would overwrite the ground "
            f"truth in {Path(root) / PREDICTIONS_DIR}; choose another output_dir."
        )


def evaluate_tours(
    model: nn.Module,
    tours: Sequence[FloorTour],
    output_dir: str | Path | None = None,
    exclude_labels: Sequence[int] = (),
    chunk_frames: int | None = None,
    device: str | torch.device | None = None,
    num_classes: int = NUM_CLASSES,
    class_names: Sequence[str] = CLASS_NAMES,
    console: Console | None = None,
) -> dict[str, Any]:
    """Whole-floor evaluation of ``model`` on ``tours`` (see the module docstring for the protocol).

    Args:
        model: a Trans4Map or Trans4MapTask; it is put in eval mode (and back afterwards) and run
            without gradients. Its resolution must match ``tours.resolution`` when both are known.
        tours: e.g. :class:`~t4m.data.tours.WholeFloorTours`; any sequence of
            :class:`~t4m.data.tours.FloorTour`.
        output_dir: where to write ``semmap/{env}.h5``, ``metrics.json`` and ``metrics.md``; None writes
            nothing.
        exclude_labels: labels left out of every mean (Replica: ``[5]``).
        chunk_frames: frames per streamed chunk (default: each tour's).
        device: where to run (default: the model's device); the model is not moved.
        num_classes, class_names: the label set (13 SMNet labels).
        console: prints one line per scene when given.

    Returns:
        The :meth:`MapMetrics.compute <t4m.metrics.MapMetrics.compute>` entries (``acc``, ``mrecall``,
        ``mprecision``, ``miou``, per-class ``iou`` / ``recall`` / ``precision`` (C,), ``confusion``) over
        all scenes, plus ``mbf1`` and per-class ``bf1``, ``bf1_precision``, ``bf1_recall`` (C,) of
        :class:`~t4m.metrics.BoundaryF1`, ``scenes`` ``{env: {"frames", "acc", "miou", "mbf1",
        "seconds"}}`` (Python numbers) and ``exclude_labels`` (tuple).

    Raises:
        ValueError: no tours, mismatched resolution, labels outside the label set (naming the scene).
    """
    if len(tours) == 0:
        raise ValueError("evaluate_tours needs at least one tour.")
    mapper = _mapper(model)
    _check_resolution(mapper, tours)
    exclude = tuple(sorted({int(label) for label in exclude_labels}))
    out_dir = Path(output_dir) if output_dir is not None else None
    if out_dir is not None:
        _check_output_dir(out_dir, tours)
    run_device = torch.device(device) if device is not None else _model_device(mapper)
    totals = (MapMetrics(num_classes, exclude, class_names), BoundaryF1(num_classes, exclude))
    scenes: dict[str, dict[str, float]] = {}
    was_training = mapper.training
    mapper.eval()
    try:
        for tour in tours:
            start = time.perf_counter()
            with torch.no_grad():
                pred = predict_tour(mapper, tour, chunk_frames, run_device)
            scene = (MapMetrics(num_classes, exclude, class_names), BoundaryF1(num_classes, exclude))
            target, observed = tour.semmap, tour.observed
            try:
                for metric in (*scene, *totals):  # the scene's and the summed counts (contours are cheap)
                    metric.update(pred.semmap[None], target[None], observed[None])
            except ValueError as err:
                raise ValueError(f"scene {tour.env} (ground truth {tour.files['semmap']}): {err}") from err
            if out_dir is not None:
                write_prediction(out_dir, tour.env, pred.semmap, pred.observed)
                write_floor_image(out_dir, tour.env, pred.semmap, target, observed)
            values = {**scene[0].compute(), "mbf1": scene[1].compute()["mbf1"]}
            scenes[tour.env] = {
                "frames": tour.num_frames,
                **{key: float(values[key]) for key in SCENE_KEYS},
                "seconds": time.perf_counter() - start,
            }
            if console is not None:
                console.print(
                    f"{tour.env}: {tour.num_frames} frames, map {tour.map_size[0]}x{tour.map_size[1]}, "
                    + format_scores(scenes[tour.env], SCENE_KEYS)
                    + f" ({scenes[tour.env]['seconds']:.1f} s)"
                )
    finally:
        mapper.train(was_training)
    boundary = totals[1].compute()
    results: dict[str, Any] = {
        **totals[0].compute(),
        "mbf1": boundary["mbf1"],
        "bf1": boundary["bf1"],
        "bf1_precision": boundary["precision"],
        "bf1_recall": boundary["recall"],
        "scenes": scenes,
        "exclude_labels": exclude,
    }
    if out_dir is not None:
        write_reports(out_dir, results, class_names)
    return results


def write_reports(
    output_dir: str | Path, results: Mapping[str, Any], class_names: Sequence[str] = CLASS_NAMES
) -> None:
    """Write ``metrics.json`` (:func:`flatten_floor_metrics`), ``metrics.md``
    (:func:`t4m.reporting.format_floor_markdown`) and ``metrics.csv``
    (:func:`t4m.reporting.format_metrics_csv`) in ``output_dir``, each atomically."""
    out = Path(output_dir)
    atomic_write_text(out / "metrics.json", json.dumps(flatten_floor_metrics(results, class_names), indent=2))
    atomic_write_text(out / "metrics.md", format_floor_markdown(results, class_names))
    write_metrics_csv(out, results, class_names)


def write_metrics_csv(
    output_dir: str | Path,
    results: Mapping[str, Any],
    class_names: Sequence[str] = CLASS_NAMES,
    exclude_labels: Sequence[int] | None = None,
) -> Path:
    """Write :func:`t4m.reporting.format_metrics_csv` to ``{output_dir}/metrics.csv`` (atomically);
    returns the path."""
    path = Path(output_dir) / CSV_FILE
    atomic_write_text(path, format_metrics_csv(results, class_names, exclude_labels))
    return path


def flatten_floor_metrics(
    results: Mapping[str, Any], class_names: Sequence[str] = CLASS_NAMES
) -> dict[str, float]:
    """Flat ``{key: float}`` of :func:`evaluate_tours` results (fractions, NaN kept).

    The keys of :func:`t4m.metrics.flatten_metrics` plus ``mbf1``, ``bf1/<class>`` (classes 1..C-1) and
    ``scenes/<env>/<acc|miou|mbf1>``.
    """
    flat = flatten_metrics(results, class_names=class_names)
    flat["mbf1"] = float(results["mbf1"])
    bf1 = results["bf1"].tolist()
    flat.update({f"bf1/{name}": float(bf1[label]) for label, name in enumerate(class_names) if label > 0})
    for env, scene in results.get("scenes", {}).items():
        flat.update({f"scenes/{env}/{key}": float(scene[key]) for key in SCENE_KEYS})
    return flat
