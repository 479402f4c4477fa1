# What every model/memory option shares (each extends it: `defaults: [_base, _self_]`, then its name and what
# differs): a registered memory (t4m.models.memory.build_memory) on the encoder's 64 channels.
# Selected alone it is BAM.
_target_: t4m.models.memory.build_memory
name: bam
in_channels: 64
hidden_size: 256
checkpoint: false       # true: recompute the recurrence in segments during backward (bounded training memory)
saved_gates_mib: auto   # MiB of gates kept for backward; auto: a share of free CUDA memory, 0 on CPU
