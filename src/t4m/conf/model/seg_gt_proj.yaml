# Seg. GT -> Proj. (paper Table 1's upper bound): the frames' ground-truth labels (`semantic` in the crop and tour
# files) projected onto the map by the max-height rule; nothing is learned, t4m-train validates (and tests) it.
# The part slots of the learned pipelines are kept (and emptied below) so that table-wide overrides of
# model/encoder, model/pretrain and model/optim compose for this row too.
defaults:
  - encoder: mit_b0
  - pretrain: none
  - optim: quickstart
  - projector: maxh    # the max-height rule (the soft projector is for the memory pipelines)
  - _self_

_target_: t4m.training.tasks.SegGtProjTask
encoder: null
optimizer: null
scheduler: null
fusion: winner        # winner: the highest point's label | vote: the most frequent label of the cell's points
num_classes: 13
exclude_labels: []
