"""Build SMNet's / Trans4Map's data layout from Matterport3D or Replica meshes (``t4m-data build-mp3d``,
``build-replica``), without Habitat.

For every scene of the chosen splits that has a tour in ``paths.json`` (docs/data.md):

- the floor's ground truth by SMNet's point-sampling rule (:func:`t4m.render.gtmaps.gt_maps`) in
  ``semmap/{env}.h5`` (``map_semantic``, ``map_instance``, ``map_heights``, ``mask``), on the floor map of
  ``houses_dim.json`` (sizes + 2 m; else SMNet's ``semmap_GT_info.json`` entry shipped with t4m; else the
  ``.house`` level box), its ``y_min_value`` the lowest labelled point inside the map;
- train / val scenes: ``samples`` crops of ``frames`` consecutive waypoints from seeded random starts in
  ``[0, N - frames)``, rendered at the sensor (agent + 1.25 m, the agent's rotation) and written with
  :func:`t4m.layout.write_crop` (placement, maxH files, crop ground truth, per-frame ``semantic``);
- test scenes: every waypoint of the tour, ``tours/{env}.h5`` and ``observed_masks/{env}.h5``
  (:func:`t4m.layout.write_tour`);
- then the dataset's index files (:func:`t4m.layout.write_index`): ``smnet_training_data_semmap.h5`` /
  ``.json``, ``info_training_data_crops.json``, ``semmap_GT_info.json`` and ``envs_splits.json`` of every
  complete scene in the folder (this run's and those of earlier runs with the same options, so scenes can
  be added a few at a time with ``scenes``).

Frames are rendered with Habitat's camera (``hfov`` 90 degrees: fx = fy = W / 2); ``intrinsics="smnet"``
projects them (crop placement, maxH, observed masks) with SMNet's vfov-67.5 preset as SMNet's files were
made, ``"true"`` with the render's own camera (stored in each file as ``intrinsics``). Every crop and tour
records the choice in its attribute ``t4m_intrinsics``.

Resumable: a scene is complete once ``t4m_build/{env}.json`` (its options and crop records, written last)
and all its files exist; complete scenes with the same options are skipped, every other scene is built
again. Every file is written under a temporary name and renamed (:mod:`t4m.layout.writer`). A scene that
fails (a missing or corrupt mesh, ...) is reported with its error; the other scenes still build.
"""

from __future__ import annotations

import json
import math
import re
import time
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch
from rich.progress import Progress

from t4m.constants import CAMERA_HEIGHT, MAP_RESOLUTION
from t4m.data.reference import parse_scene_splits, read_floor_maps, read_scene_splits
from t4m.geometry import habitat_to_camera_to_world, smnet_intrinsics
from t4m.layout import (
    CROPS_DIR,
    FLOOR_SEMMAP_DIR,
    MAXH_PREFIX,
    OBSERVED_DIR,
    SPLITS,
    TOURS_DIR,
    CropRecord,
    crop_path,
    maxh_path,
    scene_file,
    write_crop,
    write_floor_semmap,
    write_h5,
    write_index,
    write_json,
    write_tour,
)
from t4m.layout.schema import OBSERVED_MASKS, SEMANTIC_MAPS
from t4m.progress import progress_bar
from t4m.render.gtmaps import floor_info, gt_maps
from t4m.render.matterport import house_files, read_house
from t4m.render.mesh import MeshFileError, load_semantic_ply
from t4m.render.renderer import MeshRenderer, RenderedFrames, available_cores
from t4m.render.replica import replica_files
from t4m.render.scenes import SceneLoader, split_env

__all__ = [
    "BUILD_DIR",
    "BUILD_FORMAT",
    "BuildOptions",
    "BuildReport",
    "build_mesh_dataset",
    "read_tours",
    "render_intrinsics",
]

BUILD_FORMAT = "t4m-mesh-build/1"
BUILD_DIR = "t4m_build"
"""Per-scene records of a build (t4m's; the published layout has no such folder)."""
INTRINSICS = ("smnet", "true")
FLOOR_TOLERANCE = 0.1
"""Metres the median drop from a tour's sensors to the mesh below may differ from the 1.25 m sensor height."""
_TOUR_CHUNK = 20


