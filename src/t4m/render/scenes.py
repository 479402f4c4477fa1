"""Scenes by name: Matterport3D ``{house}_{level}`` or a Replica scene, from a Habitat-format folder."""

from __future__ import annotations

from pathlib import Path

from t4m.render.matterport import MatterportHouse, load_house
from t4m.render.mesh import MeshScene
from t4m.render.replica import load_replica

__all__ = ["DATASETS", "SceneLoader", "split_env"]

DATASETS = ("mp3d", "replica")


def split_env(env: str, dataset: str) -> tuple[str, int | None]:
    """``(house, level)`` of a Matterport3D scene ``{house}_{level}``; ``(env, None)`` for Replica."""
    if dataset not in DATASETS:
        raise ValueError(f"dataset must be one of {DATASETS}, got {dataset!r}")
    if dataset == "replica":
        return env, None
    house, _, level = env.rpartition("_")
    if not house or not level.isdigit():
        raise ValueError(f"Matterport3D scene names are {{house}}_{{level}}, got {env!r}")
    return house, int(level)


class SceneLoader:
    """Load scenes of one folder; the last Matterport3D house read is kept for its other levels.

    Args:
        source: the Habitat-format folder.
        dataset: ``"mp3d"`` or ``"replica"``.
    """

    def __init__(self, source: str | Path, dataset: str) -> None:
        self.source = Path(source)
        self.dataset = dataset
        self._house: MatterportHouse | None = None

    def __call__(self, env: str) -> MeshScene:
        """The scene ``env`` (raises :class:`~t4m.render.mesh.MeshFileError` naming a bad file)."""
        house, level = split_env(env, self.dataset)
        if level is None:
            return load_replica(self.source, house)
        if self._house is None or self._house.name != house:
            self._house = None  # free the previous house before reading the next
            self._house = load_house(self.source, house)
        return self._house.scene(level)
