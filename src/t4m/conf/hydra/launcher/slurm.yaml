# Hydra's submitit launcher on SLURM (pip install hydra-submitit-launcher): a sweep submits one job per row,
#   t4m-train -m hydra/launcher=slurm experiment=table5_bam hydra.launcher.partition=gpu
# Each job: `nodes` nodes with `gpus_per_node` GPUs and one task (one Lightning DDP process) per GPU.
# Lightning reads the layout from SLURM: trainer.devices (gpu) = SLURM_NTASKS_PER_NODE and
# trainer.num_nodes = SLURM_NNODES (conf/trainer/). Before the time limit SLURM sends SIGUSR2
# (signal_delay_s ahead); on it, or on SIGTERM (preemption), t4m-train writes checkpoints/last.ckpt
# between two steps, requeues the job, and the requeued job resumes from it in the same run folder.
defaults:
  - submitit_slurm

gpus_per_node: 4                      # the paper trained on 4 GPUs
tasks_per_node: ${.gpus_per_node}     # one DDP process per GPU
nodes: 1
cpus_per_task: 8                      # data.num_workers can use them
mem_gb: 160
timeout_min: 1800                     # 30 hours, the paper's training time
partition: null
account: null
signal_delay_s: 120
additional_parameters:
  requeue: true                       # let SLURM requeue the job on preemption and on t4m's request
