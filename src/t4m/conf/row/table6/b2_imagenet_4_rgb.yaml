# @package _global_
# Table 6 row 1: MiT-B2, ImageNet pre-training, 4 frames, RGB (paper: 37.86 mIoU).
defaults:
  - override /model: trans4map
  - override /model/encoder: mit_b2
  - override /model/pretrain: imagenet
  - override /model/memory: bam

table_row: b2_imagenet_4_rgb
data:
  frames: 4
model:
  modality: rgb
