"""SMNet's / Trans4Map's published data layout: its names, its records, the frame codec, and one writer.

The readers (:mod:`t4m.data`) take the names and the frame decoding from here; the writers of the
procedural world (:mod:`t4m.world`) and of the mesh renders (:mod:`t4m.render`) write every file through
it, so both produce exactly what the loaders read (docs/data.md, "Files, one by one"):

- :mod:`~t4m.layout.names`: file and folder names, crop names, a crop's world shift;
- :mod:`~t4m.layout.schema`: every file's datasets declared once (key, shape, dtype, unit, value test), which
  the writers store, the readers read and ``t4m-data check`` validates;
- :mod:`~t4m.layout.batch`: the typed dicts the loaders hand on (:class:`Frames`, :class:`Sample`, and
  :class:`Batch`, what a task receives), with each key's shape and unit;
- :mod:`~t4m.layout.frames`: per-frame datasets, stored <-> loaded (depth / 10 m, Habitat sensor states);
- :mod:`~t4m.layout.writer`: atomic HDF5 / JSON writers (temporary name, then rename);
- :mod:`~t4m.layout.crops`: crop placement, maxH indices and the crop files (SMNet's ``build_crops``);
- :mod:`~t4m.layout.floors`: whole-floor ground truth, tours, observed masks and the index files.

It imports nothing of t4m but :mod:`t4m.constants`, :mod:`t4m.files` and :mod:`t4m.geometry`.
"""

from t4m.layout.batch import Batch, Frames, Sample, fields
from t4m.layout.crops import CropRecord, place_crop, published_maxh, write_crop
from t4m.layout.floors import write_floor_semmap, write_index, write_tour
from t4m.layout.frames import (
    QUATERNION_TOLERANCE,
    as_stored,
    decode_frames,
    encode_frames,
    file_intrinsics,
    read_frames,
)
from t4m.layout.names import (
    CROP_INFO_FILE,
    CROP_SPLITS_FILE,
    CROPS_DIR,
    FLOOR_INFO_FILE,
    FLOOR_SEMMAP_DIR,
    MAXH_PREFIX,
    OBSERVED_DIR,
    SEMMAP_FILE,
    SEMMAP_INDEX_FILE,
    SPLITS,
    SPLITS_INFO_FILE,
    TOURS_DIR,
    crop_env,
    crop_path,
    floor_crop_shift,
    maxh_path,
    scene_file,
)
from t4m.layout.schema import CROP, CROP_MAPS, FLOOR, FLOOR_OBSERVED, MAXH, RECORDS, TOUR, Field, Record
from t4m.layout.writer import (
    FramesWriter,
    read_semmaps,
    write_frames,
    write_h5,
    write_json,
    write_semmaps,
)

__all__ = [
    "CROP",
    "CROPS_DIR",
    "CROP_INFO_FILE",
    "CROP_MAPS",
    "CROP_SPLITS_FILE",
    "FLOOR",
    "FLOOR_INFO_FILE",
    "FLOOR_OBSERVED",
    "FLOOR_SEMMAP_DIR",
    "MAXH",
    "MAXH_PREFIX",
    "OBSERVED_DIR",
    "QUATERNION_TOLERANCE",
    "RECORDS",
    "SEMMAP_FILE",
    "SEMMAP_INDEX_FILE",
    "SPLITS",
    "SPLITS_INFO_FILE",
    "TOUR",
    "TOURS_DIR",
    "Batch",
    "CropRecord",
    "Field",
    "Frames",
    "FramesWriter",
    "Record",
    "Sample",
    "as_stored",
    "crop_env",
    "crop_path",
    "decode_frames",
    "encode_frames",
    "fields",
    "file_intrinsics",
    "floor_crop_shift",
    "maxh_path",
    "place_crop",
    "published_maxh",
    "read_frames",
    "read_semmaps",
    "scene_file",
    "write_crop",
    "write_floor_semmap",
    "write_frames",
    "write_h5",
    "write_index",
    "write_json",
    "write_semmaps",
    "write_tour",
]
