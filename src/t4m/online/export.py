"""Export of a trained Trans4Map as the graphs an online mapper runs, for a fixed image and map size.

- ``encoder``: one frame's image (1, 3, H, W) uint8 (and depth (1, H, W) metres for RGB-D encoders) ->
  egocentric features (1, C, h, w), and for a model with a depth head (``model.depth=predicted``) the depth
  (1, H, W) metres it predicts, which the step graph then takes as its depth.
- ``step``: one frame's features, depth, pose, intrinsics and the map's world shift, and the forward
  directions' map states -> the indices of the cells the frame observes, their features, their new states,
  and those cells as a (1, Hm, Wm) mask. The projection (max-height, or the soft one summed over the whole
  map by :func:`~t4m.geometry.soft_cells`) and the memory update of :class:`~t4m.online.OnlineMapper`: the
  observed cells are gathered (ONNX NonZero, Gather) and only they run the update rule. The runtime writes
  their new states into its own (in place); the other cells keep theirs (the masked recurrence). A graph
  that scattered them back itself would copy every state, the whole map, at each frame.
- ``update_backward`` (bidirectional memories only): the backward directions' update of the cells a kept
  frame observes, from their features and states, which the runtime runs over its window of kept frames,
  last frame first, from zero states; the frames' projections are not computed again.
- ``decoder``: every direction's states on a box of cells (h, w, hidden), any box of the map -> the
  memory's head and the map decoder -> logits (1, num_classes, h, w). A runtime decodes only the box around
  the cells that changed, grown twice by ``reach`` cells (the cells a cell's logits read; the outer ring
  only feeds the inner one), as :class:`~t4m.online.OnlineMapper` does.

``mapper.json`` beside them lists the graphs' inputs and outputs, the map's resolution and the window, for a
runtime that does not import t4m (``examples/run_exported_mapper.py``).
"""

from __future__ import annotations

import copy
import json
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.export import Dim

from t4m.geometry import MapProjector, SoftProjector, project_to_map, soft_cells
from t4m.models.fft_conv import MIN_FFT_KERNEL, FFTConv2d
from t4m.models.memory.base import AllocentricMemory
from t4m.models.memory.rules import Direction
from t4m.models.memory.sampling import pixel_to_grid
from t4m.models.trans4map import Trans4Map
from t4m.online.mapper import WINDOW, decode_reach

__all__ = ["DecoderGraph", "EncoderGraph", "ExportFormat", "StepGraph", "UpdateGraph", "export_mapper"]

ExportFormat = Literal["onnx", "torch-export"]

ONNX_OPSET: int = 18
"""ONNX opset of the exported graphs (18: ScatterElements with max reduction, the max-height winners)."""

MANIFEST: str = "mapper.json"
"""The exported folder's description of its graphs."""


def _state_names(directions: Sequence[Direction], reverse: bool | None) -> list[str]:
    """Names ``state_{d}_{k}`` of the k-th state of direction d, for the directions of one time direction
    (``reverse``) or all (None)."""
    return [
        f"state_{d}_{k}"
        for d, direction in enumerate(directions)
        if reverse is None or direction.reverse == reverse
        for k in range(direction.rule.num_states)
    ]


class EncoderGraph(nn.Module):
    """One frame -> egocentric features: rgb (1, 3, H, W) uint8 [, depth (1, H, W) metres] -> (1, C, h, w),
    and with a depth head (features, its depth (1, H, W) metres)."""

    def __init__(self, model: Trans4Map) -> None:
        super().__init__()
        self.model = model

    def forward(self, rgb: Tensor, depth: Tensor | None = None) -> Tensor | tuple[Tensor, Tensor]:
        features = self.model.encode(rgb[:, None], None if depth is None else depth[:, None])
        if self.model.depth_head is None:
            return features[:, 0]
        return features[:, 0], self.model.predict_depth(features, tuple(rgb.shape[-2:]))[:, 0]


class UpdateGraph(nn.Module):
    """The memory update of N observed cells in the directions of one time direction (``reverse``): their
    features (N, C) and states ((N, hidden) each, in the order of the directions' states) -> new states."""

    def __init__(self, model: Trans4Map, reverse: bool) -> None:
        super().__init__()
        self.memory = model.memory
        self.reverse = reverse

    def forward(self, x: Tensor, *states: Tensor) -> tuple[Tensor, ...]:
        new: list[Tensor] = []
        remaining = list(states)
        for direction in self.memory.directions():
            if direction.reverse != self.reverse:
                continue
            count = direction.rule.num_states
            old, remaining = remaining[:count], remaining[count:]
            new += direction.rule.step(x, old)
        return tuple(new)


