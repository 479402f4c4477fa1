# SMNet's memory: one forward GRU over the frames.
_target_: t4m.models.memory.build_memory
name: gru
in_channels: 64
hidden_size: 256
