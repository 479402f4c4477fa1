# Table 5, first row "GRU (SMNet)": one forward GRU over the frames (SMNet's memory).
_target_: t4m.models.memory.build_memory
name: gru
in_channels: 64
hidden_size: 256
checkpoint: false
saved_gates_mib: 0   # MiB the last forward steps may keep their gates in: backward skips recomputing them
