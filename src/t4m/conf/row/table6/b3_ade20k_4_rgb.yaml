# @package _global_
# Table 6 row 6: MiT-B3, ADE20K pre-training, 4 frames, RGB (paper: 38.78 mIoU).
defaults:
  - override /model: trans4map
  - override /model/encoder: mit_b3
  - override /model/pretrain: ade20k
  - override /model/memory: bam

table_row: b3_ade20k_4_rgb
data:
  frames: 4
model:
  modality: rgb
