# Hydra's submitit launcher, local executor (pip install hydra-submitit-launcher): every job of a sweep
# runs as a process of its own on this machine, all at once, with submitit's logs in <sweep dir>/.submitit/;
# a dry run of a SLURM sweep before submitting it:
#   t4m-train -m hydra/launcher=local experiment=tiny_memories
defaults:
  - submitit_local

gpus_per_node: 0
tasks_per_node: 1
cpus_per_task: 1
nodes: 1
timeout_min: 60
