# SMNet/Trans4Map mem_update: replace (not a Table 5 row): each observed cell keeps linear(latest feature).
_target_: t4m.models.memory.build_memory
name: replace
in_channels: 64
hidden_size: 256
checkpoint: false
