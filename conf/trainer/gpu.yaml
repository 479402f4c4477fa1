defaults:
  - default
accelerator: gpu
devices: ${oc.decode:${oc.env:SLURM_NTASKS_PER_NODE,1}}   # under SLURM: one GPU per task, else 1
precision: 16-mixed
