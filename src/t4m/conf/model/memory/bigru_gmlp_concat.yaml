# Table 5 row 4 "BiGRU + gMLP + Concatenate": BiGRU, gMLP block (7x7 local gating), 512 channels out.
_target_: t4m.models.memory.build_memory
name: bigru_gmlp_concat
in_channels: 64
hidden_size: 256
checkpoint: false
saved_gates_mib: auto   # MiB of gates kept for backward; auto: a share of free CUDA memory, 0 on CPU
