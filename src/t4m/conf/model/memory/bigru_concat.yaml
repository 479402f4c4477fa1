# Table 5 row 3 "BiGRU + Concatenate": forward + backward GRU, 512 channels to the decoder.
_target_: t4m.models.memory.build_memory
name: bigru_concat
in_channels: 64
hidden_size: 256
checkpoint: false
saved_gates_mib: 0   # MiB the last forward steps may keep their gates in: backward skips recomputing them
