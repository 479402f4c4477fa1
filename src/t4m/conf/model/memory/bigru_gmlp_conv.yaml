# Table 5 row 5 "BiGRU + gMLP + Conv Fusion": BiGRU, gMLP block, 1x1 conv 512 -> 256.
_target_: t4m.models.memory.build_memory
name: bigru_gmlp_conv
in_channels: 64
hidden_size: 256
checkpoint: false
saved_gates_mib: 0   # MiB the last forward steps may keep their gates in: backward skips recomputing them
