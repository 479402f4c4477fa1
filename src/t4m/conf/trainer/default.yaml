_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
min_epochs: 1
max_epochs: 100          # published recipe
accelerator: auto
devices: 1
num_nodes: ${oc.decode:${oc.env:SLURM_NNODES,1}}   # under SLURM: the job's nodes, else 1
precision: 32-true
check_val_every_n_epoch: 1
log_every_n_steps: 10
deterministic: false     # true: deterministic algorithms only (on CUDA t4m-train makes it "warn", trainer/gpu.yaml)
# Not a Trainer argument: torch.set_float32_matmul_precision for runs on CUDA (t4m-train sets it; null:
# PyTorch's default, IEEE float32 products). CPU runs never change it.
float32_matmul_precision: null
