# @package _global_
# Table 6 row 4: MiT-B2, ADE20K pre-training, 4 frames, RGB (paper: 37.71 mIoU).
defaults:
  - override /model: trans4map
  - override /model/encoder: mit_b2
  - override /model/pretrain: ade20k
  - override /model/memory: bam

table_row: b2_ade20k_4_rgb
data:
  frames: 4
model:
  modality: rgb
