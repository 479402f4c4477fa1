# @package _global_
# Table 1 / 2 row "Seg. GT -> Proj.": the frames' ground-truth labels projected (the upper bound).
defaults:
  - override /model: seg_gt_proj

table_row: seg_gt_proj