class StepGraph(nn.Module):
    """One frame's projection and the forward directions' update of the cells it observes, on a fixed map.

    Args:
        model: the Trans4Map (a max-height or soft projector and a memory of masked recurrences).
        map_size: (Hm, Wm) cells.
        image_size: (H, W) pixels of the frames.
    """

    def __init__(self, model: Trans4Map, map_size: tuple[int, int], image_size: tuple[int, int]) -> None:
        super().__init__()
        self.update = UpdateGraph(model, reverse=False)
        self.projector = model.projector
        self.map_size = map_size
        self.image_size = image_size

    def forward(
        self,
        features: Tensor,
        depth: Tensor,
        pose: Tensor,
        intrinsics: Tensor,
        world_shift: Tensor,
        *states: Tensor,
    ) -> tuple[Tensor, ...]:
        """features (1, C, h, w), depth (1, H, W) metres, pose (1, 4, 4), intrinsics (3, 3), world_shift
        (1, 3) metres, the forward directions' states ((Hm * Wm, hidden) each) -> the (N,) int64 indices of
        the N cells the frame observes (into the states' rows), their features (N, C), their new states
        ((N, hidden) each, in the order of the states), then the observed cells (1, Hm, Wm) bool."""
        seen, features_of = self._project(features, depth, pose, intrinsics, world_shift)
        cells = torch.nonzero(seen).squeeze(1)  # (N,) the observed cells: only they run the update rule
        x = features_of(cells)
        new = self.update(x, *(state[cells] for state in states))
        return (cells, x, *new, seen.view(1, *self.map_size))

    def _project(
        self, features: Tensor, depth: Tensor, pose: Tensor, intrinsics: Tensor, world_shift: Tensor
    ) -> tuple[Tensor, Callable[[Tensor], Tensor]]:
        """(Hm * Wm,) bool the cells the frame observes, and the reader of the (N, C) features of N of them
        (cell indices (N,))."""
        projector = self.projector
        if isinstance(projector, SoftProjector):
            cells, observed = soft_cells(
                features, depth, intrinsics, pose, world_shift, self.map_size, projector.rule
            )
            return observed[0], lambda index: cells[0][index]
        winners = project_to_map(
            depth[:, None],
            intrinsics,
            pose[:, None],
            world_shift,
            self.map_size,
            projector.resolution,
            projector.ceiling_margin,
            projector.camera,
        ).indices[0, 0]  # (Hm * Wm,)

        def read(index: Tensor) -> Tensor:
            # grid_sample reads what sample_pixels reads (bilinear, align_corners=True); the graph uses it
            # because ONNX has no weighted embedding_bag
            grid = pixel_to_grid(winners[index], self.image_size, features.dtype)
            return F.grid_sample(features, grid[None, None], mode="bilinear", align_corners=True)[0, :, 0].T

        return winners >= 0, read


class DecoderGraph(nn.Module):
    """Every direction's states on a box of h x w cells ((h, w, hidden) each, forward directions first as the
    memory lists them) -> logits (1, num_classes, h, w); h and w are dynamic in the exported graph.

    Args:
        model: the Trans4Map.
        tiles: convolve the large kernels that training convolves by FFT by the same tiles with real DFT
            matrix products (:func:`~t4m.models.fft_conv.dft_conv2d`: ONNX Runtime has no FFT convolution,
            and the exporters trace no complex tensors); False: every convolution direct.
    """

    def __init__(self, model: Trans4Map, tiles: bool = True) -> None:
        super().__init__()
        self.memory = model.memory
        self.decoder = copy.deepcopy(model.decoder)
        for module in self.decoder.modules():
            if isinstance(module, FFTConv2d):
                large = tiles and module.fft_capable and module.kernel_size[0] >= MIN_FFT_KERNEL
                module.algorithm = "dft" if large else "direct"

    def forward(self, *states: Tensor) -> Tensor:
        size = (states[0].shape[0], states[0].shape[1])
        directions = self.memory.directions()
        grouped, remaining = [], [state.reshape(-1, state.shape[-1]) for state in states]
        for direction in directions:
            grouped.append(tuple(remaining[: direction.rule.num_states]))
            remaining = remaining[direction.rule.num_states :]
        return self.decoder(self.memory.finish(directions, grouped, 1, size))


def _check_exportable(model: Trans4Map) -> None:
    if not isinstance(model, Trans4Map):
        raise TypeError(f"export takes a t4m Trans4Map, got {type(model).__name__}")
    if not isinstance(model.projector, MapProjector | SoftProjector):
        raise ValueError(
            f"export writes the max-height or the soft projection, got a {type(model.projector).__name__}"
        )
    if not isinstance(model.memory, AllocentricMemory):
        raise ValueError(f"export needs a memory of masked recurrences, got {type(model.memory).__name__}")


def _write(
    module: nn.Module,
    args: tuple[Tensor, ...],
    names: tuple[list[str], list[str]],
    path: Path,
    fmt: ExportFormat,
    dynamic: tuple | None = None,
) -> Path:
    """Export ``module`` called on ``args`` to ``path`` (``.onnx`` or ``.pt2``, named inputs/outputs;
    ``dynamic``: the dynamic dimensions of ``forward``'s parameters, as ``torch.export`` takes them: per
    parameter a dict {dim: Dim}, a ``*states`` parameter's as one tuple of them)."""
    module = module.eval()
    if fmt == "onnx":
        target = path.with_suffix(".onnx")
        with warnings.catch_warnings():
            # the decoder's states share the box's dims h and w: the exporter names them once and says so
            warnings.filterwarnings("ignore", message=r"# The axis name: \w+ will not be used")
            torch.onnx.export(
                module,
                args,
                target,
                input_names=names[0],
                output_names=names[1],
                opset_version=ONNX_OPSET,
                dynamic_shapes=dynamic,
                dynamo=True,
                external_data=False,
                verbose=False,
            )
        return target
    target = path.with_suffix(".pt2")
    torch.export.save(torch.export.export(module, args, dynamic_shapes=dynamic), target)
    return target


