# Table 5 row 2 "GRU + 2 GRUCells": two stacked GRU cells per step, forward only.
_target_: t4m.models.memory.build_memory
name: gru_2cells
in_channels: 64
hidden_size: 256
checkpoint: false
saved_gates_mib: 0   # MiB the last forward steps may keep their gates in: backward skips recomputing them
