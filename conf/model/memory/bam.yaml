# Bidirectional Allocentric Memory: forward GRU + backward GRU (own weights), 1x1 conv fusion 512 -> 256.
_target_: t4m.models.memory.build_memory
name: bam
in_channels: 64
hidden_size: 256
