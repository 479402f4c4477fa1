# @package _global_
# Table 1 / 2 row "Two-stage SMNet" and Table 3's two-stage row: a frozen RedNet (SUN-RGBD weights, RGB-D)
# writes its features once to disk; a GRU memory and the map decoder train on them.
defaults:
  - override /model: smnet
  - override /model/pretrain: sunrgbd

table_row: smnet
