# Lightning DDP over all visible GPUs, with trainer=gpu's precision, TF32, cuDNN and data-loading policy;
# multi-node under SLURM (hydra/launcher=slurm sets the nodes, and trainer.num_nodes follows SLURM_NNODES),
# else set trainer.num_nodes and launch one process per node.
defaults:
  - gpu
  - _self_
strategy: ddp
devices: -1
use_distributed_sampler: true
# Batch norm statistics stay per process (the published recipe's 1 crop per GPU); set
# sync_batchnorm: true to share them (CUDA only).
