# @package _global_
# Table 1 row "Two-stage Proj. -> Seg.": top-down RGB + height images, then a MiT-B2 segmentation network
# (ImageNet pre-training).
defaults:
  - override /model: proj_seg
  - override /model/encoder: mit_b2
  - override /model/pretrain: imagenet

table_row: proj_seg
