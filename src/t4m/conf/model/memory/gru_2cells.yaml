# Table 5 row 2 "GRU + 2 GRUCells": two stacked GRU cells per step, forward only.
_target_: t4m.models.memory.build_memory
name: gru_2cells
in_channels: 64
hidden_size: 256
checkpoint: false
saved_gates_mib: auto   # MiB of gates kept for backward; auto: a share of free CUDA memory, 0 on CPU
