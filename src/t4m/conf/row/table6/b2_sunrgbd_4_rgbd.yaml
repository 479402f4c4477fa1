# @package _global_
# Table 6 row 2: MiT-B2, SUN-RGBD pre-training, 4 frames, RGB-D (paper: 40.27 mIoU).
defaults:
  - override /model: trans4map
  - override /model/encoder: mit_b2
  - override /model/pretrain: sunrgbd
  - override /model/memory: bam

table_row: b2_sunrgbd_4_rgbd
data:
  frames: 4
model:
  modality: rgbd
