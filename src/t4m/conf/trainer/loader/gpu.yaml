# Data loading of the GPU trainers, merged into the data config (data.num_workers=N overrides it).
num_workers: 4