@dataclass(frozen=True)
class BuildOptions:
    """What a build renders and writes (recorded per scene: a scene built with other options is rebuilt).

    Attributes:
        dataset: ``"mp3d"`` or ``"replica"``.
        samples: training crops per train / val scene (SMNet: 50).
        frames: waypoints per crop (SMNet: 20).
        height, width: image size in pixels (SMNet: 480 x 640).
        hfov: horizontal field of view of the render camera, degrees (Habitat: 90).
        intrinsics: ``"smnet"`` (project with SMNet's vfov-67.5 preset) or ``"true"`` (the render camera).
        resolution: metres per map cell.
        map_size: crop cells (SMNet: 250 x 250).
        seed: seed of the crops' start waypoints.
        points: store each crop's ``projection_indices`` (world points of every pixel), as SMNet's files.
    """

    dataset: str = "mp3d"
    samples: int = 50
    frames: int = 20
    height: int = 480
    width: int = 640
    hfov: float = 90.0
    intrinsics: str = "smnet"
    resolution: float = MAP_RESOLUTION
    map_size: tuple[int, int] = (250, 250)
    seed: int = 0
    points: bool = True

    def __post_init__(self) -> None:
        if self.dataset not in ("mp3d", "replica"):
            raise ValueError(f"dataset must be 'mp3d' or 'replica', got {self.dataset!r}")
        if self.intrinsics not in INTRINSICS:
            raise ValueError(f"intrinsics must be one of {INTRINSICS}, got {self.intrinsics!r}")
        for name in ("samples", "frames", "height", "width"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if not 0.0 < self.hfov < 180.0:
            raise ValueError(f"hfov must be in (0, 180) degrees, got {self.hfov!r}")

    def record(self) -> dict[str, Any]:
        out = asdict(self)
        out["map_size"] = list(self.map_size)
        return out


def render_intrinsics(height: int, width: int, hfov: float = 90.0) -> torch.Tensor:
    """``(3, 3)`` float32 pinhole of Habitat's sensor: ``fx = fy = W / (2 tan(hfov / 2))``, centre
    ``(W / 2, H / 2)`` (square pixels; 480 x 640 at 90 degrees: fx = fy = 320)."""
    focal = width / (2.0 * math.tan(math.radians(hfov) / 2.0))
    return torch.tensor([[focal, 0.0, width / 2.0], [0.0, focal, height / 2.0], [0.0, 0.0, 1.0]])


def read_tours(path: str | Path) -> dict[str, torch.Tensor]:
    """Sensor poses of every tour of a ``paths.json``: ``{env: (N, 4, 4) float32 OpenCV camera-to-world}``.

    The sensor sits 1.25 m above the agent with the agent's rotation (Habitat's default set-up).

    Raises:
        FileNotFoundError, ValueError: a missing file or a malformed entry (naming the scene).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"tour file not found: {path} (SMNet's data/paths.json)")
    try:
        raw = json.loads(path.read_text())
    except ValueError as err:
        raise ValueError(f"{path} is not valid JSON: {err}") from err
    tours = {}
    for env, entry in raw.items():
        try:
            positions = torch.tensor(entry["positions"], dtype=torch.float64)
            rotations = torch.tensor(entry["orientations"], dtype=torch.float64)
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(
                f"{path}: scene {env} needs 'positions' [[x, y, z], ...] and 'orientations' "
                f"[[x, y, z, w], ...]: {type(err).__name__}: {err}"
            ) from err
        if positions.ndim != 2 or positions.shape[1:] != (3,) or rotations.shape != (len(positions), 4):
            raise ValueError(
                f"{path}: scene {env} has positions {tuple(positions.shape)} and orientations "
                f"{tuple(rotations.shape)}; expected (N, 3) and (N, 4)"
            )
        sensor = positions + torch.tensor([0.0, CAMERA_HEIGHT, 0.0], dtype=torch.float64)
        tours[env] = habitat_to_camera_to_world(sensor, rotations).float()
    return tours


@dataclass
class BuildReport:
    """What a build did: scenes ``built``, ``skipped`` (complete already), ``failed`` (``{env: error}``),
    ``without_tour`` (scenes of the splits with no tour), ``frames`` rendered, ``seconds`` spent, and
    ``off_floor``: scenes whose tour does not stand on the mesh's floor (``{env: median metres from the
    sensor down to the mesh}``, when that is not 1.25 m within :data:`FLOOR_TOLERANCE`: the mesh's rotation
    or the tour does not fit).
    """

    built: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    without_tour: list[str] = field(default_factory=list)
    frames: int = 0
    seconds: float = 0.0
    off_floor: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class _Job:
    """One scene's work, picklable for a worker process."""

    source: str
    out: str
    env: str
    split: str
    tour: torch.Tensor
    floor: dict[str, Any]
    options: BuildOptions
    render_workers: int


