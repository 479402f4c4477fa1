# Table 5 row 3 "BiGRU + Concatenate": forward + backward GRU, 512 channels to the decoder.
_target_: t4m.models.memory.build_memory
name: bigru_concat
in_channels: 64
hidden_size: 256
checkpoint: false
saved_gates_mib: auto   # MiB of gates kept for backward; auto: a share of free CUDA memory, 0 on CPU
