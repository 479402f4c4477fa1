# The embedded procedurally generated world, CPU-sized: 4 frames of 96x128 into 100x100 cells of 5 cm.
defaults:
  - augment: photometric   # data.augment: off unless data.augment.enabled=true (data/augment/)
  - _self_

_target_: t4m.data.datamodule.SyntheticWorldDataModule
root: ${paths.data_dir}/synthetic_tiny
preset: tiny
num_train: 160
num_val: 32
seed: 0
frames: null
batch_size: 2
num_workers: 0
map_size: [100, 100]
resolution: 0.05
skip_bad: false       # true: leave out (and count) crops whose files fail `t4m-data check`
