"""Pose refinement recovers a perturbed frame of a fixed box scene seen by three cameras, and one of a
procedural-world crop."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
from kornia.geometry.liegroup import Se3

from t4m.data.datamodule import SyntheticWorldDataModule
from t4m.geometry import SoftRule, intrinsics_from_fov, reference_map, refine_poses
from t4m.world.raycast import camera_rays, intersect_boxes
from tests.conftest import TINY_SIZES

TINY_SPLITS = {"num_train": TINY_SIZES["train"], "num_val": TINY_SIZES["val"]}
SIZE = (120, 160)
MAP = (64, 64)
RULE = SoftRule(resolution=0.05, tau=1.0)  # the refinement's temperature (REFINE_RULE), 5 cm cells
SHIFT = torch.tensor([-1.6, 0.0, -1.6], dtype=torch.float64)
# Three floor tiles and seven boxes of distinct labels and heights (metres, world y-up).
LO = torch.tensor(
    [[-4, -0.05, -4], [-4, -0.05, 0], [0, -0.05, -4], [-0.6, 0, -0.4], [0.3, 0, -0.9], [0.2, 0, 0.3],
     [-0.9, 0, 0.5], [-1.2, 0, -1.3], [0.9, 0, 0.8], [1.0, 0, -0.2]]
)  # fmt: skip
HI = torch.tensor(
    [[0, 0, 0], [0, 0, 4], [4, 0, 4], [-0.1, 0.5, 0.2], [0.9, 0.3, -0.3], [0.7, 0.8, 0.7], [-0.4, 0.2, 1.0],
     [-0.7, 0.4, -0.9], [1.3, 0.6, 1.2], [1.4, 0.25, 0.3]]
)  # fmt: skip


def _look_at(eye: tuple[float, float, float]) -> torch.Tensor:
    """OpenCV camera-to-world pose at ``eye`` looking at the world origin, image rows pointing down."""
    position = torch.tensor(eye, dtype=torch.float64)
    z = -position / position.norm()
    x = torch.linalg.cross(z, torch.tensor([0.0, -1.0, 0.0], dtype=torch.float64))
    x = x / x.norm()
    pose = torch.eye(4, dtype=torch.float64)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, torch.linalg.cross(z, x), z, position
    return pose


@pytest.fixture(autouse=True)
def one_thread():
    """One intra-op thread: the refinement runs thousands of small ops, which two threads sharing a loaded
    machine's cores slow down twentyfold."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def scene() -> dict[str, torch.Tensor]:
    """Depth and one-hot labels of three 120 x 160 views of the boxes, with their exact poses."""
    pose = torch.stack([_look_at((-1.2, 1.6, -1.2)), _look_at((1.3, 1.5, -1.0)), _look_at((0.0, 1.7, 1.4))])
    intrinsics = intrinsics_from_fov(*SIZE, math.radians(70), dtype=torch.float64)
    origins, directions = camera_rays(pose.float(), intrinsics.float(), *SIZE)
    hit = intersect_boxes(origins.reshape(-1, 3), directions.reshape(-1, 3), LO, HI)
    depth = torch.where(torch.isfinite(hit.t), hit.t, 0).reshape(3, *SIZE).double()
    labels = torch.where(hit.box >= 0, hit.box, 0).reshape(3, *SIZE)
    features = F.one_hot(labels, LO.shape[0]).permute(0, 3, 1, 2).double()
    return {"features": features, "depth": depth, "intrinsics": intrinsics, "pose": pose}


def _errors(pose: torch.Tensor, truth: torch.Tensor) -> tuple[float, float]:
    """Translation error (m) and rotation error (degrees) of ``pose`` against ``truth``."""
    rotation = truth[:3, :3].T @ pose[:3, :3]
    angle = torch.arccos(((torch.trace(rotation) - 1) / 2).clamp(-1, 1))
    return float((pose[:3, 3] - truth[:3, 3]).norm()), math.degrees(float(angle))


def test_recovers_a_10_cm_5_degree_perturbation(scene: dict[str, torch.Tensor]) -> None:
    truth = scene["pose"]
    direction = torch.tensor([1.0, -0.5, 0.7], dtype=torch.float64)
    axis = torch.tensor([0.3, 1.0, -0.5], dtype=torch.float64)
    delta = torch.cat([0.1 * direction / direction.norm(), math.radians(5) * axis / axis.norm()])
    perturbed = truth.clone()
    perturbed[1] = truth[1] @ Se3.exp(delta[None]).matrix()[0].detach()
    assert _errors(perturbed[1], truth[1]) == pytest.approx((0.1, 5.0), rel=1e-3)
    others = [0, 2]
    target = reference_map(
        scene["features"][others],
        scene["depth"][others],
        scene["intrinsics"],
        truth[others],
        SHIFT,
        MAP,
        RULE,
    )
    out = refine_poses(
        scene["features"], scene["depth"], scene["intrinsics"], perturbed, SHIFT, MAP, target, [1], RULE
    )
    translation, rotation = _errors(out.pose[1], truth[1])
    assert translation < 0.02 and rotation < 1.0, (translation, rotation)
    assert out.losses[-1] < 0.1 * out.losses[0]
    assert torch.equal(out.pose[others], perturbed[others]) and not out.correction[others].any()
    torch.testing.assert_close(out.pose[1], perturbed[1] @ Se3.exp(out.correction[1:2]).matrix()[0])


