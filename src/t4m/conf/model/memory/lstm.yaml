# SMNet/Trans4Map mem_update: lstm (not a Table 5 row): one forward LSTM cell, memory = h.
_target_: t4m.models.memory.build_memory
name: lstm
in_channels: 64
hidden_size: 256
checkpoint: false
saved_gates_mib: auto   # MiB of gates kept for backward; auto: a share of free CUDA memory, 0 on CPU