def _record_path(out: Path, env: str) -> Path:
    return out / BUILD_DIR / f"{env}.json"


def _scene_files(out: Path, env: str, split: str, names: Sequence[str]) -> list[Path]:
    files = [scene_file(out, FLOOR_SEMMAP_DIR, env)]
    if split == "test":
        files += [scene_file(out, TOURS_DIR, env), scene_file(out, OBSERVED_DIR, env)]
    files += [crop_path(out, name) for name in names] + [maxh_path(out, split, name) for name in names]
    return files + [out / BUILD_DIR / f"{env}.h5"] * bool(names)


def scene_is_complete(out: Path, env: str, split: str, options: BuildOptions) -> bool:
    """Whether ``out`` holds scene ``env`` built with ``options`` (its record and every file)."""
    try:
        record = json.loads(_record_path(out, env).read_text())
    except (OSError, ValueError):
        return False
    if record.get("format") != BUILD_FORMAT or record.get("options") != options.record():
        return False
    if record.get("split") != split:
        return False
    return all(path.is_file() for path in _scene_files(out, env, split, record.get("crops", [])))


def _starts(env: str, count: int, frames: int, samples: int, seed: int) -> list[int]:
    """Seeded start waypoints of a scene's crops, uniform in ``[0, N - frames)`` (SMNet's rule)."""
    if count <= frames:
        raise ValueError(
            f"the tour of {env} has {count} waypoints; crops of {frames} need more than {frames}"
        )
    rng = np.random.default_rng([int(seed), zlib.crc32(env.encode())])
    return rng.integers(0, count - frames, size=samples).tolist()


def _clear_scene(out: Path, env: str) -> None:
    """Remove what an earlier build left of a scene: its record first (the scene is incomplete from then on),
    then its crop and maxH files (a build with fewer samples must not leave crops the index lacks)."""
    _record_path(out, env).unlink(missing_ok=True)
    crop = re.compile(rf"{re.escape(env)}_\d+\.h5")
    for folder in [out / CROPS_DIR, *out.glob(f"{MAXH_PREFIX}*")]:
        for path in folder.glob(f"{env}_*.h5"):
            if crop.fullmatch(path.name):
                path.unlink()


