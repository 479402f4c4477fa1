"""Input validation helpers raising errors that say what was wrong and how to fix it.

Reusable by every part of t4m. Shape patterns are sequences of ints (fixed sizes) and strings (named
sizes such as ``"B"`` or ``"T"``, any value); a leading ``"..."`` matches any number of leading dimensions.
Shape checks are free. Value checks (NaN depth, non-rigid poses, out-of-range indices) read tensor values
on the host: on the CPU they always run, on an asynchronous device (CUDA) each would wait for all the work
queued before it, so there they run only in debug mode (:func:`set_debug_checks`, or
``T4M_DEBUG_CHECKS=1`` in the environment); :func:`checks_values` says which.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from numbers import Integral

import torch

__all__ = [
    "check_depth",
    "check_dim_match",
    "check_intrinsics",
    "check_map_size",
    "check_number",
    "check_positive",
    "check_rigid_pose",
    "check_shape",
    "check_tensor",
    "checks_values",
    "set_debug_checks",
]

DEBUG_CHECKS_ENV = "T4M_DEBUG_CHECKS"
"""Environment variable that turns debug mode on (any value but empty or 0): value checks on every device."""

_debug = os.environ.get(DEBUG_CHECKS_ENV, "") not in ("", "0")


def set_debug_checks(enabled: bool) -> None:
    """Run value checks on every device (True) or on CPU tensors only (False, the default)."""
    global _debug
    _debug = bool(enabled)


def checks_values(x: torch.Tensor) -> bool:
    """Whether value checks run for ``x``: for CPU tensors always, elsewhere in debug mode only; never while
    a graph is traced for export or compilation (a traced value has no value to check)."""
    if torch.compiler.is_compiling() or torch.compiler.is_exporting():
        return False
    return x.device.type == "cpu" or _debug


def check_tensor(x: object, name: str) -> torch.Tensor:
    """Raise TypeError unless ``x`` is a torch.Tensor; return it."""
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    return x


def _format_pattern(pattern: Sequence[int | str]) -> str:
    return "(" + ", ".join(str(p) for p in pattern) + ")"


def check_shape(x: torch.Tensor, pattern: Sequence[int | str], name: str, hint: str = "") -> dict[str, int]:
    """Check ``x.shape`` against ``pattern`` and return the sizes of the named dimensions.

    Args:
        x: any tensor.
        pattern: e.g. ``("B", "T", 4, 4)`` or ``("...", 3)``. A name used twice must have equal sizes.
        name: the argument's name, used in the message.
        hint: optional text appended to the message (how to fix it).

    Returns:
        ``{symbol: size}`` for the named dimensions of the pattern.

    Raises:
        TypeError: ``x`` is not a tensor.
        ValueError: the shape differs; the message gives the received and the expected shape.
    """
    check_tensor(x, name)
    shape = tuple(x.shape)
    leading = len(pattern) > 0 and pattern[0] == "..."
    fixed = list(pattern[1:]) if leading else list(pattern)
    message = f"{name} must have shape {_format_pattern(pattern)}, got {shape}"
    if hint:
        message += f"; {hint}"
    if (len(shape) < len(fixed)) if leading else (len(shape) != len(fixed)):
        raise ValueError(message)
    sizes: dict[str, int] = {}
    for expected, size in zip(fixed, shape[len(shape) - len(fixed) :], strict=True):
        if isinstance(expected, str):
            if sizes.setdefault(expected, size) != size:
                raise ValueError(message)
        elif size != expected:
            raise ValueError(message)
    return sizes


def check_dim_match(symbol: str, name: str, size: int, ref_name: str, ref_size: int) -> None:
    """Raise ValueError unless dimension ``symbol`` of ``name`` (``size``) equals that of ``ref_name``."""
    if size != ref_size:
        raise ValueError(
            f"{symbol} mismatch: {name} has {symbol}={size} but {ref_name} has {symbol}={ref_size}; "
            f"both must describe the same {symbol}"
        )


def check_depth(depth: torch.Tensor, name: str = "depth") -> torch.Tensor:
    """Check that a depth tensor (any shape, metres) is floating point, finite and non-negative (the values
    where :func:`checks_values`).

    Depth 0 marks a pixel without depth and is valid. Returns ``depth`` unchanged.

    Raises:
        TypeError: not a floating-point tensor.
        ValueError: NaN, infinite or negative values; the message counts each kind and says how to fix them.
    """
    check_tensor(depth, name)
    if not depth.is_floating_point():
        raise TypeError(f"{name} must be a floating-point tensor of metres, got dtype {depth.dtype}")
    if not checks_values(depth):
        return depth
    with torch.no_grad():
        n_nan = int(torch.isnan(depth).sum())
        n_inf = int(torch.isinf(depth).sum())
        n_neg = int((depth < 0).sum())
    if n_nan or n_inf or n_neg:
        raise ValueError(
            f"{name} has {n_nan} NaN, {n_inf} infinite and {n_neg} negative values (of {depth.numel()}); "
            f"depth must be finite z-depth in metres >= 0, with 0 for 'no depth'. Mark invalid pixels as "
            f"missing, e.g. {name} = torch.nan_to_num({name}, nan=0.0, posinf=0.0, neginf=0.0).clamp_min(0)"
        )
    return depth


def check_intrinsics(intrinsics: torch.Tensor, batch_size: int | None = None) -> torch.Tensor:
    """Check a pinhole matrix ``(3, 3)`` or a batch ``(B, 3, 3)`` (pixels); return it as ``(B or 1, 3, 3)``.

    Args:
        intrinsics: ``(3, 3)`` shared by all samples, or ``(B, 3, 3)`` one per sample (``B`` may also be 1).
        batch_size: the batch size ``B`` of the data it is used with, or None to skip that check.

    Raises:
        ValueError: wrong shape or batch size, or non-finite entries (where :func:`checks_values`).
    """
    check_tensor(intrinsics, "intrinsics")
    if intrinsics.ndim == 2:
        check_shape(intrinsics, (3, 3), "intrinsics", hint="pass (3, 3) or (B, 3, 3)")
        intrinsics = intrinsics[None]
    check_shape(intrinsics, ("B", 3, 3), "intrinsics", hint="pass (3, 3) or (B, 3, 3)")
    if batch_size is not None and intrinsics.shape[0] not in (1, batch_size):
        check_dim_match("B", "intrinsics", intrinsics.shape[0], "depth", batch_size)
    if checks_values(intrinsics) and not bool(torch.isfinite(intrinsics).all()):
        raise ValueError("intrinsics must be finite, got NaN or infinite entries")
    return intrinsics


RIGID_TOLERANCE = 1e-3
"""Largest accepted entry of ``|R^T R - I|``, ``|det R - 1|`` and of the bottom row's distance from
``(0, 0, 0, 1)`` in a camera-to-world pose (float32 poses from unit quaternions are good to about 1e-6)."""


def check_rigid_pose(
    pose: torch.Tensor, name: str = "pose", tolerance: float = RIGID_TOLERANCE
) -> torch.Tensor:
    """Check that every ``(..., 4, 4)`` matrix of ``pose`` is a rigid motion ``[[R, t], [0, 1]]`` with ``R`` a
    rotation (orthonormal, det +1) to within ``tolerance`` (where :func:`checks_values`); return ``pose``
    unchanged.

    Raises:
        ValueError: a matrix is scaled, sheared, mirrored or has a bottom row other than ``(0, 0, 0, 1)``; the
            message names the first such frame by its index and counts the others.
    """
    check_shape(pose, ("...", 4, 4), name, hint="camera-to-world matrices")
    if not checks_values(pose):
        return pose
    with torch.no_grad():
        matrix = pose.detach().to(torch.float64)
        rotation = matrix[..., :3, :3]
        eye = torch.eye(3, dtype=matrix.dtype, device=matrix.device)
        orthogonality = (rotation.transpose(-1, -2) @ rotation - eye).abs().amax(dim=(-1, -2))
        determinant = (torch.linalg.det(rotation) - 1).abs()
        bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=matrix.dtype, device=matrix.device)
        row = (matrix[..., 3, :] - bottom).abs().amax(dim=-1)
        error = torch.stack([orthogonality, determinant, row], dim=-1)  # (..., 3)
        bad = ~(error <= tolerance).all(dim=-1)  # NaN counts as bad
        if not bool(bad.any()):
            return pose
        first = torch.nonzero(bad)[0]
        worst = error[tuple(first)].cpu().tolist()
    index = ", ".join(str(int(i)) for i in first.tolist())
    raise ValueError(
        f"{name}[{index}] is not a rigid camera-to-world matrix [[R, t], [0, 0, 0, 1]] with R a rotation: "
        f"max |R^T R - I| = {worst[0]:.3g}, |det R - 1| = {worst[1]:.3g}, bottom row off by {worst[2]:.3g} "
        f"(tolerance {tolerance:g}; {int(bad.sum())} of {bad.numel()} frames fail). A scaled, sheared or "
        "mirrored matrix is not a camera pose: build it from a unit quaternion or an orthonormal rotation."
    )


def check_map_size(map_size: Sequence[int]) -> tuple[int, int]:
    """Check that ``map_size`` is two positive ints ``(Hm, Wm)`` (cells); return it as a tuple."""
    values = tuple(map_size) if isinstance(map_size, Sequence) else (map_size,)
    if len(values) != 2 or not all(
        isinstance(v, Integral) and not isinstance(v, bool) and v > 0 for v in values
    ):
        raise ValueError(f"map_size must be two positive ints (Hm, Wm) in cells, got {map_size!r}")
    return int(values[0]), int(values[1])


def check_positive(value: float, name: str) -> float:
    """Check that ``value`` is a finite number > 0 (e.g. metres per cell); return it as float."""
    is_number = isinstance(value, int | float) and not isinstance(value, bool)
    if not (is_number and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def check_number(value: float, name: str) -> float:
    """Check that ``value`` is a real number, not NaN (infinities allowed, e.g. to disable a clip)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    return float(value)
