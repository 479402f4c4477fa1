"""Run a mapper exported by ``t4m-export ... --format onnx`` on a recorded sequence, without t4m.

Needs numpy, onnxruntime and h5py only. The sequence is a crop file of the SMNet layout (what
``t4m-data build`` writes for the procedural world: ``rgb`` (T, H, W, 3) uint8, ``depth`` (T, H, W) z-depth
divided by Habitat's 10 m,
Habitat sensor states ``sensor_positions`` (T, 3) / ``sensor_rotations`` (T, 4) quaternions x, y, z, w,
``intrinsics`` (3, 3) and ``map_world_shift`` (3,)):

    python examples/run_exported_mapper.py EXPORTED_DIR CROP.h5 --out map.npy
"""

from __future__ import annotations

import argparse
import json
import time
from collections import deque
from pathlib import Path

import numpy as np

HABITAT_MAX_DEPTH = 10.0
"""Metres of stored depth 1.0 (SMNet's files store depth / 10 m)."""


class ExportedMapper:
    """The online mapper of an exported folder: the forward states carried from frame to frame, the backward
    direction (bidirectional memories) run over the ``window`` most recent frames at :meth:`map`, for the
    cells that the frames entering and leaving the window since its last call see (the others' backward
    states are unchanged), which then decodes only the box of cells whose states changed (grown by the
    decoder's reach)."""

    def __init__(self, folder: str | Path, window: int | None = None) -> None:
        import onnxruntime

        self.folder = Path(folder)
        self.manifest = json.loads((self.folder / "mapper.json").read_text())
        if self.manifest["format"] != "onnx":
            raise ValueError(
                f"{self.folder} holds {self.manifest['format']} graphs; export with --format onnx"
            )
        # the graphs run one after another on the same cores: a session whose threads kept spinning after
        # its run (onnxruntime's default) would take them from the next one
        options = onnxruntime.SessionOptions()
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        self.sessions = {
            name: onnxruntime.InferenceSession(
                str(self.folder / graph["file"]), options, providers=["CPUExecutionProvider"]
            )
            for name, graph in self.manifest["graphs"].items()
        }
        self.window = int(window or self.manifest["window"])

    def reset(self, world_shift: np.ndarray) -> None:
        """A new map whose cell (0, 0) is at world ``world_shift`` (3,) metres."""
        self.world_shift = np.asarray(world_shift, np.float32).reshape(1, 3)
        self.states = self._zeros(self.manifest["graphs"]["step"]["inputs"][5:])
        self.observed = np.zeros((1, *self.manifest["map_size"]), bool)
        # per kept frame: its observed cells (N,), their features (N, C) and its (Hm, Wm) mask
        self.frames: deque = deque(maxlen=self.window if "update_backward" in self.sessions else 0)
        self.logits: np.ndarray | None = None  # the last map(), fresh until the next frame
        self.fresh = False
        self.changed = np.zeros(self.manifest["map_size"], bool)  # cells whose states changed since map()
        self.backward: dict[str, np.ndarray] | None = None  # the backward states of the last map()

    def _zeros(self, names: list[str]) -> dict[str, np.ndarray]:
        """Zero states (Hm * Wm, hidden) float32 of ``names``: cells no frame has updated."""
        rows = self.manifest["map_size"][0] * self.manifest["map_size"][1]
        return {n: np.zeros((rows, self.manifest["hidden_size"]), np.float32) for n in names}

    def step(
        self, rgb: np.ndarray, depth: np.ndarray | None, pose: np.ndarray, intrinsics: np.ndarray
    ) -> None:
        """Add one frame: rgb (3, H, W) uint8, depth (H, W) metres (None, or ignored, where the model
        predicts its depth: ``mapper.json``'s ``depth`` is ``predicted``), pose (4, 4) OpenCV
        camera-to-world, intrinsics (3, 3) pixels."""
        encoder = self.manifest["graphs"]["encoder"]
        inputs = {"rgb": rgb[None]}
        if "depth" in encoder["inputs"]:
            inputs["depth"] = depth[None].astype(np.float32)
        outputs = self.sessions["encoder"].run(None, inputs)
        features = outputs[0]
        depth = outputs[1] if "depth" in encoder["outputs"] else depth[None].astype(np.float32)
        geometry = (depth, pose[None].astype(np.float32), intrinsics.astype(np.float32))
        spec = self.manifest["graphs"]["step"]
        names = spec["inputs"][5:]
        feeds = dict(zip(spec["inputs"][:5], (features, *geometry, self.world_shift), strict=True))
        feeds.update({n: self.states[n] for n in names})
        cells, cell_features, *new, seen = self.sessions["step"].run(spec["outputs"], feeds)
        for name, rows in zip(names, new, strict=True):
            self.states[name][cells] = rows  # the observed cells' new states, in place
        self.observed |= seen
        self.changed |= seen[0]
        if self.frames.maxlen and len(self.frames) == self.frames.maxlen:
            self.changed |= self.frames[0][2]  # leaves the window: its cells' backward chains change
        self.frames.append((cells, cell_features, seen[0]))
        self.fresh = False

    def map(self) -> tuple[np.ndarray, np.ndarray]:
        """logits (1, num_classes, Hm, Wm) and observed (1, Hm, Wm) of the frames so far."""
        if self.fresh:
            return self.logits.copy(), self.observed.copy()
        states = dict(self.states)
        if "update_backward" in self.sessions:
            spec = self.manifest["graphs"]["update_backward"]
            names = spec["inputs"][1:]
            if self.backward is None:
                self.backward, stale = self._zeros(names), None
            else:  # only the changed cells' chains run again, from zero states; the others' stay as they are
                stale = self.changed.reshape(-1)
                for name in names:
                    self.backward[name][stale] = 0.0
            backward = self.backward
            for cells, cell_features, _ in reversed(self.frames):
                if stale is not None:
                    keep = stale[cells]
                    cells, cell_features = cells[keep], cell_features[keep]
                if not len(cells):
                    continue
                feeds = {"cell_features": cell_features, **{n: backward[n][cells] for n in names}}
                new = self.sessions["update_backward"].run(spec["outputs"], feeds)
                for name, rows in zip(names, new, strict=True):
                    backward[name][cells] = rows
            states.update(backward)
        if self.manifest["reach"] is None:
            height, width = self.manifest["map_size"]
            self.logits = self._decode(states, (0, height, 0, width))
        elif self.logits is None:  # the unseen map's scores, then the seen cells' box decoded
            self.logits = self._blank_logits()
            self._decode_part(states, self.observed[0])
        elif self.changed.any():
            self._decode_part(states, self.changed)
        self.changed[:], self.fresh = False, True
        return self.logits.copy(), self.observed.copy()

    def _decode_part(self, states: dict, changed: np.ndarray) -> None:
        """Decode into :attr:`logits` the box around the ``changed`` (Hm, Wm) cells grown by ``reach``, from
        the states of that box grown by ``reach`` once more."""
        rows, cols = np.flatnonzero(changed.any(axis=1)), np.flatnonzero(changed.any(axis=0))
        wanted = self._grow((rows[0], rows[-1] + 1, cols[0], cols[-1] + 1))
        read = self._grow(wanted)
        part = self._decode(states, read)
        top, bottom, left, right = wanted
        self.logits[..., top:bottom, left:right] = part[
            ..., top - read[0] : bottom - read[0], left - read[2] : right - read[2]
        ]

    def _blank_logits(self) -> np.ndarray:
        """logits (1, num_classes, Hm, Wm) of the map before any frame, from a decode of a blank box of
        2 reach + 1 cells a side: on zero states a cell's scores depend only on its distances to the map's
        edges, clipped at reach."""
        (height, width), reach = self.manifest["map_size"], self.manifest["reach"]
        small = (min(height, 2 * reach + 1), min(width, 2 * reach + 1))
        feeds = {
            n: np.zeros((*small, self.manifest["hidden_size"]), np.float32) for n in self.manifest["states"]
        }
        (logits,) = self.sessions["decoder"].run(None, feeds)
        return logits[:, :, edge_index(height, reach)][:, :, :, edge_index(width, reach)]

    def _grow(self, box: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
        """(top, bottom, left, right) cells, ends exclusive, grown by the decoder's reach, in the map."""
        (height, width), by = self.manifest["map_size"], self.manifest["reach"]
        top, bottom, left, right = box
        return max(top - by, 0), min(bottom + by, height), max(left - by, 0), min(right + by, width)

    def _decode(self, states: dict, box: tuple[int, int, int, int]) -> np.ndarray:
        """logits (1, num_classes, h, w) of the box (top, bottom, left, right) of cells, from its states (the
        decoder's zero padding at the box's edges reaches ``reach`` cells in: :meth:`map` keeps those
        of a box grown by it)."""
        height, width = self.manifest["map_size"]
        top, bottom, left, right = box
        feeds = {
            n: np.ascontiguousarray(states[n].reshape(height, width, -1)[top:bottom, left:right])
            for n in self.manifest["states"]
        }
        (logits,) = self.sessions["decoder"].run(None, feeds)
        return logits


def edge_index(size: int, reach: int) -> np.ndarray:
    """For each cell along a side of ``size`` cells, the cell of a side of min(size, 2 reach + 1) cells at the
    same distances to the edges clipped at ``reach`` (the middle one for the interior)."""
    if size <= 2 * reach + 1:
        return np.arange(size)
    return np.concatenate(
        (np.arange(reach), np.full(size - 2 * reach, reach), np.arange(reach + 1, 2 * reach + 1))
    )


def camera_to_world(position: np.ndarray, quaternion: np.ndarray) -> np.ndarray:
    """(4, 4) OpenCV camera-to-world matrix of a Habitat sensor state (position (3,) metres, quaternion
    (x, y, z, w) of an OpenGL-style camera): ``[[R(q), p], [0, 1]] @ diag(1, -1, -1, 1)``."""
    x, y, z, w = np.asarray(quaternion, np.float64) / np.linalg.norm(quaternion)
    rotation = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rotation, position
    return pose @ np.diag([1.0, -1.0, -1.0, 1.0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("exported", type=Path, help="folder t4m-export wrote (--format onnx)")
    parser.add_argument("crop", type=Path, help="a crop file (.h5) of the SMNet layout")
    parser.add_argument("--out", type=Path, default=None, help="write the labels (Hm, Wm) int, -1 unobserved")
    args = parser.parse_args()
    import h5py

    with h5py.File(args.crop, "r") as crop:
        rgb, depth = crop["rgb"][()], crop["depth"][()] * HABITAT_MAX_DEPTH
        positions, rotations = crop["sensor_positions"][()], crop["sensor_rotations"][()]
        intrinsics, world_shift = crop["intrinsics"][()], crop["map_world_shift"][()]
    mapper = ExportedMapper(args.exported)
    if list(rgb.shape[1:3]) != mapper.manifest["image_size"]:
        raise SystemExit(
            f"the crop's frames are {rgb.shape[1:3]}, the graphs take {mapper.manifest['image_size']}"
        )
    mapper.reset(world_shift)
    start = time.perf_counter()
    for t in range(len(rgb)):
        mapper.step(
            rgb[t].transpose(2, 0, 1), depth[t], camera_to_world(positions[t], rotations[t]), intrinsics
        )
    stepped = time.perf_counter()
    logits, observed = mapper.map()
    done = time.perf_counter()
    labels = np.where(observed[0], logits[0].argmax(axis=0), -1)
    print(
        f"{len(rgb)} frames at {len(rgb) / (stepped - start):.1f} frames/s, map() {done - stepped:.3f} s, "
        f"{int(observed.sum())} cells observed"
    )
    if args.out is not None:
        np.save(args.out, labels)


if __name__ == "__main__":
    main()
