# Table 5 row 1 "GRU + Conv": forward GRU, then a 1x1 conv 256 -> 256.
_target_: t4m.models.memory.build_memory
name: gru_conv
in_channels: 64
hidden_size: 256
checkpoint: false
saved_gates_mib: 0   # MiB the last forward steps may keep their gates in: backward skips recomputing them
