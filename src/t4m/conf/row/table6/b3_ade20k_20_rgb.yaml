# @package _global_
# Table 6 row 7: MiT-B3, ADE20K pre-training, 20 frames, RGB (paper: 39.98 mIoU).
defaults:
  - override /model: trans4map
  - override /model/encoder: mit_b3
  - override /model/pretrain: ade20k
  - override /model/memory: bam

table_row: b3_ade20k_20_rgb
data:
  frames: 20
model:
  modality: rgb
