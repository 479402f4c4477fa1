# t4m-train: train a mapper end to end. Default: MiT-B0 + BAM on the embedded tiny world, on the CPU.
defaults:
  - _self_
  - data: synthetic_tiny
  - model: trans4map
  - trainer: cpu
  - logger: default
  - callbacks: default
  - paths: default
  - hydra: default
  - experiment: null

task_name: train
seed: 9876           # the published recipe's seed
ckpt_path: null      # resume: a .ckpt file, a run folder, or `last` (README, "On a cluster")
test: false          # also run the test split after fitting
