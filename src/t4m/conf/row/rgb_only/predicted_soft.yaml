# @package _global_
# rgb_only row: no depth sensor at test time; the depth head's depth, through the soft projection, trained by
# the map loss and the depth loss on the training crops' depth.
defaults:
  - override /model/projector: soft

model:
  depth: predicted
table_row: predicted_soft
