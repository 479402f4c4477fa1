# t4m-eval ckpt_path=PATH: evaluate a checkpoint on a split and print the metric table.
defaults:
  - _self_
  - data: synthetic_tiny
  - trainer: cpu
  - paths: default
  - hydra: default

task_name: eval
seed: 9876
ckpt_path: ???
split: val
# Take the data config stored in the checkpoint (true) or the one composed here (false).
data_from_checkpoint: false
exclude_labels: null   # e.g. [5] for Replica (fireplace)
