"""Real scenes from their meshes, without Habitat: Embree rendering, Matterport3D and Replica readers,
ground-truth maps from semantic meshes, and the builders of SMNet's layout (through :mod:`t4m.layout`).

- :mod:`~t4m.render.mesh`: appearance and semantic meshes in Habitat coordinates;
- :mod:`~t4m.render.renderer`: :class:`MeshRenderer` (rgb, z-depth, label, object id of posed cameras);
- :mod:`~t4m.render.matterport`, :mod:`~t4m.render.replica`: the datasets' files
  (:mod:`~t4m.render.scenes` loads a scene by name);
- :mod:`~t4m.render.gtmaps`: SMNet's point-sampled ground-truth floor maps (``t4m-data gt-maps``);
- :mod:`~t4m.render.build`: the published layout from meshes (``t4m-data build-mp3d`` / ``build-replica``).

Rooms: it reads :mod:`t4m.data`'s shipped reference files and writes through :mod:`t4m.layout`; nothing
below it imports it.
"""

from t4m.render.matterport import MatterportHouse, load_house, object_label, read_house
from t4m.render.mesh import MeshFileError, MeshScene, load_appearance, load_semantic_ply
from t4m.render.renderer import MeshRenderer, RenderedFrames

__all__ = [
    "MatterportHouse",
    "MeshFileError",
    "MeshRenderer",
    "MeshScene",
    "RenderedFrames",
    "load_appearance",
    "load_house",
    "load_semantic_ply",
    "object_label",
    "read_house",
]
