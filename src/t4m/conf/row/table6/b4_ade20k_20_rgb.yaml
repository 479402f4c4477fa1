# @package _global_
# Table 6 row 9: MiT-B4, ADE20K pre-training, 20 frames, RGB (paper: 40.88 mIoU).
defaults:
  - override /model: trans4map
  - override /model/encoder: mit_b4
  - override /model/pretrain: ade20k
  - override /model/memory: bam

table_row: b4_ade20k_20_rgb
data:
  frames: 20
model:
  modality: rgb
