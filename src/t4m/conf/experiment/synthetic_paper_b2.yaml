# @package _global_
# The paper's main setting (Table 1, MiT-B2 + BAM, 20 frames of 480x640 into 250x250 cells of 2 cm)
# on the embedded world at paper size, on one GPU:  t4m-train experiment=synthetic_paper_b2
defaults:
  - override /data: synthetic_paper
  - override /model/encoder: mit_b2
  - override /model/memory: bam
  - override /trainer: gpu
  - override /model/optim: paper

task_name: synthetic_paper_b2
data:
  batch_size: 1
trainer:
  max_epochs: 100