def _build_scene(job: _Job, progress: Callable[[str, int], None]) -> int:
    """Build one scene's files; returns the frames rendered. ``progress(env, frames)`` after each render."""
    options, out = job.options, Path(job.out)
    _clear_scene(out, job.env)
    scene = SceneLoader(job.source, options.dataset)(job.env)
    shift = [float(v) for v in job.floor["map_world_shift"]]
    size = (int(job.floor["dim"][2]), int(job.floor["dim"][0]))
    gt = gt_maps(scene.semantic, scene.object_label, shift, size, options.resolution)
    write_floor_semmap(
        out,
        job.env,
        torch.from_numpy(gt.semantic),
        map_instance=gt.instance,
        map_heights=gt.heights,
        mask=gt.mask,
    )
    camera = render_intrinsics(options.height, options.width, options.hfov)
    project = smnet_intrinsics(options.height, options.width) if options.intrinsics == "smnet" else camera
    attrs = {
        "t4m_intrinsics": options.intrinsics,
        "t4m_renderer": "t4m.render (Embree), base colour, no lighting",
    }
    renderer = MeshRenderer(scene, workers=job.render_workers)
    sensors = job.tour[:, :3, 3].numpy()
    below = renderer.distance(sensors, np.tile(np.float32([0.0, -1.0, 0.0]), (len(sensors), 1)))
    rendered = 0

    def render(pose: torch.Tensor) -> RenderedFrames:
        nonlocal rendered
        frames = renderer.render(pose, camera, options.height, options.width)
        rendered += len(pose)
        progress(job.env, len(pose))
        return frames

    names: list[str] = []
    records: list[CropRecord] = []
    if job.split == "test":
        chunks = (job.tour[i : i + _TOUR_CHUNK] for i in range(0, len(job.tour), _TOUR_CHUNK))
        written = ((f.rgb, f.depth, pose, f.label) for pose in chunks for f in [render(pose)])
        write_tour(out, job.env, written, project, shift, size, options.resolution, attrs=attrs)
    else:
        starts = _starts(job.env, len(job.tour), options.frames, options.samples, options.seed)
        for k, start in enumerate(starts):
            pose = job.tour[start : start + options.frames]
            f = render(pose)
            name = f"{job.env}_{k}"
            record = write_crop(
                out,
                job.split,
                name,
                f.rgb,
                f.depth,
                pose,
                project,
                shift,
                torch.from_numpy(gt.semantic),
                options.resolution,
                options.map_size,
                semantic=f.label,
                attrs={**attrs, "t4m_start": start},
                points=options.points,
            )
            names.append(name)
            records.append(record)
        write_h5(
            out / BUILD_DIR / f"{job.env}.h5",
            {
                SEMANTIC_MAPS.key: np.stack([r.semmap for r in records]),
                OBSERVED_MASKS.key: np.stack([r.observed for r in records]),
                "dim": np.asarray([r.dim for r in records], dtype=np.int64),
            },
        )
    write_json(
        _record_path(out, job.env),
        {
            "format": BUILD_FORMAT,
            "env": job.env,
            "split": job.split,
            "options": options.record(),
            "floor": {**job.floor, "y_min_value": gt.y_min},
            "crops": names,
            "sensor_above_floor": float(np.median(below)),
        },
    )
    return rendered


def _scene_records(out: Path, env: str) -> list[CropRecord]:
    record = json.loads(_record_path(out, env).read_text())
    names = record["crops"]
    if not names:
        return []
    with h5py.File(out / BUILD_DIR / f"{env}.h5", "r") as f:
        maps, masks, dims = f[SEMANTIC_MAPS.key][()], f[OBSERVED_MASKS.key][()], f["dim"][()]
    return [
        CropRecord(n, tuple(int(v) for v in d), m, o)
        for n, d, m, o in zip(names, dims, maps, masks, strict=True)
    ]


def _complete_scenes(out: Path, options: BuildOptions) -> dict[str, str]:
    """``{env: split}`` of every scene in ``out`` complete with ``options``."""
    complete = {}
    for path in sorted((out / BUILD_DIR).glob("*.json")):
        try:
            split = json.loads(path.read_text())["split"]
        except (OSError, ValueError, KeyError):
            continue
        if scene_is_complete(out, path.stem, split, options):
            complete[path.stem] = split
    return complete


def _write_dataset_index(out: Path, envs: Mapping[str, str], options: BuildOptions) -> None:
    """The index files over the complete scenes ``{env: split}``."""
    records: list[CropRecord] = []
    floors: dict[str, Any] = {}
    splits: dict[str, list[str]] = {split: [] for split in SPLITS}
    for env, split in sorted(envs.items()):
        record = json.loads(_record_path(out, env).read_text())
        floors[env] = record["floor"]
        splits[split].append(env)
        records += _scene_records(out, env)
    write_index(out, records, floors, splits, options.map_size)


def _floor_of(
    env: str, source: Path, dims: Mapping[str, Any] | None, dataset: str, resolution: float
) -> dict:
    """A scene's floor map geometry (``dim``, ``map_world_shift``; ``y_min_value`` comes from its points):
    ``houses_dim.json`` (SMNet's rule); else the shipped ``semmap_GT_info.json`` (Matterport3D at 2 cm) or
    the ``.house`` level box; Replica: else the semantic mesh's box."""
    if dims is not None and env in dims:
        return floor_info(dims[env]["center"], dims[env]["sizes"], resolution)
    house, level = split_env(env, dataset)
    if level is None:
        vertices = load_semantic_ply(replica_files(source, house)["semantic"], env).vertices
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        return floor_info((lo + hi) / 2, hi - lo, resolution)
    published = read_floor_maps(None)
    if env in published and math.isclose(resolution, MAP_RESOLUTION):
        floor = published[env]
        return {"dim": [floor.width, 0, floor.height], "map_world_shift": list(floor.world_shift)}
    path = house_files(source, house)["house"]
    levels = read_house(path, env).levels
    if level not in levels:
        raise MeshFileError(f"scene {env}: {path} has no level {level}")
    lo, hi = levels[level].box
    return floor_info((lo + hi) / 2, hi - lo, resolution)


