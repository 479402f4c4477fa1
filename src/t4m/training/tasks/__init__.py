"""Lightning tasks of the mapping pipelines, one module per pipeline, each named as its config
(``model=...``, ``conf/model/``) and its model (:mod:`t4m.models.trans4map`, :mod:`t4m.models.baselines`).

Each is a :class:`~t4m.training.tasks.base.MapTask`, so the map metrics, checkpoints, ``t4m-train`` and
``t4m-eval`` (crops and whole floors) are the same for all:

===================  ======================  =============  ==============================================
config (``model=``)  task                    model          what trains
===================  ======================  =============  ==============================================
``trans4map``        :class:`Trans4MapTask`  ``Trans4Map``  everything, end to end (Fig. 2 (d))
``smnet``            :class:`SMNetTask`      ``SMNet``      memory + decoder, on stored frozen features
``seg_proj``         :class:`SegProjTask`    ``SegProj``    an egocentric segmenter, on the frames' labels
``proj_seg``         :class:`ProjSegTask`    ``ProjSeg``    a 2D network on projected RGB + height
``seg_gt_proj``      :class:`SegGtProjTask`  ``SegGtProj``  nothing (the frames' ground truth, projected)
===================  ======================  =============  ==============================================

Hyper-parameters saved in checkpoints are plain values (modules and optimiser factories are left out), so
the checkpoints load with ``torch.load(weights_only=True)``.
"""

from t4m.training.tasks.base import MapTask
from t4m.training.tasks.proj_seg import ProjSegTask
from t4m.training.tasks.seg_gt_proj import SegGtProjTask
from t4m.training.tasks.seg_proj import SegProjTask
from t4m.training.tasks.smnet import SMNetTask
from t4m.training.tasks.trans4map import Trans4MapTask

__all__ = ["MapTask", "ProjSegTask", "SMNetTask", "SegGtProjTask", "SegProjTask", "Trans4MapTask"]
