# The embedded world at the paper's size: 20 frames of 480x640 into 250x250 cells of 2 cm.
defaults:
  - augment: photometric   # data.augment: off unless data.augment.enabled=true (data/augment/)
  - _self_

_target_: t4m.data.datamodule.SyntheticWorldDataModule
root: ${paths.data_dir}/synthetic_paper
preset: paper
num_train: 800
num_val: 160
seed: 0
frames: null
batch_size: 4
num_workers: 4
map_size: [250, 250]
resolution: 0.02
skip_bad: false       # true: leave out (and count) crops whose files fail `t4m-data check`
