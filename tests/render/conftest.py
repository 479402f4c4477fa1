"""Camera of the render tests (the exported houses are the session fixtures of tests/conftest.py)."""

from __future__ import annotations

import torch

HEIGHT, WIDTH = 48, 64
INTRINSICS = torch.tensor([[32.0, 0.0, 32.0], [0.0, 32.0, 24.0], [0.0, 0.0, 1.0]])
"""Habitat's camera (90 degree hfov) at 48 x 64 pixels."""
