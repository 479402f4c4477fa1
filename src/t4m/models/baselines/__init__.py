"""The paper's other mapping pipelines, beside the one-stage :class:`~t4m.models.trans4map.Trans4Map`.

- :mod:`~t4m.models.pipelines.topdown`: top-down fusion of per-pixel values over frames (max-height winner,
  label-histogram vote);
- :mod:`~t4m.models.pipelines.segmenter`: a segmentation network from any t4m backbone;
- :mod:`~t4m.models.pipelines.mappers`: Seg. GT -> Proj., Seg. -> Proj., Proj. -> Seg.

They are picked by config (``model=seg_gt_proj|seg_proj|proj_seg|smnet|trans4map``, ``conf/model/``) and
trained by the tasks of :mod:`t4m.training.pipelines`.
"""

from t4m.models.pipelines.mappers import (
    LabelProjection,
    ProjectThenSegment,
    SegmentThenProject,
    TopDownMapper,
)
from t4m.models.pipelines.segmenter import Segmenter
from t4m.models.pipelines.topdown import FUSIONS, TopDownFusion

__all__ = [
    "FUSIONS",
    "LabelProjection",
    "ProjectThenSegment",
    "SegmentThenProject",
    "Segmenter",
    "TopDownFusion",
    "TopDownMapper",
]
