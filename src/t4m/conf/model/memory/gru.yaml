# Table 5, first row "GRU (SMNet)": one forward GRU over the frames (SMNet's memory).
_target_: t4m.models.memory.build_memory
name: gru
in_channels: 64
hidden_size: 256
checkpoint: false
saved_gates_mib: auto   # MiB of gates kept for backward; auto: a share of free CUDA memory, 0 on CPU
