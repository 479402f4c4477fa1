# @package _global_
# Table 6 row 5: MiT-B2, ADE20K pre-training, 20 frames, RGB (paper: 40.02 mIoU).
defaults:
  - override /model: trans4map
  - override /model/encoder: mit_b2
  - override /model/pretrain: ade20k
  - override /model/memory: bam

table_row: b2_ade20k_20_rgb
data:
  frames: 20
model:
  modality: rgb
