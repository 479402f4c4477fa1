# @package _global_
# Table 6 row 3: MiT-B2, ADE20K pre-training, 4 frames, RGB-D (paper: 40.15 mIoU).
defaults:
  - override /model: trans4map
  - override /model/encoder: mit_b2
  - override /model/pretrain: ade20k
  - override /model/memory: bam

table_row: b2_ade20k_4_rgbd
data:
  frames: 4
model:
  modality: rgbd
