# Lightning DDP over all visible GPUs (multi-node: set num_nodes, launch with SLURM / submitit).
defaults:
  - default
strategy: ddp
accelerator: gpu
devices: -1
num_nodes: 1
use_distributed_sampler: true
# Batch norm statistics stay per process (the published recipe's 1 crop per GPU); set
# sync_batchnorm: true to share them (CUDA only).
