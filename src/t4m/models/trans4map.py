"""The one-stage model: egocentric frames -> encoder -> projection -> memory -> decoder -> map logits."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple

import torch
from torch import Tensor, nn

from t4m.constants import (
    CEILING_MARGIN,
    DEPTH_MEAN,
    DEPTH_STD,
    EGO_CHANNELS,
    HABITAT_MAX_DEPTH,
    HIDDEN_SIZE,
    IMAGENET_MEAN,
    IMAGENET_STD,
    NUM_CLASSES,
)
from t4m.geometry import MapProjector, SoftProjector, check_dim_match, check_shape, project_to_map
from t4m.models.decoder import MapDecoder
from t4m.models.depth import build_depth_head
from t4m.models.encoder import build_encoder
from t4m.models.grad_strides import match_gradient_strides
from t4m.models.memory import build_memory
from t4m.models.memory.base import MemoryPlan
from t4m.models.memory.sampling import Entries
from t4m.models.memory.stream import MemoryChunk, stream_memory

Projector = MapProjector | SoftProjector
"""The projections a Trans4Map maps with: the published max-height winners, or the differentiable soft
splat."""


class Trans4MapOutput(NamedTuple):
    """Output of :class:`Trans4Map`.

    Attributes:
        logits: (B, num_classes, Hm, Wm) unnormalised class scores per map cell.
        observed: (B, Hm, Wm) bool, some frame sees the cell (losses and metrics use observed cells only).
        depth: (B, T, H, W) metres, the depth the model predicted and mapped with (``model.depth=predicted``);
            None where it maps with the given depth.
    """

    logits: Tensor
    observed: Tensor
    depth: Tensor | None = None


class _Projected(NamedTuple):
    """What :meth:`Trans4Map` finds of the geometry: observed (B, Hm, Wm), the memory's plan (its observed
    entries and step rows; None for a memory of winners only) and the max-height winners (B, T, Hm * Wm),
    None for the soft projection."""

    observed: Tensor
    plan: MemoryPlan | None
    indices: Tensor | None = None


class FrameEncoder(nn.Module):
    """An egocentric encoder with t4m's input normalisation (the first stage of every mapping pipeline).

    Args:
        encoder: images (N, 3, H, W) normalised -> egocentric features (N, C, h, w) (``EgocentricEncoder``).
            An encoder whose ``modality`` attribute is ``"rgbd"`` is called as ``encoder(images, depth)`` with
            depth (N, 1, H, W) normalised by :meth:`normalize_depth`.
    """

    def __init__(self, encoder: nn.Module) -> None:
        super().__init__()
        self.encoder = encoder
        self.register_buffer("rgb_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("rgb_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        match_gradient_strides(self)  # 1x1 / depthwise conv gradients as DDP's buckets expect them

    def normalize(self, rgb: Tensor) -> Tensor:
        """(N, 3, H, W) uint8 or float in [0, 255] -> float: /255 then ImageNet mean/std per channel."""
        images = rgb if rgb.is_floating_point() else rgb.float()
        mean = self.rgb_mean.to(images.dtype)
        std = self.rgb_std.to(images.dtype)
        return (images / 255.0 - mean) / std

    @staticmethod
    def normalize_depth(depth: Tensor) -> Tensor:
        """(N, H, W) metres -> (N, 1, H, W): clamp(depth / 10 m, 0, 1), then mean 0.213, std 0.285."""
        return ((depth / HABITAT_MAX_DEPTH).clamp(0.0, 1.0) - DEPTH_MEAN)[:, None] / DEPTH_STD

    @property
    def uses_depth(self) -> bool:
        """Whether the encoder takes depth too (an RGB-D encoder, ``modality == "rgbd"``)."""
        return getattr(self.encoder, "modality", "rgb") == "rgbd"

    def encode(self, rgb: Tensor, depth: Tensor | None = None) -> Tensor:
        """Egocentric features of a batch of frame sequences.

        Args:
            rgb: (B, T, 3, H, W) uint8, or float in [0, 255].
            depth: (B, T, H, W) metres; needed by RGB-D encoders, ignored by RGB ones.

        Returns:
            (B, T, C, h, w) features (h, w: the encoder's output size, 1/4 of the image for Trans4Map).
        """
        batch, steps = rgb.shape[:2]
        images = self.normalize(rgb.flatten(0, 1))
        if self.uses_depth:
            if depth is None:
                raise ValueError(
                    "this model's encoder is RGB-D (modality='rgbd'): pass depth (B, T, H, W) too"
                )
            features = self.encoder(images, self.normalize_depth(depth.flatten(0, 1).to(images.dtype)))
        else:
            features = self.encoder(images)
        return features.view(batch, steps, *features.shape[1:])


class Trans4Map(FrameEncoder):
    """Trans4Map: encoder, online projection, allocentric memory and map decoder in one module.

    Args:
        encoder: images (N, 3, H, W) normalised -> egocentric features (N, C, h, w) (see
            :class:`FrameEncoder`).
        memory: a registered memory (``t4m.models.memory``): features (B, T, C, h, w) + winning pixels ->
            memory (B, M, Hm, Wm).
        decoder: memory (B, M, Hm, Wm) -> logits (B, num_classes, Hm, Wm) (:class:`MapDecoder`).
        projector: the map size, resolution and ceiling margin, and how pixels reach cells:
            :class:`t4m.geometry.MapProjector` (the paper's max-height winners, computed before the frames
            are encoded, no gradient) or :class:`t4m.geometry.SoftProjector` (the differentiable soft
            splat: the map loss reaches depth, pose and intrinsics).
        depth_head: a depth head (:mod:`t4m.models.depth`): the map is built from the depth it predicts
            from the encoder's features instead of the given depth (which then only supervises it, through
            :attr:`Trans4MapOutput.depth`); None maps with the given depth.
    """

    def __init__(
        self,
        encoder: nn.Module,
        memory: nn.Module,
        decoder: nn.Module,
        projector: Projector,
        depth_head: nn.Module | None = None,
    ) -> None:
        super().__init__(encoder)
        if isinstance(projector, SoftProjector) and not hasattr(memory, "plan"):
            raise ValueError(
                f"the soft projector needs a memory that reads any projection's entries (an "
                f"AllocentricMemory, with plan and accumulate); {type(memory).__name__} reads winners only: "
                "use model/projector=maxh"
            )
        if depth_head is not None and self.uses_depth:
            raise ValueError(
                "model.depth=predicted maps from RGB alone, but this encoder is RGB-D (modality='rgbd'): "
                "use model.modality=rgb, or model.depth=sensor"
            )
        self.memory = match_gradient_strides(memory)  # as the encoder's (FrameEncoder)
        self.decoder = match_gradient_strides(decoder)
        self.projector = projector
        self.depth_head = None if depth_head is None else match_gradient_strides(depth_head)

    @property
    def projects_after_encoding(self) -> bool:
        """Whether the projection needs the encoder's output (the soft splat reads the features' grid, a
        depth head predicts the depth); the max-height winners of given depth are found before it."""
        return isinstance(self.projector, SoftProjector) or self.depth_head is not None

    @property
    def map_size(self) -> tuple[int, int]:
        """(Hm, Wm) of the predicted map, in cells."""
        return tuple(self.projector.map_size)

    def forward(
        self,
        rgb: Tensor,
        depth: Tensor,
        pose: Tensor,
        intrinsics: Tensor,
        world_shift: Tensor,
        indices: Tensor | None = None,
    ) -> Trans4MapOutput:
        """Predict the top-down semantic map of a sequence of frames.

        Args:
            rgb: (B, T, 3, H, W) uint8, or float in [0, 255].
            depth: (B, T, H, W) z-depth in metres (0 = no depth); with a depth head, only its supervision.
            pose: (B, T, 4, 4) OpenCV camera-to-world matrices (metres).
            intrinsics: (3, 3) or (B, 3, 3) pinhole matrices in pixels.
            world_shift: (B, 3) metres, world [x, y, z] of map cell (0, 0) (y ignored).
            indices: optional precomputed (B, T, Hm * Wm) long winning pixel per cell (v * W + u, -1 none);
                when given, the max-height projector does not project depth/pose/intrinsics/world_shift
                again (ignored by the soft projector and with a depth head, which project what they see).

        Returns:
            :class:`Trans4MapOutput` with logits (B, num_classes, Hm, Wm), observed (B, Hm, Wm) bool and,
            with a depth head, the predicted depth (B, T, H, W) metres.

        Raises:
            ValueError: on malformed or mutually inconsistent shapes (the message names the tensors).
        """
        sizes = check_shape(rgb, ("B", "T", 3, "H", "W"), "rgb", hint="a sequence of T RGB frames per sample")
        height, width = sizes["H"], sizes["W"]
        _check_geometry(depth, pose, world_shift, "rgb", sizes)
        if tuple(depth.shape[2:]) != (height, width):
            raise ValueError(
                f"image sizes disagree: rgb frames are (H, W) = {(height, width)} but depth maps are "
                f"{tuple(depth.shape[2:])}; pass depth at the RGB resolution"
            )
        return self._accumulate(
            lambda: self.encode(rgb, depth), depth, pose, intrinsics, world_shift, indices, (height, width)
        )

    def map_features(
        self,
        features: Tensor,
        depth: Tensor,
        pose: Tensor,
        intrinsics: Tensor,
        world_shift: Tensor,
        indices: Tensor | None = None,
    ) -> Trans4MapOutput:
        """Project, accumulate and decode egocentric features computed elsewhere (e.g. stored on disk by the
        two-stage pipeline's frozen encoder, :class:`t4m.training.tasks.SMNetTask`).

        Args:
            features: (B, T, C, h, w) egocentric features of the frames (what :meth:`encode` returns).
            depth, pose, intrinsics, world_shift, indices: as :meth:`forward`; depth (B, T, H, W) gives the
                image size the features cover.

        Returns:
            :class:`Trans4MapOutput`, as :meth:`forward`.
        """
        sizes = check_shape(features, ("B", "T", "C", "h", "w"), "features", hint="egocentric features")
        _check_geometry(depth, pose, world_shift, "features", sizes)
        image_size = (int(depth.shape[2]), int(depth.shape[3]))
        return self._accumulate(lambda: features, depth, pose, intrinsics, world_shift, indices, image_size)

    def predict_depth(self, features: Tensor, image_size: tuple[int, int]) -> Tensor:
        """(B, T, H, W) metres: the depth head's depth of every pixel of frames with features
        (B, T, C, h, w) and images of ``image_size`` (H, W)."""
        if self.depth_head is None:
            raise ValueError("this model has no depth head (model.depth=sensor): it maps the given depth")
        depth = self.depth_head(features.flatten(0, 1), image_size)
        return depth.view(*features.shape[:2], *depth.shape[1:])

    def _accumulate(
        self,
        encode: Callable[[], Tensor],
        depth: Tensor,
        pose: Tensor,
        intrinsics: Tensor,
        world_shift: Tensor,
        indices: Tensor | None,
        image_size: tuple[int, int],
    ) -> Trans4MapOutput:
        """Project, ``encode`` (-> features (B, T, C, h, w)), accumulate and decode, projecting before the
        encoder where the projection allows (:attr:`projects_after_encoding`)."""
        if not self.projects_after_encoding:
            projected = self._project(depth, pose, intrinsics, world_shift, indices)
            return self._map(encode(), projected, image_size)
        features = encode()
        entries, observed, predicted = self.entries(
            features, depth, pose, intrinsics, world_shift, image_size, self.map_size
        )
        projected = _Projected(observed, self.memory.plan(entries, self.map_size))
        return self._map(features, projected, image_size)._replace(depth=predicted)

    def entries(
        self,
        features: Tensor,
        depth: Tensor | None,
        pose: Tensor,
        intrinsics: Tensor,
        world_shift: Tensor,
        image_size: tuple[int, int],
        map_size: tuple[int, int],
    ) -> tuple[Entries, Tensor, Tensor | None]:
        """The memory's entries of frames with ``features`` (B, T, C, h, w) and images of ``image_size``
        (H, W) projected by this model's projector onto a map of ``map_size`` (Hm, Wm) cells, the observed
        cells (B, Hm, Wm) bool, and the predicted depth (B, T, H, W) metres (None without a depth head).

        The depth projected is the depth head's, or else ``depth`` (B, T, H, W) metres; pose (B, T, 4, 4),
        intrinsics (3, 3) or (B, 3, 3), world_shift (B, 3) metres."""
        predicted = None if self.depth_head is None else self.predict_depth(features, image_size)
        depth = depth if predicted is None else predicted
        if depth is None:
            raise ValueError("this model maps the given depth (model.depth=sensor): pass depth (B, T, H, W)")
        return (*self._entries(features, depth, pose, intrinsics, world_shift, map_size), predicted)

    def _entries(
        self,
        features: Tensor,
        depth: Tensor,
        pose: Tensor,
        intrinsics: Tensor,
        world_shift: Tensor,
        map_size: tuple[int, int],
    ) -> tuple[Entries, Tensor]:
        if isinstance(self.projector, SoftProjector):
            splat = self.projector.splat_sequences(
                depth, intrinsics, pose, world_shift, features.shape[-2:], map_size
            )
            return splat, splat.observed
        with torch.no_grad():  # the winners are discrete: no gradient reaches depth or pose through them
            indices = project_to_map(
                depth.detach(),
                intrinsics,
                pose,
                world_shift,
                map_size,
                self.projector.resolution,
                self.projector.ceiling_margin,
                self.projector.camera,
            ).indices
        chunk = MemoryChunk.from_indices(features, indices, tuple(depth.shape[-2:]), map_size)
        return chunk.entries, chunk.observed

    def _project(
        self,
        depth: Tensor,
        pose: Tensor,
        intrinsics: Tensor,
        world_shift: Tensor,
        indices: Tensor | None,
    ) -> _Projected:
        """Everything the max-height winners of given depth decide: observed cells and the memory's plan.
        Run before the frames are encoded, so that its reads of values on the host (the entries' counts,
        the steps' row counts) do not wait for the encoder's queued work."""
        batch, steps, height, width = depth.shape
        map_h, map_w = self.map_size
        if indices is None:
            with torch.no_grad():
                projection = self.projector(depth, intrinsics, pose, world_shift)
            indices, observed = projection.indices, projection.observed
        else:
            check_shape(
                indices,
                (batch, steps, map_h * map_w),
                "indices",
                hint=f"precomputed winners (B, T, Hm * Wm) for frames (B, T) = {(batch, steps)} and map "
                f"{(map_h, map_w)}",
            )
            observed = (indices >= 0).any(dim=1).view(batch, map_h, map_w)
        observe = getattr(self.memory, "observe", None)
        if observe is None:  # a memory of winners only: memory(features, indices, image_size, map_size)
            return _Projected(observed, None, indices)
        return _Projected(observed, observe(indices, (height, width), (map_h, map_w)), indices)

    def _map(self, features: Tensor, projected: _Projected, image_size: tuple[int, int]) -> Trans4MapOutput:
        """Memory and decoder of encoded ``features`` (B, T, C, h, w) on a projection's result."""
        extra = {} if projected.plan is None else {"plan": projected.plan}  # a memory of winners: no plan
        memory = self.memory(features, projected.indices, image_size, self.map_size, **extra)
        return Trans4MapOutput(logits=self.decoder(memory), observed=projected.observed)

    @torch.no_grad()
    def infer_tour(
        self,
        chunks: Sequence[Mapping[str, Tensor]],
        map_size: Sequence[int],
        intrinsics: Tensor | None = None,
        world_shift: Tensor | None = None,
    ) -> Trans4MapOutput:
        """Forward-only prediction of a whole tour streamed in chunks of frames (bounded memory).

        Every chunk holds ``rgb`` (B, t, 3, H, W) and either ``depth`` (B, t, H, W) metres + ``pose``
        (B, t, 4, 4) (projected here with this model's projector onto ``map_size``; with a depth head,
        ``pose`` alone) or the max-height projector's precomputed ``indices`` (B, t, Hm * Wm). Only the
        memory's map states and one chunk are held at a time: the chunks are encoded one by one in time
        order for the forward recurrence and, for bidirectional memories, encoded again in reverse order
        for the backward one (:func:`t4m.models.memory.stream.stream_memory`). The result equals
        ``forward`` on the concatenated frames of a tour small enough for both.

        Args:
            chunks: the tour's chunks in time order (needs ``len`` and indexing; it is read twice for
                bidirectional memories, e.g. a lazy loader of chunk k from disk).
            map_size: (Hm, Wm) cells of the map (any size, e.g. a whole floor of 1100 x 600 cells).
            intrinsics: (3, 3) or (B, 3, 3) pinhole matrices in pixels; needed for chunks with depth.
            world_shift: (B, 3) metres, world [x, y, z] of map cell (0, 0); needed for chunks with depth.

        Returns:
            :class:`Trans4MapOutput`: logits (B, num_classes, Hm, Wm) and observed (B, Hm, Wm) bool.

        Raises:
            ValueError: if there are no chunks, a chunk lacks rgb or both indices and depth/pose, or
                intrinsics/world_shift are missing for chunks with depth.
        """
        size = (int(map_size[0]), int(map_size[1]))
        if len(chunks) == 0:
            raise ValueError("infer_tour needs at least one chunk of frames")
        encoded = _EncodedChunks(self, chunks, size, intrinsics, world_shift)
        streamed = stream_memory(self.memory, encoded, size)
        return Trans4MapOutput(logits=self.decoder(streamed.memory), observed=streamed.observed)


def _check_geometry(
    depth: Tensor, pose: Tensor, world_shift: Tensor, reference: str, sizes: Mapping[str, int]
) -> None:
    """Shapes of depth (B, T, H, W), pose (B, T, 4, 4) and world_shift (B, 3), and their B and T against the
    ``reference`` tensor's ``sizes`` (``rgb`` or ``features``)."""
    check_shape(depth, ("B", "T", "H", "W"), "depth", hint="z-depth in metres, one map per frame")
    check_shape(pose, ("B", "T", 4, 4), "pose", hint="one camera-to-world 4x4 matrix per frame")
    check_shape(world_shift, ("B", 3), "world_shift", hint="world [x, y, z] of map cell (0, 0), metres")
    for name, tensor in (("depth", depth), ("pose", pose), ("world_shift", world_shift)):
        check_dim_match("B", name, tensor.shape[0], reference, sizes["B"])
    for name, tensor in (("depth", depth), ("pose", pose)):
        check_dim_match("T", name, tensor.shape[1], reference, sizes["T"])


class _EncodedChunks(Sequence[MemoryChunk]):
    """Lazy view of a tour's chunks as :class:`MemoryChunk`: ``[k]`` encodes (and projects) chunk k."""

    def __init__(
        self,
        model: Trans4Map,
        chunks: Sequence[Mapping[str, Tensor]],
        map_size: tuple[int, int],
        intrinsics: Tensor | None,
        world_shift: Tensor | None,
    ) -> None:
        self.model = model
        self.chunks = chunks
        self.map_size = map_size
        self.intrinsics = intrinsics
        self.world_shift = world_shift

    def __len__(self) -> int:
        return len(self.chunks)

    def __getitem__(self, k: int) -> MemoryChunk:  # type: ignore[override]
        chunk = self.chunks[k]
        model = self.model
        if "rgb" not in chunk:
            raise ValueError(f"tour chunk {k} has no 'rgb' (B, t, 3, H, W); keys: {sorted(chunk)}")
        rgb = chunk["rgb"]
        check_shape(rgb, ("B", "T", 3, "H", "W"), f"chunk {k} rgb", hint="the chunk's RGB frames")
        image_size = (int(rgb.shape[-2]), int(rgb.shape[-1]))
        if model.uses_depth and "depth" not in chunk:
            raise ValueError(
                f"tour chunk {k} has no 'depth' (B, t, H, W), which this RGB-D model's encoder needs"
            )
        features = model.encode(rgb, chunk.get("depth"))
        indices = None if model.projects_after_encoding else chunk.get("indices")
        if indices is not None:
            return MemoryChunk.from_indices(features, indices, image_size, self.map_size)
        needed = ("pose",) if model.depth_head is not None else ("depth", "pose")
        if any(key not in chunk for key in needed):
            precomputed = "" if model.projects_after_encoding else "'indices' or "
            raise ValueError(f"tour chunk {k} needs {precomputed}{' and '.join(map(repr, needed))}")
        if self.intrinsics is None or self.world_shift is None:
            raise ValueError("infer_tour needs intrinsics and world_shift for chunks it projects")
        entries, observed, _ = model.entries(
            features,
            chunk.get("depth"),
            chunk["pose"],
            self.intrinsics,
            self.world_shift,
            image_size,
            self.map_size,
        )
        return MemoryChunk(features, entries, observed)


def build_trans4map(
    backbone: str = "mit_b0",
    memory: str = "bam",
    map_size: Sequence[int] = (100, 100),
    resolution: float = 0.05,
    num_classes: int = NUM_CLASSES,
    pretrained: str | None = None,
    memory_kwargs: Mapping[str, object] | None = None,
    encoder_kwargs: Mapping[str, object] | None = None,
    head_dim: int = 256,
    ego_channels: int = EGO_CHANNELS,
    hidden_size: int = HIDDEN_SIZE,
    ceiling_margin: float = CEILING_MARGIN,
    modality: str = "rgb",
    decoder_kwargs: Mapping[str, object] | None = None,
    projector: str = "maxh",
    soft_kwargs: Mapping[str, object] | None = None,
    depth_head: str | None = None,
) -> Trans4Map:
    """Build a Trans4Map from plain keyword arguments (Python's counterpart of the Hydra model configs).

    Args:
        backbone: timm name of the backbone (e.g. ``"mit_b2"``).
        memory: registered memory name (``"bam"``, ``"gru"``, ...).
        map_size: (Hm, Wm) cells of the predicted map.
        resolution: metres per cell.
        num_classes: map labels.
        pretrained: path of backbone weights, or None for random initialisation.
        memory_kwargs: extra keyword arguments of the memory (beside in_channels and hidden_size).
        encoder_kwargs: extra keyword arguments of :func:`t4m.models.encoder.build_encoder` (e.g.
            ``drop_path_rate``, ``fuse``).
        head_dim: SegFormer head width D (256 for MiT, 768 for ConvNeXt / Swin, 64 for FAN).
        ego_channels: channels of the egocentric features.
        hidden_size: channels of the memory state.
        ceiling_margin: metres above the camera beyond which points are ceiling outliers.
        modality: "rgb" or "rgbd" (a depth branch in the encoder, fed the normalised depth).
        decoder_kwargs: extra keyword arguments of :class:`~t4m.models.decoder.MapDecoder` (e.g.
            ``conv_algorithm="direct"``).
        projector: ``"maxh"`` (the paper's max-height winners) or ``"soft"`` (the differentiable splat).
        soft_kwargs: extra keyword arguments of :class:`t4m.geometry.SoftProjector` (``tau``, ``weights``,
            ``threshold``, ``pixels``).
        depth_head: a registered depth head (``"conv"``, :mod:`t4m.models.depth`) to map from predicted
            depth, or None to map with the given depth.
    """
    if projector not in ("maxh", "soft"):
        raise ValueError(f"projector must be 'maxh' or 'soft', got {projector!r}")
    encoder = build_encoder(
        backbone,
        pretrained,
        head_dim=head_dim,
        out_channels=ego_channels,
        modality=modality,
        **dict(encoder_kwargs or {}),
    )
    mem = build_memory(memory, in_channels=ego_channels, hidden_size=hidden_size, **dict(memory_kwargs or {}))
    decoder = MapDecoder(mem.out_channels, num_classes, **dict(decoder_kwargs or {}))
    size = tuple(int(s) for s in map_size)
    if projector == "soft":
        projection: Projector = SoftProjector(size, resolution, ceiling_margin, **dict(soft_kwargs or {}))
    else:
        projection = MapProjector(size, resolution, ceiling_margin)
    head = None if depth_head is None else build_depth_head(depth_head, in_channels=ego_channels)
    return Trans4Map(encoder, mem, decoder, projection, head)
