# @package _global_
# Table 1 / 2 row "Two-stage Seg. -> Proj.": a MiT-B2 egocentric segmenter (ADE20K pre-training), its labels
# projected by the max-height rule.
defaults:
  - override /model: seg_proj
  - override /model/encoder: mit_b2
  - override /model/pretrain: ade20k

table_row: seg_proj
