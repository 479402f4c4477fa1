"""Label set, palette and physical constants shared by every part of t4m (see docs/conventions.md)."""

from __future__ import annotations

NUM_CLASSES: int = 13
"""Void plus the 12 object categories of the SMNet/Trans4Map benchmark."""

CLASS_NAMES: tuple[str, ...] = (
    "void",
    "shelving",
    "chest_of_drawers",
    "bed",
    "cushion",
    "fireplace",
    "sofa",
    "table",
    "chair",
    "cabinet",
    "plant",
    "counter",
    "sink",
)

PALETTE: tuple[tuple[int, int, int], ...] = (
    (0, 0, 0),
    (106, 137, 204),
    (230, 126, 34),
    (7, 153, 146),
    (248, 194, 145),
    (76, 209, 55),
    (255, 168, 1),
    (184, 233, 148),
    (39, 174, 96),
    (229, 80, 57),
    (30, 55, 153),
    (24, 220, 255),
    (234, 32, 39),
)
"""SMNet palette, RGB uint8 per label index."""

FIREPLACE: int = CLASS_NAMES.index("fireplace")
"""Label excluded from every mean on Replica."""

IMAGENET_MEAN: tuple[float, float, float] = (0.485, 0.456, 0.406)
IMAGENET_STD: tuple[float, float, float] = (0.229, 0.224, 0.225)
DEPTH_MEAN: float = 0.213
"""Mean of depth normalised to [0, 1] by HABITAT_MAX_DEPTH (RGB-D depth branch input)."""
DEPTH_STD: float = 0.285

HABITAT_MAX_DEPTH: float = 10.0
"""Metres; SMNet files store depth divided by this value."""
CAMERA_HEIGHT: float = 1.25
"""Sensor height above the floor in metres (Habitat agents, synthetic world)."""
MAP_RESOLUTION: float = 0.02
"""Metres per map cell in the paper's setting."""
CEILING_MARGIN: float = 0.5
"""Points higher than camera height + this many metres are ceiling outliers."""
HIDDEN_SIZE: int = 256
"""Channels of the allocentric memory."""
EGO_CHANNELS: int = 64
"""Channels of the egocentric feature map fed to the memory."""
