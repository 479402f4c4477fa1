# @package _global_
# Table 1 / 2 row "One-stage Trans4Map" and Table 3's one-stage row: MiT-B2 (ADE20K pre-training) + BAM, trained
# end to end.
defaults:
  - override /model: trans4map
  - override /model/encoder: mit_b2
  - override /model/pretrain: ade20k
  - override /model/memory: bam

table_row: trans4map