def _stale_temporaries(out: Path) -> None:
    """Remove temporary files an interrupted writer left (``.{name}.{pid}.tmp``)."""
    for path in out.rglob(".*.tmp"):
        path.unlink(missing_ok=True)


def _frames_of(job: _Job) -> int:
    return len(job.tour) if job.split == "test" else job.options.samples * job.options.frames


def build_mesh_dataset(
    source: str | Path,
    out: str | Path,
    paths: str | Path,
    options: BuildOptions | None = None,
    *,
    splits: Sequence[str] = SPLITS,
    scenes: Sequence[str] | None = None,
    envs_splits: str | Path | None = None,
    houses_dim: str | Path | None = None,
    workers: int = 1,
    progress: bool = True,
) -> BuildReport:
    """Build the published layout from Matterport3D or Replica meshes (module docstring).

    Args:
        source: the Habitat-format download (Matterport3D ``{house}/{house}.glb`` ..., Replica ``{scene}/``).
        out: the dataset folder to write (created; resumed when it holds a build).
        paths: SMNet's ``paths.json`` (tours; Replica: ``data_replica/paths.json``).
        options: what to render (:class:`BuildOptions`).
        splits: the splits to build (Replica: always ``test``).
        scenes: only these scenes (default: every scene of the splits with a tour).
        envs_splits: the split lists (default: ``envs_splits.json`` shipped with t4m; Replica: every scene of
            ``paths.json`` is a test scene).
        houses_dim: SMNet's ``houses_dim.json`` (floor maps; without it: SMNet's ``semmap_GT_info.json``
            shipped with t4m, else the ``.house`` level box; Replica: the semantic mesh's box).
        workers: scenes built at once, one process each (their renderers share the cores).
        progress: show rich progress bars (one per scene being built and one overall).

    Returns:
        A :class:`BuildReport`; failed scenes are listed there (the others are built regardless).
    """
    options = options or BuildOptions()
    source, out = Path(source), Path(out)
    if not source.is_dir():
        raise FileNotFoundError(f"mesh folder not found: {source}")
    tours = read_tours(paths)
    dims = json.loads(Path(houses_dim).read_text()) if houses_dim is not None else None
    wanted = _wanted_scenes(tours, options.dataset, splits, scenes, envs_splits)
    report = BuildReport(without_tour=sorted(env for env in wanted if env not in tours))
    out.mkdir(parents=True, exist_ok=True)
    _stale_temporaries(out)
    start = time.perf_counter()
    jobs = _plan_jobs(source, out, tours, wanted, dims, options, workers, report)
    _build_jobs(jobs, workers, progress, report)
    _check_and_index(out, options, report)
    report.seconds = time.perf_counter() - start
    return report


def _wanted_scenes(
    tours: Mapping[str, torch.Tensor],
    dataset: str,
    splits: Sequence[str],
    scenes: Sequence[str] | None,
    envs_splits: str | Path | None,
) -> dict[str, str]:
    """``{env: split}`` of the scenes asked for (Replica: every scene of the tours, as a test scene)."""
    if dataset == "replica":
        wanted = {env: "test" for env in tours}
    else:
        if envs_splits is None:
            listed = read_scene_splits(None)
        else:
            listed = parse_scene_splits(json.loads(Path(envs_splits).read_text()), source=str(envs_splits))
        unknown = [s for s in splits if s not in SPLITS]
        if unknown:
            raise ValueError(f"unknown splits {unknown}; choose from {list(SPLITS)}")
        wanted = {env: split for split in splits for env in listed[split]}
    if scenes is not None:
        missing = [env for env in scenes if env not in wanted]
        if missing:
            raise ValueError(f"scenes {missing} are not in the chosen splits {list(splits)}")
        wanted = {env: wanted[env] for env in scenes}
    return wanted


