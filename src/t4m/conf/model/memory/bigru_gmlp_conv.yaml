# Table 5 row 5 "BiGRU + gMLP + Conv Fusion": BiGRU, gMLP block, 1x1 conv 512 -> 256.
_target_: t4m.models.memory.build_memory
name: bigru_gmlp_conv
in_channels: 64
hidden_size: 256
checkpoint: false
saved_gates_mib: auto   # MiB of gates kept for backward; auto: a share of free CUDA memory, 0 on CPU
