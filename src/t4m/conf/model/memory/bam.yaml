# Table 5 row 7 "BiGRU + Conv Fusion (our BAM)": forward + backward GRU (own weights), 1x1 conv 512 -> 256.
_target_: t4m.models.memory.build_memory
name: bam
in_channels: 64
hidden_size: 256
checkpoint: false
saved_gates_mib: auto   # MiB of gates kept for backward; auto: a share of free CUDA memory, 0 on CPU