def _plan_jobs(
    source: Path,
    out: Path,
    tours: Mapping[str, torch.Tensor],
    wanted: Mapping[str, str],
    dims: Mapping[str, Any] | None,
    options: BuildOptions,
    workers: int,
    report: BuildReport,
) -> list[_Job]:
    """The jobs of the wanted scenes with a tour that are not complete already (``report.skipped``); a scene
    whose floor map cannot be found goes to ``report.failed``."""
    jobs: list[_Job] = []
    render_workers = max(1, available_cores() // max(1, workers))
    for env, split in sorted(wanted.items()):
        if env not in tours:
            continue
        if scene_is_complete(out, env, split, options):
            report.skipped.append(env)
            continue
        try:
            floor = _floor_of(env, source, dims, options.dataset, options.resolution)
        except (MeshFileError, ValueError) as err:
            report.failed[env] = str(err)
            continue
        jobs.append(_Job(str(source), str(out), env, split, tours[env], floor, options, render_workers))
    return jobs


def _build_jobs(jobs: Sequence[_Job], workers: int, progress: bool, report: BuildReport) -> None:
    """Build the jobs with progress bars; each scene goes to ``report.built`` (and its frames to
    ``report.frames``) or to ``report.failed``."""
    with progress_bar(progress) as bar:
        overall = bar.add_task("scenes", total=len(jobs))
        tasks: dict[str, Any] = {}

        def advance(env: str, frames: int) -> None:
            bar.advance(tasks[env], frames)

        for env, result in _run(jobs, workers, bar, tasks, advance):
            if isinstance(result, BaseException):
                report.failed[env] = f"{type(result).__name__}: {result}"
            else:
                report.built.append(env)
                report.frames += result
            bar.advance(overall)
            bar.remove_task(tasks.pop(env))


def _check_and_index(out: Path, options: BuildOptions, report: BuildReport) -> None:
    """Check every complete scene in ``out`` (this run's and earlier runs') for a tour off the mesh's floor
    (``report.off_floor``), then write the index files over them and the folders the layout always has."""
    complete = _complete_scenes(out, options)
    for env in complete:
        drop = json.loads(_record_path(out, env).read_text()).get("sensor_above_floor", CAMERA_HEIGHT)
        if not abs(drop - CAMERA_HEIGHT) <= FLOOR_TOLERANCE:
            report.off_floor[env] = drop
    _write_dataset_index(out, complete, options)
    for folder in [CROPS_DIR] + [f"{MAXH_PREFIX}{s}" for s in ("train", "val") if s in complete.values()]:
        (out / folder).mkdir(exist_ok=True)


def _run(
    jobs: Sequence[_Job],
    workers: int,
    bar: Progress,
    tasks: dict[str, Any],
    advance: Callable[[str, int], None],
) -> Iterator[tuple[str, int | BaseException]]:
    """Build the jobs, in-process (``workers == 1``) or in ``workers`` processes; yield ``(env, frames
    rendered or the error)`` as scenes finish."""
    if workers <= 1 or len(jobs) <= 1:
        for job in jobs:
            tasks[job.env] = bar.add_task(job.env, total=_frames_of(job))
            try:
                yield job.env, _build_scene(job, advance)
            except (KeyboardInterrupt, SystemExit):
                raise
            except Exception as err:
                yield job.env, err
        return
    context = get_context("spawn")  # torch in the parent: forking it into workers that use torch is unsafe
    with context.Manager() as manager, ProcessPoolExecutor(workers, mp_context=context) as pool:
        queue = manager.Queue()
        pending: dict[Future, str] = {}
        for job in jobs:
            tasks[job.env] = bar.add_task(job.env, total=_frames_of(job))
            pending[pool.submit(_build_in_worker, job, queue)] = job.env
        while pending:
            done, _ = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            while not queue.empty():
                advance(*queue.get())
            for future in done:
                env = pending.pop(future)
                error = future.exception()
                yield env, error if error is not None else future.result()


def _build_in_worker(job: _Job, queue: Any) -> int:
    torch.set_num_threads(max(1, job.render_workers))
    return _build_scene(job, lambda env, frames: queue.put((env, frames)))