@torch.no_grad()
def export_mapper(
    model: Trans4Map,
    out_dir: str | Path,
    image_size: Sequence[int],
    map_size: Sequence[int],
    fmt: ExportFormat = "onnx",
    window: int = WINDOW,
) -> Path:
    """Write the encoder, step(s) and decoder graphs of ``model`` and their ``mapper.json`` to ``out_dir``.

    Args:
        model: a Trans4Map (max-height or soft projection; sensor depth or a depth head).
        out_dir: folder to write (created).
        image_size: (H, W) pixels of the frames the graphs take.
        map_size: (Hm, Wm) cells of the map they update.
        fmt: ``"onnx"`` (``.onnx`` files, opset :data:`ONNX_OPSET`; needs the ``t4m[export]`` extra) or
            ``"torch-export"`` (``torch.export`` programs, ``.pt2``).
        window: frames the backward direction reads (written to ``mapper.json`` for the runtime).

    Returns:
        The path of ``mapper.json``.
    """
    _check_exportable(model)
    if fmt not in ("onnx", "torch-export"):
        raise ValueError(f"format must be 'onnx' or 'torch-export', got {fmt!r}")
    image = (int(image_size[0]), int(image_size[1]))
    size = (int(map_size[0]), int(map_size[1]))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model = model.eval()
    device = next(model.parameters()).device
    directions = model.memory.directions()
    rgb = torch.zeros(1, 3, *image, dtype=torch.uint8, device=device)
    depth = torch.ones(1, *image, device=device)
    encoder_inputs = (rgb, depth) if model.uses_depth else (rgb,)
    encoded = EncoderGraph(model)(*encoder_inputs)
    predicted = model.depth_head is not None
    features = encoded[0] if predicted else encoded
    geometry = (
        features,
        depth,
        torch.eye(4, device=device)[None],
        torch.eye(3, device=device),
        torch.zeros(1, 3, device=device),
    )
    geometry_names = ["features", "depth", "pose", "intrinsics", "world_shift"]
    rows = size[0] * size[1]
    graphs: dict[str, dict[str, object]] = {}

    def add(
        name: str,
        module: nn.Module,
        args: tuple[Tensor, ...],
        inputs: list[str],
        outputs: list[str],
        dynamic: tuple | None = None,
    ) -> None:
        path = _write(module, args, (inputs, outputs), out / name, fmt, dynamic)
        graphs[name] = {"file": path.name, "inputs": inputs, "outputs": outputs}

    encoder_outputs = ["features", "depth"] if predicted else ["features"]
    add(
        "encoder",
        EncoderGraph(model),
        encoder_inputs,
        ["rgb", "depth"][: len(encoder_inputs)],
        encoder_outputs,
    )
    hidden = model.memory.hidden_size
    names = _state_names(directions, reverse=False)
    states = tuple(torch.zeros(rows, hidden, device=device) for _ in names)
    outputs = ["cells", "cell_features", *(f"new_{n}" for n in names), "seen"]
    add("step", StepGraph(model, size, image), (*geometry, *states), geometry_names + names, outputs)
    names = _state_names(directions, reverse=True)
    if names:
        observed = min(rows, 8)  # an example number of observed cells, dynamic in the graph
        x = torch.zeros(observed, features.shape[1], device=device)
        states = tuple(torch.zeros(observed, hidden, device=device) for _ in names)
        cells = {0: Dim("cells", min=1, max=rows)}
        add(
            "update_backward",
            UpdateGraph(model, reverse=True),
            (x, *states),
            ["cell_features", *names],
            [f"new_{n}" for n in names],
            (cells, tuple(cells for _ in names)),
        )
    all_states = _state_names(directions, None)
    zeros = tuple(torch.zeros(*size, hidden, device=device) for _ in all_states)
    box = {0: Dim("h", min=1, max=size[0]), 1: Dim("w", min=1, max=size[1])}
    # torch.export's guard check cannot prove the DFT tiling's bounds for every box (h <= 18 * ceil(h / 18)):
    # its programs convolve directly, as PyTorch would
    decoder = DecoderGraph(model, tiles=fmt == "onnx")
    add("decoder", decoder, zeros, all_states, ["logits"], (tuple(box for _ in all_states),))
    manifest = {
        "format": fmt,
        "image_size": list(image),
        "map_size": list(size),
        "resolution": model.projector.resolution,
        "camera": model.projector.camera,
        "depth": "predicted" if predicted else "sensor",
        "hidden_size": hidden,
        "window": window,
        "reach": decode_reach(model),
        "states": all_states,
        "graphs": graphs,
    }
    path = out / MANIFEST
    path.write_text(json.dumps(manifest, indent=2) + "\n")
    return path
