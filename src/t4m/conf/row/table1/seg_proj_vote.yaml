# @package _global_
# Table 1 / 2 row "Two-stage Semantic SLAM": t4m's stand-in is label-histogram fusion, the Seg. -> Proj.
# segmenter's labels of all points of a cell voting for the cell's label (semantic SLAM fuses labels per voxel
# this way); the segmenter is the seg_proj row's.
defaults:
  - override /model: seg_proj
  - override /model/encoder: mit_b2
  - override /model/pretrain: ade20k

table_row: seg_proj_vote
model:
  fusion: vote
