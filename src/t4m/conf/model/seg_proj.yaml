# Two-stage Seg. -> Proj. (paper Fig. 2 (b)): an egocentric segmenter (any backbone + a per-pixel head at image
# resolution) trained with cross-entropy on the frames' labels (`semantic`), then its labels projected onto the
# map by the max-height rule (fusion=winner), or by a per-cell vote of all points' labels (fusion=vote:
# label-histogram fusion, the paper's "Semantic SLAM" row). Validation and test score the projected map.
defaults:
  - encoder: mit_b0
  - pretrain: none
  - optim: quickstart
  - projector: maxh    # the max-height rule (the soft projector is for the memory pipelines)
  - _self_

_target_: t4m.training.tasks.SegProjTask
modality: rgb         # rgbd: the segmenter's encoder takes depth too
fusion: winner        # winner | vote
num_classes: 13
exclude_labels: []
