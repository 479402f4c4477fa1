# @package _global_
# SMNet's GRU against BAM on the tiny world (CPU):  t4m-train -m experiment=tiny_memories
# then  t4m-tables logs/tiny_memories/multiruns/<date>
defaults:
  - override /data: synthetic_tiny
  - override /model/encoder: mit_b0
  - override /trainer: cpu

task_name: tiny_memories
hydra:
  sweeper:
    params:
      model/memory: gru,bam