def test_default_target_is_the_frames_not_refined(scene: dict[str, torch.Tensor]) -> None:
    args = (scene["features"], scene["depth"], scene["intrinsics"], scene["pose"], SHIFT, MAP)
    features, depth, pose = scene["features"][:1], scene["depth"][:1], scene["pose"][:1]
    target = reference_map(features, depth, scene["intrinsics"], pose, SHIFT, MAP, RULE)
    explicit = refine_poses(*args, target=target, frames=[1, 2], rule=RULE, steps=2)
    default = refine_poses(*args, rule=RULE, steps=2)  # frame 0 is the reference
    assert default.losses == pytest.approx(explicit.losses)


def test_bad_arguments(scene: dict[str, torch.Tensor]) -> None:
    args = (scene["features"], scene["depth"], scene["intrinsics"], scene["pose"], SHIFT, MAP)
    with pytest.raises(ValueError, match=r"frames must be distinct indices in \[0, 3\)"):
        refine_poses(*args, frames=[3])
    with pytest.raises(ValueError, match="at least one frame must stay fixed"):
        refine_poses(*args, frames=[0, 1, 2])
    with pytest.raises(ValueError, match="T mismatch"):
        refine_poses(scene["features"][:2], *args[1:])
    with pytest.raises(ValueError, match="height_scale must be"):
        refine_poses(*args, height_scale=0.0)
    with pytest.raises(ValueError, match="steps must be"):
        refine_poses(*args, steps=0)
    with pytest.raises(ValueError, match="plane_weight must be >= 0"):
        refine_poses(*args, plane_weight=-1.0)
    holes = scene["depth"].clone()
    holes[1] = 0
    with pytest.raises(ValueError, match="a frame to refine has no valid depth"):
        refine_poses(scene["features"], holes, *args[2:])


@pytest.mark.parametrize("plane_weight", [10.0, 0.0], ids=["depth+map", "map-only"])
def test_recovers_a_perturbation_on_the_procedural_world(tiny_world: Path, plane_weight: float) -> None:
    """Frame 1 of the first tiny-world validation crop, 10 cm and 5 degrees off, refined against the crop's
    other frames with the defaults: within 2 cm and 1 degree. On the map term alone most of the error goes
    but a few centimetres stay (a cell's mean height and label mix depend on the view)."""
    data = SyntheticWorldDataModule(tiny_world, map_size=(100, 100), resolution=0.05, **TINY_SPLITS)
    crop = data.dataset("val")[0]
    features = F.one_hot(crop["semantic"].long(), 13).permute(0, 3, 1, 2).double()
    truth = crop["pose"].double()
    drift = torch.tensor([[0.06, 0.0, 0.08, 0.0, math.radians(5), 0.0]], dtype=torch.float64)
    perturbed = truth.clone()
    perturbed[1] = truth[1] @ Se3.exp(drift).matrix()[0].detach()
    assert _errors(perturbed[1], truth[1]) == pytest.approx((0.1, 5.0), rel=1e-3)
    out = refine_poses(
        features,
        crop["depth"].double(),
        crop["intrinsics"].double(),
        perturbed,
        crop["world_shift"].double(),
        (100, 100),
        frames=[1],
        rule=SoftRule(0.05, tau=1.0),
        plane_weight=plane_weight,
    )
    translation, rotation = _errors(out.pose[1], truth[1])
    bound = (0.02, 1.0) if plane_weight else (0.05, 2.0)
    assert translation < bound[0] and rotation < bound[1], (translation, rotation)


def test_plane_term_vanishes_on_a_copy_of_a_reference(scene: dict[str, torch.Tensor]) -> None:
    """A frame refined at the pose of an identical reference frame lies on its surfaces: the point-to-plane
    term is 0, so the loss equals the map term's alone and the optimum does not move."""
    index = [0, 0]
    args = [scene["features"][index], scene["depth"][index], scene["intrinsics"], scene["pose"][index]]
    target = reference_map(*(arg[:1] if arg.ndim > 2 else arg for arg in args), SHIFT, MAP, RULE)
    both = refine_poses(*args, SHIFT, MAP, target, [1], RULE, steps=1)
    map_only = refine_poses(*args, SHIFT, MAP, target, [1], RULE, steps=1, plane_weight=0.0)
    assert both.losses == pytest.approx(map_only.losses, abs=1e-12)
