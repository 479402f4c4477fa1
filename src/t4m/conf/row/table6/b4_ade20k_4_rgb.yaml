# @package _global_
# Table 6 row 8: MiT-B4, ADE20K pre-training, 4 frames, RGB (paper: 40.44 mIoU).
defaults:
  - override /model: trans4map
  - override /model/encoder: mit_b4
  - override /model/pretrain: ade20k
  - override /model/memory: bam

table_row: b4_ade20k_4_rgb
data:
  frames: 4
model:
  modality: rgb
