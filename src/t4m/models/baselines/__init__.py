"""The paper's other mapping pipelines (its baselines), beside the one-stage
:class:`~t4m.models.trans4map.Trans4Map`.

One module per pipeline, named as its config (``model=...``, ``conf/model/``) and trained by the task of the
same name in :mod:`t4m.training.tasks`:

- :mod:`~t4m.models.baselines.seg_gt_proj`: :class:`SegGtProj`, the frames' ground-truth labels projected;
- :mod:`~t4m.models.baselines.seg_proj`: :class:`SegProj`, an egocentric segmenter, then its labels projected;
- :mod:`~t4m.models.baselines.proj_seg`: :class:`ProjSeg`, RGB and height projected, then a 2D segmenter;
- :mod:`~t4m.models.baselines.smnet`: :class:`SMNet`, a Trans4Map with a frozen encoder (stored features).

Their parts: :mod:`~t4m.models.baselines.fusion` (top-down fusion of per-pixel values over frames: max-height
winner, label-histogram vote), :mod:`~t4m.models.baselines.mapper` (the base of the top-down pipelines) and
:mod:`~t4m.models.baselines.segmenter` (a segmentation network from any t4m encoder).
"""

from t4m.models.baselines.fusion import FUSIONS, TopDownFusion
from t4m.models.baselines.mapper import TopDownMapper
from t4m.models.baselines.proj_seg import ProjSeg
from t4m.models.baselines.seg_gt_proj import SegGtProj
from t4m.models.baselines.seg_proj import SegProj
from t4m.models.baselines.segmenter import Segmenter
from t4m.models.baselines.smnet import SMNet

__all__ = [
    "FUSIONS",
    "ProjSeg",
    "SMNet",
    "SegGtProj",
    "SegProj",
    "Segmenter",
    "TopDownFusion",
    "TopDownMapper",
]
