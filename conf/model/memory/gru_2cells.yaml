# Table 5 row 2 "GRU + 2 GRUCells": two stacked GRU cells per step, forward only.
_target_: t4m.models.memory.build_memory
name: gru_2cells
in_channels: 64
hidden_size: 256
checkpoint: false
saved_gates_mib: 512   # the last forward steps keep their gates for backward (no recomputation; 0: none)
